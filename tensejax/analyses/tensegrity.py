"""Any described structure prepared for analysis, and its equilibria: direct and inverse statics,
compliance and stiffness at any node, equilibria relaxed from many drawings. Batched and differentiable
like the 3-PUPS front end (:mod:`tensejax.analyses.statics`), on the nodal model (:mod:`tensejax.models.nodal`);
:mod:`tensejax.analyses` builds the allowable forces, workspace maps and vibrations on them.

``prepare(structure)`` finds the reference equilibrium from the drawing (:func:`tensejax.engine.relax.relax`);
every other solve follows the straight path of the inputs, parameters and loads (the paper's
actuator-path continuation, Sec. 3.1) from there or, for a batch, from the equilibrium at the nearest
node of a lattice of inputs around it (:func:`starts`).
"""

from __future__ import annotations

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import (
    DEFAULT_CHUNK,
    RUNNERS,
    SMALL_CHUNKS,
    Point,
    broadcast_to,
    jit,
    map_points,
    memory_available,
)
from ..engine.continuation import Options, from_values, option_values
from ..engine.kkt import actuator_force, kkt_residual, reduced_hessian_min_eig
from ..engine.model import Model
from ..engine.relax import relax
from ..engine.solution import Equilibrium, Status
from ..models import arrays, nodal
from ..models.nodal import StructureParams
from ..structures import description
from . import large, subject
from .described import Described, node_loads, refuse_unbalanced
from .subject import Compliance, equilibrium_start, solver_options

ANCHOR_SPACING = 0.0625
"""Default spacing of the anchor lattice of :func:`starts`, relative to each reference input."""


@dataclasses.dataclass(frozen=True, eq=False)
class Tensegrity(Described):
    """A structure ready for analysis: its layout in its size bucket (:class:`~tensejax.models.arrays.Bucket`),
    its engine model (the bucket's kind and the structure's arrays, the reference equilibrium among them) and
    the reference equilibrium ``z_ref = (q, lambda)`` at the described inputs, parameters and loads, in the
    structure's own coordinates and constraints (``status`` says whether it was found). As a
    :class:`~tensejax.analyses.subject.Subject`: inputs (..., n_inputs) or a dict name -> value(s), params a
    :class:`StructureParams` (None: the described ones), node loads (..., N, 3) or a dict node -> force (None: the
    described ones), all padded to the bucket; each point started at the anchor of its inputs (:func:`starts`),
    the inverse problem from the reference's output."""

    structure: description.Structure
    layout: arrays.Layout
    model: Model
    params: StructureParams
    loads: jax.Array
    inputs: jax.Array
    z_ref: jax.Array
    status: int
    residual: float

    @property
    def bucket(self) -> nodal.Bucket:
        return self.layout.bucket

    @property
    def nodes_ref(self) -> np.ndarray:
        """The node positions (N, 3) of the reference equilibrium."""
        d = self.model.data
        return np.asarray(nodal.positions(d, d.q_ref))[: len(self.structure.node_names)]

    @property
    def x_ref(self) -> np.ndarray:
        """The output point (3,) of the reference equilibrium."""
        d = self.model.data
        x = np.asarray(d.positions) + (np.asarray(d.T) @ np.asarray(d.q_ref)).reshape(-1, 3)
        return np.asarray(d.output) @ x

    default_rule = ANCHOR_SPACING

    def pad(self, params, loads):
        return self.layout.pad_params(params), self.layout.pad_loads(loads)

    def starts(self, u, opts: Options, chunk: int, rule):
        return starts(self, u, opts, chunk, rule)

    def inverse_starts(self, x):
        return broadcast_to(self.x_ref, x.shape)

    def given_start(self, e: Equilibrium, shape, ok: bool = False):
        u0, q0, lam0 = equilibrium_start(e, ok)
        lay = self.layout
        return (broadcast_to(jnp.asarray(u0, dtype=float), shape + (len(self.inputs),)),
                broadcast_to(lay.pad_q(q0), shape + (lay.bucket.coordinates,)),
                broadcast_to(lay.pad_lam(lam0), shape + (lay.bucket.constraints,)))  # fmt: skip

    def result(self, e: Equilibrium) -> Equilibrium:
        return _result(self, e)

    def chunk(self, chunk: int) -> int:
        return chunk_of(self, chunk)


StructureEquilibrium = Equilibrium
"""A structure's equilibria are :class:`~tensejax.engine.solution.Equilibrium` (the name kept): ``nodes``
(..., N, 3), ``member_length`` and ``member_force`` (..., M) in member order, ``output``, ``inputs`` and the
rest."""


