"""Analyses of any described structure: equilibrium, inverse statics, compliance and stiffness at any
node, workspace maps over input grids. Batched and differentiable like the 3-PUPS front end
(:mod:`tensejax.statics`), on the nodal model (:mod:`tensejax.mechanisms.nodal`).

``prepare(structure)`` finds the reference equilibrium from the drawing (:func:`tensejax.relax.relax`);
every other solve starts there and follows the straight input path to the requested inputs (the
paper's actuator-path continuation, Sec. 3.1), then ramps parameters and loads.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import loads, vibrations
from . import structure as description
from .batch import DEFAULT_CHUNK, Point, broadcast_leaves, jit, map_points
from .continuation import Options
from .equilibrium import detached_unless, solve_direct, solve_inverse
from .kkt import kkt_residual, reduced_hessian_min_eig
from .mechanisms import nodal
from .mechanisms.nodal import StructureParams
from .model import Model
from .relax import relax
from .solution import Equilibrium, Status
from .statics import _finish, _options
from .stiffness import node_response


@dataclasses.dataclass(frozen=True, eq=False)
class Tensegrity:
    """A structure ready for analysis: its layout, its engine model and the reference equilibrium
    ``z_ref`` at the described inputs, parameters and loads (``status`` says whether it was found)."""

    structure: description.Structure
    layout: nodal.Layout
    model: Model
    params: StructureParams
    loads: jax.Array
    inputs: jax.Array
    z_ref: jax.Array
    status: int
    residual: float

    @property
    def x_ref(self) -> jax.Array:
        return self.model.output(self.z_ref[: self.model.n_q], self.inputs, self.params)


class StructureEquilibrium(NamedTuple):
    """An equilibrium of a structure; every field keeps the batch shape.

    nodes (..., N, 3); member_length, member_force (..., M) in member order, tension positive;
    output (..., 3) the effector point; inputs (..., n_inputs); the rest as
    :class:`~tensejax.Equilibrium` (``equilibrium`` holds the engine's result: q, lambda, ...).
    """

    nodes: jax.Array
    member_length: jax.Array
    member_force: jax.Array
    output: jax.Array
    inputs: jax.Array
    residual: jax.Array
    min_reduced_hessian_eig: jax.Array
    stable: jax.Array
    status: jax.Array
    load_factor: jax.Array
    equilibrium: Equilibrium


def _scales(s: description.Structure) -> tuple[float, float]:
    lengths = [np.linalg.norm(s.positions[m.j] - s.positions[m.i]) for m in s.members]
    k = [m.stiffness for m in s.members if m.type == "spring" and not isinstance(m.stiffness, str)]
    return float(np.mean(lengths)), float(np.mean(k)) if k else 1.0


@jit(static_argnames=("model", "ell", "k", "opts"))
def _relax(model, q0, u, params, loads, ell, k, opts):
    return relax(model, q0, u, params, loads, ell=ell, k=k, opts=opts)


def prepare(s, *, options: Options | None = None) -> Tensegrity:
    """Build the nodal model of ``s`` (a :class:`~tensejax.structure.Structure`, a description dict
    or a path to a JSON file) and find its reference equilibrium from the drawing."""
    if not isinstance(s, description.Structure):
        s = description.from_dict(s) if isinstance(s, dict) else description.load(s)
    opts = options or Options()
    lay = nodal.layout(s)
    params, loads, u = nodal.params_of(s), jnp.asarray(s.loads, dtype=float), nodal.inputs_of(s)
    ell, k = _scales(s)
    r = _relax(nodal.model(lay), jnp.zeros(lay.n_q), u, params, loads, ell, k, opts)
    q_ref = r.z[: lay.n_q]
    return Tensegrity(
        structure=s,
        layout=lay,
        model=nodal.model(lay, q_ref, u, params, loads),
        params=params,
        loads=loads,
        inputs=u,
        z_ref=r.z,
        status=int(r.status),
        residual=float(r.residual),
    )


def _inputs(t: Tensegrity, inputs) -> jax.Array:
    """Inputs as an array (..., n_inputs) from None (the described ones), a dict name -> value(s) (the
    others stay as described) or an array."""
    names = t.structure.input_names
    if inputs is None:
        return t.inputs
    if isinstance(inputs, dict):
        unknown = set(inputs) - set(names)
        if unknown:
            raise ValueError(f"unknown input {sorted(unknown)[0]!r} (inputs: {', '.join(names) or 'none'})")
        if not inputs:
            return t.inputs
        values = [jnp.asarray(inputs.get(n, t.inputs[k]), dtype=float) for k, n in enumerate(names)]
        shape = jnp.broadcast_shapes(*(v.shape for v in values))
        return jnp.stack([jnp.broadcast_to(v, shape) for v in values], axis=-1)
    u = jnp.asarray(inputs, dtype=float)
    if u.ndim == 0 or u.shape[-1] != len(names):
        raise ValueError(f"inputs must have shape (..., {len(names)}) ({', '.join(names)}), got {u.shape}")
    return u


def node_loads(t: Tensegrity, loads) -> jax.Array:
    """Node loads (..., N, 3) from None (the described ones), a dict node -> [fx, fy, fz] (replacing
    the described loads) or an array."""
    if loads is None:
        return t.loads
    if isinstance(loads, dict):
        f = np.zeros_like(np.asarray(t.loads))
        for name, v in loads.items():
            f[t.structure.node(name)] = np.asarray(v, dtype=float)
        return jnp.asarray(f)
    f = jnp.asarray(loads, dtype=float)
    if f.shape[-2:] != t.loads.shape:
        raise ValueError(f"loads must have shape (..., {t.loads.shape[0]}, 3), got {f.shape}")
    return f


def _broadcast(t: Tensegrity, u, params, loads):
    params = t.params if params is None else StructureParams(*(jnp.asarray(v, dtype=float) for v in params))
    shape = jnp.broadcast_shapes(
        u.shape[:-1],
        loads.shape[:-2],
        *(jnp.shape(a)[: jnp.ndim(a) - jnp.ndim(b)] for a, b in zip(params, t.params, strict=True)),
    )
    params = broadcast_leaves(params, shape, StructureParams(*(jnp.ndim(b) for b in t.params)))
    return jnp.broadcast_to(u, shape + u.shape[-1:]), params, jnp.broadcast_to(loads, shape + loads.shape[-2:]), shape


def _member_forces(t: Tensegrity, e: Equilibrium, params) -> jax.Array:
    return nodal.member_forces(t.layout, e.q, e.lam, e.rho, params)


def _point(t: Tensegrity, opts, inverse, nodes, target, p, f):
    """One point: the equilibrium, every member's force and, with ``nodes`` (a tuple of node indices),
    the compliance of those nodes (3n x 3n, :func:`tensejax.stiffness.node_response`)."""
    if inverse:
        e = solve_inverse(t.model, target, p, f, opts, x_start=t.x_ref)
    else:
        e = solve_direct(t.model, target, p, f, opts, u_start=t.inputs)
    p, f = detached_unless(jnp.isfinite(e.residual), (p, f))  # nothing found: no derivative either
    node_map = lambda q, u: nodal.positions(t.layout, q)[np.asarray(nodes)].reshape(-1)  # noqa: E731
    c = None if nodes is None else node_response(t.model, node_map, e.q, e.lam, e.rho, p, f)
    return e, _member_forces(t, e, p), c


def _batched(t: Tensegrity, target, params, loads, opts, chunk, inverse, nodes=None):
    point = Point(_point, (t, opts, inverse, nodes))
    return map_points(point, (target, params, loads), target.shape[:-1], chunk)


def _result(t: Tensegrity, e: Equilibrium, forces) -> StructureEquilibrium:
    lengths = jnp.vectorize(lambda x: nodal.member_lengths(t.layout, x), signature="(n,c)->(b)")(e.nodes)
    return StructureEquilibrium(
        nodes=e.nodes,
        member_length=lengths,
        member_force=forces,
        output=e.x,
        inputs=e.rho,
        residual=e.residual,
        min_reduced_hessian_eig=e.min_reduced_hessian_eig,
        stable=e.stable,
        status=e.status,
        load_factor=e.load_factor,
        equilibrium=e,
    )


def _require_reference(t: Tensegrity) -> None:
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
) -> StructureEquilibrium:
    """The equilibria of structure ``t`` at ``inputs`` (..., n_inputs) or a dict name -> value(s),
    under ``params`` (a :class:`StructureParams`, default the described ones) and node ``loads``
    (..., N, 3) or a dict node -> force (default the described ones). Any leading batch shape;
    a status per point. Differentiable (forward and reverse) in inputs, every params leaf and loads."""
    _require_reference(t)
    u, params, loads, _ = _broadcast(t, _inputs(t, inputs), params, node_loads(t, loads))
    opts = _options(options, criterion=criterion, tol=tol)
    e, forces, _ = _batched(t, u, params, loads, opts, chunk, False)
    return _finish(_result(t, e, forces), throw)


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
    _require_reference(t)
    if len(t.structure.inputs) != 3:
        raise ValueError(
            f"inverse statics needs 3 inputs (one per output coordinate); {t.structure.name!r} has "
            f"{len(t.structure.inputs)}"
        )
    x = jnp.asarray(x, dtype=float)
    if x.ndim == 0 or x.shape[-1] != 3:
        raise ValueError(f"x must have shape (..., 3), got {x.shape}")
    x, params, loads, _ = _broadcast(t, x, params, node_loads(t, loads))
    e, forces, _ = _batched(t, x, params, loads, _options(options, criterion=criterion, tol=tol), chunk, True)
    return _finish(_result(t, e, forces), throw)


class NodeCompliance(NamedTuple):
    """Compliance of nodes under forces on them (exact linearisation): ``full`` (..., 3n, 3n) = dx/df
    of the n requested nodes stacked, ``blocks`` (..., n, 3, 3) each node's own block; NaN unless the
    equilibrium's ``status`` (...,) is CONVERGED."""

    full: jax.Array
    blocks: jax.Array
    status: jax.Array
    equilibrium: StructureEquilibrium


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
    per point for every node and direction, as the 3-PUPS's (Sec. 3.4). Stiffness along a unit
    direction d at node i is 1 / (d^T C_ii d)."""
    _require_reference(t)
    names = [nodes] if isinstance(nodes, str) else list(nodes)
    index = tuple(t.structure.node(n) for n in names)
    u, params, loads, _ = _broadcast(t, _inputs(t, inputs), params, node_loads(t, loads))
    e, forces, c = _batched(t, u, params, loads, _options(options), chunk, False, index)
    c = jnp.where((e.status == Status.CONVERGED)[..., None, None], c, jnp.nan)
    blocks = jnp.stack([c[..., 3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(len(index))], axis=-3)
    return NodeCompliance(c, blocks, e.status, _result(t, e, forces))


def _relaxed(t: Tensegrity, opts, q0):
    """One drawing (q0, the displacement from the described one) relaxed to an equilibrium."""
    ell, k = _scales(t.structure)
    n, u, p = t.model.n_q, t.inputs, t.params
    r = relax(t.model, q0, u, p, t.loads, ell=ell, k=k, opts=opts)
    q, lam = r.z[:n], r.z[n:]
    x = nodal.positions(t.layout, q)
    J = jax.jacfwd(kkt_residual, argnums=2)(t.model, False, r.z, (u, p, t.loads))
    return StructureEquilibrium(
        nodes=x,
        member_length=nodal.member_lengths(t.layout, x),
        member_force=nodal.member_forces(t.layout, q, lam, u, p),
        output=t.model.output(q, u, p),
        inputs=u,
        residual=r.residual,
        min_reduced_hessian_eig=reduced_hessian_min_eig(J[:n, :n], J[n:, :n]),
        stable=r.status == Status.CONVERGED,
        status=r.status,
        load_factor=jnp.ones(()),
        equilibrium=None,
    )


def from_drawings(t: Tensegrity, positions, *, options: Options | None = None) -> StructureEquilibrium:
    """Equilibria found from many drawings of the same structure in one batch: ``positions``
    (..., N, 3) are projected onto each node's support (a fixed node stays, a line or plane node moves
    along it) and relaxed (:func:`tensejax.relax.relax`) at the described inputs, parameters and
    loads. Where no equilibrium is near, the status says so (``equilibrium`` is None here)."""
    x = jnp.asarray(positions, dtype=float)
    if x.shape[-2:] != t.structure.positions.shape:
        raise ValueError(f"positions must have shape (..., {len(t.structure.node_names)}, 3), got {x.shape}")
    d = (x - t.structure.positions).reshape(x.shape[:-2] + (-1,))
    # the columns of T are orthonormal: d T is the projection onto the free directions
    q0 = d @ t.layout.T
    return map_points(Point(_relaxed, (t, options or Options())), (q0,), q0.shape[:-1])


def allowable_forces(
    t: Tensegrity,
    node: str,
    inputs=None,
    *,
    v1=None,
    v2=None,
    n_v1: int = 24,
    n_v2: int = 12,
    criterion: str = "exact",
    f_max: float = 10.0,
    resolution: float = 1e-3,
    chunk: int = DEFAULT_CHUNK,
) -> loads.AllowableForces:
    """The allowable set of forces at ``node`` (Sec. 3.3, for any structure) at one configuration:
    for each direction (v1, v2) of Eq. 17, the largest magnitude (in force units, up to ``f_max``)
    with an admissible, continuously evolving stable equilibrium, on top of the described loads
    and gravity. One batched continuation of the force from 0 to f_max per direction; it stops in
    (t, t + dt) f_max with dt < 2 min_increment, so the limit is bracketed to ``resolution``."""
    _require_reference(t)
    loads.validate_search(criterion, f_max, resolution)
    k = t.structure.node(node)
    v1, v2, d = loads.direction_grid(v1, v2, n_v1, n_v2)
    u = np.broadcast_to(np.asarray(_inputs(t, inputs)), (len(d), len(t.inputs)))
    f = np.broadcast_to(np.asarray(t.loads), (len(d),) + t.loads.shape).copy()
    f[:, k] += f_max * d
    opts = loads.continuation_options(criterion, f_max, resolution)
    e = solve(t, u, loads=f, options=opts, chunk=chunk)
    status = loads.admitted(e.status, criterion).reshape(len(v1), len(v2))
    t_max = np.where(status == Status.CONVERGED, 1.0, np.asarray(e.equilibrium.load_factor).reshape(status.shape))
    return loads.AllowableForces(v1, v2, t_max * f_max, status, criterion, resolution, f_max)


class WorkspaceMap(NamedTuple):
    """Equilibria over a grid of inputs: ``axes`` name -> grid values of each varied input (the others
    stay as described); every field of ``equilibrium`` has the grid's shape (one axis per varied
    input, in the order given); ``inside`` where the status is CONVERGED (a stable, admissible
    equilibrium): the workspace."""

    axes: dict
    equilibrium: StructureEquilibrium
    inside: np.ndarray


def workspace_map(t: Tensegrity, axes: dict, *, params=None, loads=None, criterion: str | None = None) -> WorkspaceMap:
    """Batched solves over the grid spanned by ``axes`` (input name -> 1-D values): the workspace of
    the structure under its parameters and loads, with the effector point and a status per point."""
    values = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in axes.items()}
    if not values or any(v.ndim != 1 or v.size == 0 for v in values.values()):
        raise ValueError("axes must map input names to non-empty 1-D arrays of values")
    grids = np.meshgrid(*values.values(), indexing="ij")
    e = solve(t, dict(zip(values, grids, strict=True)), params=params, loads=loads, criterion=criterion)
    return WorkspaceMap(values, e, np.asarray(e.status) == Status.CONVERGED)


def _modes(t: Tensegrity, q, lam, u, p, f, rods):
    mass = lambda q, u, p: nodal.mass_matrix(t.layout, u, p, rods)  # noqa: E731
    return vibrations.natural_modes(t.model, mass, q, lam, u, p, f)


def modes(
    t: Tensegrity, inputs=None, *, params=None, loads=None, rod_masses=None, criterion: str | None = None
) -> vibrations.Modes:
    """Small vibrations of a structure about its equilibria at ``inputs`` (as :func:`solve`): natural
    frequencies and mode shapes (in q) from Z^T H Z v = omega^2 Z^T M Z v on the tangent space of the
    bars and cables (:func:`tensejax.vibrations.natural_modes`), M from the node masses and, with
    ``rod_masses`` (member name -> mass), members as uniform thin rods. M must be positive definite on
    the tangent space (every moving node carries mass or is carried by a massive rod): elsewhere the
    frequencies are NaN and the status INVALID_INPUT."""
    rods = np.zeros(len(t.structure.members))
    for name, m in (rod_masses or {}).items():
        if not (np.isfinite(m) and m >= 0):
            raise ValueError(f"rod mass of member {name!r} must be a finite mass >= 0, got {m}")
        rods[t.structure.member(name)] = m
    eq = solve(t, inputs, params=params, loads=loads, criterion=criterion)
    e = eq.equilibrium
    u, p, f, shape = _broadcast(t, e.rho, params, node_loads(t, loads))
    rods = jnp.broadcast_to(jnp.asarray(rods), shape + rods.shape)
    w2, shapes = map_points(Point(_modes, (t,)), (e.q, e.lam, e.rho, p, f, rods), shape)
    ok = e.status == Status.CONVERGED
    massive = jnp.all(jnp.isfinite(w2), axis=-1)
    stable = ok & massive & jnp.all(w2 > 0, axis=-1)
    omega = jnp.where(stable[..., None], jnp.sqrt(jnp.where(stable[..., None], w2, 1.0)), jnp.nan)
    status = jnp.where(ok & ~massive, Status.INVALID_INPUT, jnp.where(ok & ~stable, Status.UNSTABLE, e.status))
    return vibrations.Modes(
        jnp.where(ok[..., None], w2, jnp.nan),
        omega,
        omega / (2 * np.pi),
        jnp.where(stable[..., None, None], shapes, jnp.nan),
        status.astype(jnp.int32),
        e,
    )