def _scales(s: description.Structure) -> np.ndarray:
    """The mean member length and the mean spring stiffness: the scales of the relaxation's tolerances."""
    lengths = [np.linalg.norm(s.positions[m.j] - s.positions[m.i]) for m in s.members]
    k = [m.stiffness for m in s.members if m.type == "spring" and not isinstance(m.stiffness, str)]
    return np.array([np.mean(lengths), np.mean(k) if k else 1.0])


@jit
def _relax(model, q0, u, params, loads, scales, values):
    # the structure, its scales and the options as data: one program for every structure of a bucket
    return relax(model, q0, u, params, loads, ell=scales[0], k=scales[1], opts=from_values(values))


def prepare(s, *, options: Options | None = None, bucket=None, solver: str = "auto") -> Tensegrity | large.Large:
    """Build the nodal model of ``s`` (a :class:`~tensejax.structure.Structure`, a description dict
    or a path to a JSON file) and find its reference equilibrium from the drawing. ``bucket``: the sizes
    to pad it to (a :class:`~tensejax.models.arrays.Bucket`; default the smallest that holds it,
    :func:`~tensejax.models.arrays.bucket_of`): every structure of a bucket shares its compiled programs.
    ``solver``: ``"dense"`` (the compiled, batched engine), ``"sparse"`` (:mod:`tensejax.analyses.large`: sparse
    matrices, for structures of thousands of members) or ``"auto"``: sparse where the bucket's KKT system has
    more than :data:`~tensejax.analyses.large.SPARSE_ABOVE` unknowns.
    An equal description with equal options gives the same prepared structure (the last eight are kept)."""
    if not isinstance(s, description.Structure):
        s = description.from_dict(s) if isinstance(s, dict) else description.load(s)
    if solver not in ("auto", "dense", "sparse"):
        raise ValueError(f"solver must be 'auto', 'dense' or 'sparse', got {solver!r}")
    if solver == "auto":
        b = arrays.bucket_of(s) if bucket is None else arrays.Bucket(*bucket)
        solver = "sparse" if b.coordinates + b.constraints > large.SPARSE_ABOVE else "dense"
    if solver == "sparse":
        return large.prepare(s, options or Options())
    return _prepared(json.dumps(s.to_dict()), options or Options(), None if bucket is None else tuple(bucket))


@functools.lru_cache(maxsize=8)
def _prepared(text: str, opts: Options, bucket) -> Tensegrity:
    s = description.from_dict(json.loads(text))
    lay = arrays.layout(s, bucket)
    params, loads, u = arrays.params_of(s), jnp.asarray(s.loads, dtype=float), arrays.inputs_of(s)
    refuse_unbalanced(lay, loads, params)
    n, P = lay.bucket.coordinates, lay.first
    r = _relax(
        nodal.model(lay), np.zeros(n), u, lay.pad_params(params), lay.pad_loads(loads),
        _scales(s), option_values(opts),
    )  # fmt: skip
    z = np.asarray(r.z)
    return Tensegrity(
        structure=s,
        layout=lay,
        model=nodal.model(lay, q_ref=z[:n]),
        params=params,
        loads=loads,
        inputs=u,
        z_ref=jnp.asarray(np.concatenate([z[lay.coordinates], z[n + P :]])),
        status=int(r.status),
        residual=float(r.residual),
    )


#: bytes that one point of a structure's solve program holds per squared unknown of its KKT system (n_z^2):
#: 16 to 32 floats measured (``Compiled.memory_analysis``, benchmarks/memory.py)
LANE_BYTES = 8 * 32


def lane_bytes(t: Tensegrity) -> int:
    """The memory one point of ``t``'s solve program holds: :data:`LANE_BYTES` per squared unknown."""
    return LANE_BYTES * (t.model.n_q + t.model.n_constraints) ** 2


#: bytes a chunk of a structure's points may hold at most: beyond a few lanes of a large structure, more lanes
#: in one program only cost memory (each lane's work is whole matrices already)
CHUNK_BYTES = 256 * 2**20


def chunk_of(t: Tensegrity, chunk: int) -> int:
    """The points per chunk of ``t``'s programs: ``chunk``, or fewer (1 or a size of
    :data:`~tensejax.engine.batch.SMALL_CHUNKS`) where a chunk would hold more than :data:`CHUNK_BYTES`, or the
    chunks that run at once (:data:`~tensejax.engine.batch.RUNNERS`) more than half the memory available.
    ValueError where not even one point fits."""
    available = memory_available() // (2 * RUNNERS)
    budget = min(available, CHUNK_BYTES) if available else CHUNK_BYTES
    need = lane_bytes(t)
    if need * chunk <= budget:
        return chunk
    if available and need > available:
        n_z = t.model.n_q + t.model.n_constraints
        raise ValueError(
            f"structure {t.structure.name!r} ({n_z} unknowns in its bucket) needs about {need / 2**30:.2f} GiB per "
            f"equilibrium, more than the {available / 2**30:.2f} GiB of memory available to it"
        )
    return max(c for c in (1, *SMALL_CHUNKS) if c == 1 or c * need <= budget)


def _reference_starts(t: Tensegrity, shape):
    q = t.model.data.q_ref
    return broadcast_to(t.inputs, shape + t.inputs.shape), broadcast_to(q, shape + q.shape)


def starts(t: Tensegrity, u, opts: Options, chunk: int = DEFAULT_CHUNK, spacing: float | None = ANCHOR_SPACING):
    """Where the continuation of each point of a batch of inputs u (..., n_inputs) starts: (u0, q0), an
    equilibrium q0 of the reference problem (the described parameters and loads) at inputs u0.

    The inputs are rounded to the nearest node of a lattice through the reference inputs, of spacing
    ``spacing`` times each reference input (``spacing`` itself where that input is 0). A point whose
    node is the reference, or that lies on its node (to 1e-6 of the spacing, as the points of a grid
    aligned with the lattice do), starts at the reference; the others start from the equilibrium at
    their node (an *anchor*), which is solved first, once per node, by continuation from the reference.
    Each point's path is then reference -> its node -> its inputs: a function of its own inputs only,
    whatever else the batch holds, and short, so that most points need one increment. An anchor that
    fails sends its points back to the reference (the straight path). ``spacing=None``: every point starts at the
    reference. Under a transformation (jit, grad, vmap of traced inputs) the nodes are unknown until the
    program runs, so every point starts at the reference; where the equilibrium branch is unique, both
    paths reach the same equilibrium (to the tolerance)."""
    shape = u.shape[:-1]
    u0, q0 = _reference_starts(t, shape)
    if spacing is None or not t.inputs.size or isinstance(u, jax.core.Tracer) or not u.size:
        return u0, q0
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"anchor spacing must be finite and > 0 (or None), got {spacing}")
    ref = np.asarray(t.inputs)
    h = spacing * np.where(ref != 0, np.abs(ref), 1.0)
    flat = np.asarray(u).reshape(-1, ref.size)
    offset = np.where(np.isfinite(flat), (flat - ref) / h, 0.0)
    node = np.rint(offset)
    # a point on its node (to 1e-6 of the spacing) gains nothing from an anchor: the straight path
    node[np.all(np.abs(offset - node) <= 1e-6, axis=1)] = 0.0
    nodes, which = np.unique(node, axis=0, return_inverse=True)
    far = np.flatnonzero(np.any(nodes != 0, axis=1))
    if not far.size:
        return u0, q0
    at = ref + nodes[far] * h
    # a lone anchor runs twice, so that the anchors of every structure of a bucket share one (16-lane) program
    # whatever their count (a single point has a program of its own, batch.SMALL_CHUNKS)
    on_device = jax.device_put(np.repeat(at, 2, axis=0) if len(at) == 1 else at)
    e = t.solved(*t.arguments(on_device, None, None), opts, chunk, rule=None)
    e = jax.tree.map(lambda a: np.asarray(a)[: len(at)], e)
    found = (np.asarray(e.status) == Status.CONVERGED)[:, None]
    table_u = np.broadcast_to(ref, nodes.shape).copy()
    table_q = np.broadcast_to(t.model.data.q_ref, (len(nodes), t.model.n_q)).copy()
    table_u[far] = np.where(found, at, ref)
    table_q[far] = np.where(found, np.asarray(e.q), table_q[far])
    which = which.reshape(-1)
    return jax.device_put((table_u[which].reshape(u0.shape), table_q[which].reshape(q0.shape)))


#: a structure free to move rigidly is UNBALANCED where its gauge holds it with more than this fraction of its
#: largest member force (the solver's residual is some 1e-12 of it)
GAUGE_TOLERANCE = 1e-7


def _result(t: Tensegrity, e: Equilibrium) -> Equilibrium:
    """The structure's own entries of a padded solve's equilibrium ``e``; UNBALANCED where the gauge of a structure
    free to move rigidly carries a load."""
    lay = t.layout
    if len(lay.gauge):
        scale = jnp.max(jnp.abs(e.member_force), axis=-1)
        held = arrays.gauge_reaction(lay, e.lam) > GAUGE_TOLERANCE * scale
        e = e._replace(status=jnp.where((e.status == Status.CONVERGED) & held, Status.UNBALANCED, e.status))
    return lay.unpad(e)


def dense_only(t, what: str) -> None:
    """Refuse (ValueError, one line) an analysis that the sparse path (:mod:`tensejax.analyses.large`) does not have."""
    if isinstance(t, large.Large):
        raise large.unavailable(t, what)


def require_reference(t: Tensegrity) -> None:
    """Refuse (ValueError) to analyse a structure whose reference equilibrium was not found."""
    if t.status != Status.CONVERGED:
        raise ValueError(
            f"structure {t.structure.name!r}: no stable equilibrium found from the drawing "
            f"({Status(t.status).name.lower()}: {Status(t.status).message}); redraw it closer to one"
        )


def solve(
    t: Tensegrity,
    inputs=None,
    *,
    params: StructureParams | None = None,
    loads=None,
    criterion: str | None = None,
    tol: float | None = None,
    options: Options | None = None,
    chunk: int = DEFAULT_CHUNK,
    throw: bool = False,
    anchor_spacing: float | None = ANCHOR_SPACING,
    start: Equilibrium | None = None,
) -> StructureEquilibrium:
    """The equilibria of structure ``t`` at ``inputs`` (..., n_inputs) or a dict name -> value(s),
    under ``params`` (a :class:`StructureParams`, default the described ones) and node ``loads``
    (..., N, 3) or a dict node -> force (default the described ones). Any leading batch shape;
    a status per point. Each point's continuation starts from the anchor of its inputs
    (:func:`starts`, ``anchor_spacing``), or, with ``start`` (an :class:`Equilibrium` of a previous solve under the
    same params and loads), from it along the inputs alone (tracking). Differentiable (forward and reverse) in
    inputs, every params leaf and loads (:func:`tensejax.analyses.subject.solve`)."""
    require_reference(t)
    opts = solver_options(options, criterion=criterion, tol=tol)
    return subject.solve(t, inputs, params, loads, opts, chunk=chunk, rule=anchor_spacing, start=start, throw=throw)


def track(
    t: Tensegrity,
    path,
    *,
    params: StructureParams | None = None,
    loads=None,
    start: Equilibrium | None = None,
    criterion: str | None = None,
    tol: float | None = None,
    options: Options | None = None,
) -> Equilibrium:
    """Equilibria of structure ``t`` along a path of inputs ``path`` (..., T, n_inputs), or a dict name -> values
    (..., T), step by step as :func:`tensejax.track` (:func:`tensejax.analyses.subject.track`): each point from the
    last, the first by :func:`solve` or from ``start`` (an equilibrium under the same params and loads); the path
    is not followed past a point that fails. One compiled program for the whole path; differentiable like
    :func:`solve`."""
    dense_only(t, "track")
    require_reference(t)
    return subject.track(t, path, params, loads, solver_options(options, criterion=criterion, tol=tol), start=start)


def inverse(
    t: Tensegrity,
    x,
    *,
    params: StructureParams | None = None,
    loads=None,
    criterion: str | None = None,
    tol: float | None = None,
    options: Options | None = None,
    chunk: int = DEFAULT_CHUNK,
    throw: bool = False,
) -> StructureEquilibrium:
    """Inverse statics (Sec. 3.2, Eq. 16): the inputs and equilibria that put the output point at
    ``x`` (..., 3), by continuation of the output along the straight path from the reference. Needs
    as many inputs as output coordinates (3)."""
    dense_only(t, "inverse statics")
    require_reference(t)
    opts = solver_options(options, criterion=criterion, tol=tol)
    return subject.inverse(t, x, params, loads, opts, chunk=chunk, throw=throw)


NodeCompliance = Compliance
"""A structure's compliance is a :class:`~tensejax.analyses.subject.Compliance` (the name kept): ``full``
(..., 3n, 3n) = dx/df of the n requested nodes stacked, ``blocks`` (..., n, 3, 3) each node's own block, NaN
unless the equilibrium's ``status`` (...,) is CONVERGED."""


def compliance(
    t: Tensegrity,
    nodes,
    inputs=None,
    *,
    params=None,
    loads=None,
    options: Options | None = None,
    chunk: int = DEFAULT_CHUNK,
) -> NodeCompliance:
    """Exact compliance at ``nodes`` (a node name or a list of them) of the equilibria at ``inputs``
    (as :func:`solve`): G J^-1 [G^T; 0] with J the KKT matrix and G = dx_nodes/dq, one factorisation
    per point for every node and direction, as the 3-PUPS's (Sec. 3.4, :func:`tensejax.analyses.subject.compliance`).
    Stiffness along a unit direction d at node i is 1 / (d^T C_ii d)."""
    require_reference(t)
    names = [nodes] if isinstance(nodes, str) else list(nodes)
    index = np.array([t.structure.node(n) for n in names], dtype=np.int32)
    return subject.compliance(t, index, inputs, params, loads, solver_options(options), chunk=chunk)


def reactions(t: Tensegrity, e: Equilibrium, *, params: StructureParams | None = None, loads=None) -> jax.Array:
    """The forces (..., N, 3) that the supports exert on the nodes at the equilibria ``e`` of ``solve(t, ...)``
    under the same ``params`` and ``loads``: what balances the loads, the nodes' weights and the members' forces
    at each node (zero, to the solver's tolerance, at a node that no support holds). A structure free to move
    rigidly is held by its gauge (:func:`tensejax.models.arrays.rigid_motions`), whose reactions are zero when its
    loads are self-balanced."""
    s = t.structure
    f = node_loads(t, loads)
    p = t.params if params is None else StructureParams(*(jnp.asarray(v, dtype=float) for v in params))
    batch = e.rho.shape[:-1]
    mass = jnp.stack(
        [e.rho[..., s.input_names.index(m)] if isinstance(m, str) else jnp.broadcast_to(p.mass[..., k], batch)
         for k, m in enumerate(s.masses)], axis=-1)  # fmt: skip
    C = np.zeros((len(s.members), len(s.node_names)))
    C[np.arange(len(s.members)), [m.j for m in s.members]] = 1.0
    C[np.arange(len(s.members)), [m.i for m in s.members]] = -1.0
    d = jnp.einsum("mn,...nk->...mk", C, e.nodes)
    pull = e.member_force[..., None] * d / e.member_length[..., None]  # tension pulls node i towards j
    weight = mass[..., None] * jnp.asarray(p.gravity)[..., None, :]
    return jnp.einsum("mn,...mk->...nk", C, pull) - f - weight


def _relaxed(opts, model, scales, q0):
    """One drawing (q0, the displacement from the described one) relaxed to an equilibrium at the described
    inputs, parameters and loads (padded to the bucket)."""
    d = model.data
    n, theta = model.n_q, (d.u_ref, d.params_ref, d.loads_ref)
    r = relax(model, q0, *theta, ell=scales[0], k=scales[1], opts=opts)
    q, lam = r.z[:n], r.z[n:]
    J = jax.jacfwd(kkt_residual, argnums=2)(model, False, r.z, theta)
    force = actuator_force(model, q, lam, *theta)
    info = model.describe(q, lam, d.u_ref, d.params_ref, force)
    return Equilibrium(
        x=model.output(q, d.u_ref, d.params_ref),
        q=q,
        lam=lam,
        rho=d.u_ref,
        nodes=info.nodes,
        cable_tension=info.cable_tension,
        actuator_force=force,
        spring_length=info.spring_length,
        member_length=info.member_length,
        member_force=info.member_force,
        residual=r.residual,
        iterations=r.iterations,
        min_reduced_hessian_eig=reduced_hessian_min_eig(J[:n, :n], J[n:, :n], d.padded),
        stable=r.status == Status.CONVERGED,
        status=r.status,
        load_factor=jnp.ones(()),
    )


def from_drawings(t: Tensegrity, positions, *, options: Options | None = None) -> Equilibrium:
    """Equilibria found from many drawings of the same structure in one batch: ``positions``
    (..., N, 3) are projected onto each node's support (a fixed node stays, a line or plane node moves
    along it) and relaxed (:func:`tensejax.engine.relax.relax`) at the described inputs, parameters and
    loads. Where no equilibrium is near, the status says so."""
    dense_only(t, "from_drawings")
    s = t.structure
    x = jnp.asarray(positions, dtype=float)
    if x.shape[-2:] != s.positions.shape:
        raise ValueError(f"positions must have shape (..., {len(s.node_names)}, 3), got {x.shape}")
    q0 = nodal.project(t.model.data, np.asarray(x - s.positions))
    point = Point(_relaxed, (options or Options(),))
    e = map_points(point, (q0,), q0.shape[:-1], chunk_of(t, DEFAULT_CHUNK), shared=(t.model, _scales(s)))
    return _result(t, e)
