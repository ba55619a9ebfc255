"""A structure as the arrays its nodal model (:mod:`tensejax.models.nodal`) reads, padded to a size bucket.

**A structure is data.** Everything the nodal model computes from enters its functions as arrays
(:class:`Data`): drawn positions, support bases, member ends, kinds and flags, every number, and the
reference problem. Their shapes are rounded up to a :class:`Bucket` with inert, exact padding, so that one
compiled program serves every structure of a bucket:

- padded nodes sit at the origin with no coordinate, mass or load; padded springs and members join no
  node (zero rows of the incidence matrices) and have zero stiffness (no energy, no force);
- a padded constraint ``c`` pins a padded coordinate, ``phi_c = q_c``: the constraints are ordered padded
  first, so padded constraint c pins coordinate c, and its multiplier is 0 at every equilibrium (the
  KKT matrix holds the block [[1, 1], [1, 0]] for the pair, decoupled from the rest);
- a structure whose supports leave it rigid-body motions (:func:`rigid_motions`; six for a free-standing
  one) holds them by as many linear constraints ``g_r^T q = 0`` after the padded ones (the *gauge*: the
  nodes' mean displacement and mean rotation along those motions stay zero); their multipliers are the
  gauge's reactions, zero when the loads are self-balanced (:func:`unbalanced` refuses loads that do work
  on a rigid motion);
- every padded coordinate has the energy q^2 / 2 and no load, so it stays 0; those not pinned are
  directions of the tangent space, decoupled with curvature 1, which the eigenvalue tests set aside
  (:meth:`~tensejax.engine.model.Model.padded`).

The coordinates are ordered [pinned padding, the structure's own, free padding], the multipliers
[padding, gauge, the structure's own]: every elimination of the engine (LU, Householder bases, symmetric pivots)
then meets the padding as exact, separate blocks.

"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

from ..structures.description import Structure


class StructureParams(NamedTuple):
    """Every numeric field of a structure, differentiable: spring ``stiffness`` and ``rest_length``
    (springs in member order), ``length`` of bars and cables (in member order), node ``mass``,
    ``gravity`` (3,). Entries driven by an input hold its reference value and are ignored."""

    stiffness: jax.Array
    rest_length: jax.Array
    length: jax.Array
    mass: jax.Array
    gravity: jax.Array


def support_basis(kind: str, direction) -> np.ndarray:
    """B_k (3 x d_k): the directions in which a node may move."""
    if kind == "fixed":
        return np.zeros((3, 0))
    if kind == "free":
        return np.eye(3)
    d = np.asarray(direction, dtype=float)
    if kind == "line":
        return d[:, None]
    # plane: two orthonormal vectors perpendicular to the normal d
    helper = np.eye(3)[np.argmin(np.abs(d))]
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(d, e1)], axis=1)


def node_map(s: Structure) -> sp.csr_matrix:
    """The structure's own coordinate map (3N, n_q), sparse: node displacements = T q, the bases B_k in the rows
    of node k."""
    bases = [support_basis(kind, d) for kind, d in s.supports]
    return sp.block_diag(bases, format="csr") if bases else sp.csr_matrix((0, 0))


def rigid_fields(x, centre):
    """The six rigid-body velocity fields (3N, 6) of nodes at x (N, 3): translations along x, y, z and rotations
    about the axes through ``centre`` (numpy or jax.numpy, as x)."""
    xp = jnp if isinstance(x, jax.Array) else np
    r = x - centre
    zero, one = xp.zeros(x.shape[0]), xp.ones(x.shape[0])
    fields = [xp.stack([one, zero, zero], 1), xp.stack([zero, one, zero], 1), xp.stack([zero, zero, one], 1)]
    fields += [xp.stack([zero, -r[:, 2], r[:, 1]], 1), xp.stack([r[:, 2], zero, -r[:, 0]], 1),
               xp.stack([-r[:, 1], r[:, 0], zero], 1)]  # fmt: skip
    return xp.stack([f.reshape(-1) for f in fields], axis=1)


def rigid_motions(s: Structure) -> tuple[np.ndarray, np.ndarray]:
    """The rigid-body motions that the supports of ``s`` allow: an orthonormal basis G (r, n_q) of their
    coordinates q (0 <= r <= 6: six for a structure without supports, fewer on lines and planes, none once it
    is held), and the combinations A (6, r) of the rigid fields about the drawn centroid
    (:func:`rigid_fields`) that they are, G^T = T^T V A: the fields that every node's support lets it follow
    (at any position on its support, for the centre stays the drawn centroid)."""
    T, V = node_map(s), rigid_fields(s.positions, s.positions.mean(axis=0))
    scale = max(1.0, float(np.max(np.abs(V))))
    # combinations a of the six fields with V a in the range of T (orthonormal columns): (I - T T^T) V a = 0
    _, sv, Wt = np.linalg.svd(V - T @ (T.T @ V), full_matrices=False)
    a = Wt[np.sum(sv > 1e-9 * scale) :].T
    U, sv, Wt = np.linalg.svd(T.T @ (V @ a), full_matrices=False)
    keep = sv > 1e-9 * scale
    return U[:, keep].T, a @ Wt[keep].T / sv[keep]


def size_step(n: int) -> int:
    """The smallest size of the ladder 4, 5, 6, 7, 8, 10, 12, 14, 16, 20, ... (four steps to an octave) that holds
    n: padding costs at most a quarter again. The sizes of the KKT system (coordinates, constraints), whose
    factorisation costs their cube."""
    k = 4
    while k < n:
        k += 1 << max(k.bit_length() - 3, 0)
    return k


def cheap_step(n: int) -> int:
    """The smallest power of two, at least 16, that holds n: the sizes that cost linearly (nodes, springs), where
    coarse steps let more structures share a bucket."""
    return max(16, 1 << max(n - 1, 0).bit_length())


class Bucket(NamedTuple):
    """The sizes a structure is padded to: nodes, free ``coordinates``, ``constraints`` (bars and cables),
    springs, members (the springs' and the constraints' sizes together), and its ``inputs`` (exact, not
    padded). One compiled program per bucket."""

    nodes: int
    coordinates: int
    constraints: int
    springs: int
    members: int
    inputs: int


def bucket_of(s: Structure) -> Bucket:
    """The smallest :class:`Bucket` of ``s``: coordinates and constraints on the ladder of :func:`size_step`,
    nodes and springs on that of :func:`cheap_step`."""
    n_q = sum(support_basis(kind, d).shape[1] for kind, d in s.supports)
    springs = sum(m.elastic for m in s.members)
    gauge = len(rigid_motions(s)[0])
    constraints = size_step(len(s.members) - springs + gauge)
    pinned = constraints - (len(s.members) - springs) - gauge
    return Bucket(
        nodes=cheap_step(len(s.node_names)),
        coordinates=size_step(n_q + pinned),
        constraints=constraints,
        springs=cheap_step(springs),
        members=cheap_step(springs) + constraints,
        inputs=len(s.inputs),
    )


class Data(NamedTuple):
    """A structure as the arrays its model reads (module docstring), padded to its bucket: node ``positions``
    (N, 3) and the coordinate map ``T`` (3N, n_q), x = p + T q (the bases B_k in the rows of node k);
    ``padded`` (n_q,), 1 for padding coordinates; springs: incidence ``springs`` (S, N) (d = x_j - x_i as
    its row times x), ``tension_only``; constraints: incidence ``constraints`` (C, N), ``cable``,
    ``compression_only``, ``linear`` (C, n_q), the linear part of each (a padded pin, the gauge); every member's
    incidence ``members`` (M, N), and where springs and constraints sit in member order (``spring_member``,
    ``constraint_member``; M for padding);
    ``src``, a :class:`StructureParams` of the input index that drives each entry (-1: none); ``output``
    (N,), the weights of the effector point; the reference problem ``q_ref``, ``u_ref``, ``params_ref`` and
    ``loads_ref``. Dense matrices: the dense linear algebra of the engine needs no less."""

    positions: jax.Array
    T: jax.Array
    padded: jax.Array
    springs: jax.Array
    tension_only: jax.Array
    constraints: jax.Array
    cable: jax.Array
    compression_only: jax.Array
    linear: jax.Array
    members: jax.Array
    spring_member: jax.Array
    constraint_member: jax.Array
    src: StructureParams
    output: jax.Array
    q_ref: jax.Array
    u_ref: jax.Array
    params_ref: StructureParams
    loads_ref: jax.Array


def _pad_to(a, n: int, value=0, front: bool = False):
    """``a`` padded along its first axis to n entries of ``value`` (before its own with ``front``)."""
    xp = np if isinstance(a, np.ndarray) else jnp
    extra = n - a.shape[0]
    fill = xp.full((extra,) + a.shape[1:], value, dtype=a.dtype)
    return xp.concatenate([fill, a] if front else [a, fill])


def _xp(tree):
    """jax.numpy where ``tree`` holds a traced array, else numpy: padding on the host costs no compilation
    (an eager jnp.pad compiles a program for each new batch shape)."""
    return jnp if any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves(tree)) else np


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    """Where a structure's own entries sit in its padded arrays (static, numpy), and the padding and
    unpadding of what the user gives and reads: ``pinned`` padding coordinates and constraints first, then
    the gauge constraints, the structure's ``n_q`` coordinates and its constraints."""

    structure: Structure
    bucket: Bucket
    n_q: int  # the structure's own free coordinates
    pinned: int  # padding constraints, each pinning a padding coordinate (the first ones)
    springs: np.ndarray  # member indices of the springs (and elastic bars and cables)
    constraints: np.ndarray  # member indices of rigid bars and cables
    gauge: np.ndarray  # (r, n_q): the rigid motions the supports allow (:func:`rigid_motions`)
    combos: np.ndarray  # (6, r): the same as combinations of the rigid fields about the drawn centroid

    @property
    def coordinates(self) -> slice:
        """The structure's own coordinates in the padded q."""
        return slice(self.pinned, self.pinned + self.n_q)

    @property
    def first(self) -> int:
        """Where the structure's own constraints start among the padded ones (after padding and gauge)."""
        return self.pinned + len(self.gauge)

    def pad_params(self, p: StructureParams) -> StructureParams:
        """User parameters (any leading batch axes) padded to the bucket with zeros, the padding constraints
        first."""
        b, xp = self.bucket, _xp(p)

        def pad(a, n, front=False):
            a = xp.asarray(a, dtype=float)
            width = [(0, 0)] * (a.ndim - 1) + [(n - a.shape[-1], 0) if front else (0, n - a.shape[-1])]
            return xp.pad(a, width)

        return StructureParams(
            stiffness=pad(p.stiffness, b.springs),
            rest_length=pad(p.rest_length, b.springs),
            length=pad(p.length, b.constraints, front=True),
            mass=pad(p.mass, b.nodes),
            gravity=xp.asarray(p.gravity, dtype=float),
        )

    def pad_loads(self, f):
        """Node loads (..., N, 3) padded to (..., nodes, 3) with zeros."""
        xp = _xp(f)
        f = xp.asarray(f, dtype=float)
        return xp.pad(f, [(0, 0)] * (f.ndim - 2) + [(0, self.bucket.nodes - f.shape[-2]), (0, 0)])

    def unpad(self, e):
        """An :class:`~tensejax.engine.solution.Equilibrium` of the padded model with the structure's own entries
        only: q, lambda, nodes, cable tensions, spring lengths, member lengths and forces."""
        s = self.structure
        m, members = len(self.constraints), len(s.members)
        return e._replace(
            q=e.q[..., self.coordinates],
            lam=e.lam[..., self.first : self.first + m],
            nodes=e.nodes[..., : len(s.node_names), :],
            cable_tension=e.cable_tension[..., self.first : self.first + m],
            spring_length=e.spring_length[..., : len(self.springs)],
            member_length=e.member_length[..., :members],
            member_force=e.member_force[..., :members],
        )

    def pad_q(self, q):
        """The structure's own coordinates (..., n_q) in the padded q (zeros elsewhere)."""
        xp = _xp(q)
        q = xp.asarray(q, dtype=float)
        return xp.pad(q, [(0, 0)] * (q.ndim - 1) + [(self.pinned, self.bucket.coordinates - self.coordinates.stop)])

    def pad_lam(self, lam):
        """The structure's own multipliers (..., m) in the padded lambda (zeros for the padding and the gauge,
        first)."""
        xp = _xp(lam)
        lam = xp.asarray(lam, dtype=float)
        return xp.pad(lam, [(0, 0)] * (lam.ndim - 1) + [(self.first, 0)])


def layout(s: Structure, bucket: Bucket | None = None) -> Layout:
    """The :class:`Layout` of ``s`` in ``bucket`` (default :func:`bucket_of`; a larger one pads more)."""
    least = bucket_of(s)
    bucket = least if bucket is None else Bucket(*bucket)
    if bucket.inputs != least.inputs or any(b < a for a, b in zip(least, bucket, strict=True)):
        raise ValueError(f"structure {s.name!r} needs a bucket of at least {tuple(least)}, got {tuple(bucket)}")
    springs = np.array([k for k, m in enumerate(s.members) if m.elastic], dtype=int)
    cons = np.array([k for k, m in enumerate(s.members) if not m.elastic], dtype=int)
    gauge, combos = rigid_motions(s)
    n_q = gauge.shape[1]
    pinned = bucket.constraints - len(cons) - len(gauge)
    if bucket.coordinates < n_q + pinned:
        raise ValueError(f"structure {s.name!r} needs at least {n_q + pinned} coordinates in its bucket")
    return Layout(s, bucket, n_q, pinned, springs, cons, gauge, combos)


def unbalanced(lay: Layout, loads, mass, gravity) -> str | None:
    """Why the loads (..., N, 3), with the weights of the node masses (..., N) under gravity (..., 3), cannot be
    carried by a structure that may translate rigidly (:func:`rigid_motions`): the worst point's resultant,
    where it does work on an allowed translation; None where it does not. (Whether their moment balances
    depends on the equilibrium's geometry: :data:`~tensejax.engine.solution.Status.UNBALANCED` says where the
    gauge carries one.)"""
    if not len(lay.gauge):
        return None
    s = lay.structure
    # the allowed motions that are translations: combinations without rotation
    _, sv, Wt = np.linalg.svd(lay.combos[3:])
    shifts = Wt[np.sum(sv > 1e-9) :].T
    if not shifts.size:
        return None
    f = np.asarray(loads, dtype=float) + np.asarray(mass, dtype=float)[..., None] * np.asarray(gravity)[..., None, :]
    resultant = f.sum(axis=-2)
    directions = (lay.combos[:3] @ shifts).T  # the allowed translation directions
    work = np.max(np.abs(resultant @ directions.T), axis=-1)
    scale = np.sum(np.abs(f), axis=(-2, -1))
    bad = work > 1e-9 * np.maximum(scale, np.finfo(float).tiny)
    if not np.any(bad):
        return None
    worst = np.unravel_index(np.argmax(np.where(bad, work, -1.0)), bad.shape)
    where = f" (point {tuple(int(i) for i in worst)})" if bad.ndim else ""
    return (
        f"structure {s.name!r} may move rigidly ({len(lay.gauge)} rigid-body motion(s) that its supports allow) and "
        f"its loads{where} are not self-balanced: their resultant {np.round(resultant[worst], 12).tolist()} pushes "
        "it along one; support it or balance the loads"
    )


def gauge_reaction(lay: Layout, lam) -> jax.Array:
    """The largest multiplier (...,) of the gauge constraints in a padded lambda (..., C): what holds a structure
    free to move rigidly in place, zero where its loads are self-balanced at the equilibrium."""
    return jnp.max(jnp.abs(lam[..., lay.pinned : lay.first]), axis=-1, initial=0.0)


def data(lay: Layout, q_ref=None, u_ref=None, params_ref=None, loads_ref=None) -> Data:
    """The :class:`Data` of a laid-out structure. Its reference problem is (u_ref, params_ref, loads_ref),
    default the described one, with the equilibrium q_ref (padded, from :func:`tensejax.engine.relax.relax`);
    without q_ref the warm start is the drawing (q = 0), which is not an equilibrium: use it only to relax."""
    s, b = lay.structure, lay.bucket
    T = np.zeros((3 * b.nodes, b.coordinates))
    T[: 3 * len(s.node_names), lay.coordinates] = node_map(s).toarray()
    linear = np.zeros((b.constraints, b.coordinates))
    linear[np.arange(lay.pinned), np.arange(lay.pinned)] = 1.0
    linear[lay.pinned : lay.first, lay.coordinates] = lay.gauge
    padded = np.ones(b.coordinates)
    padded[lay.coordinates] = 0.0
    sp = [s.members[k] for k in lay.springs]
    cs = [s.members[k] for k in lay.constraints]

    def incidence(ms, rows: int, front: bool = False):
        C = np.zeros((rows, b.nodes))
        first = rows - len(ms) if front else 0
        for r, m in enumerate(ms, start=first):
            C[r, m.j] += 1.0
            C[r, m.i] -= 1.0
        return C

    names = s.input_names

    def src(values):
        return np.array([names.index(v) if isinstance(v, str) else -1 for v in values], dtype=np.int32)

    front = lambda a, n, value=0: _pad_to(a, n, value, front=True)  # noqa: E731
    weights = np.zeros(b.nodes)
    weights[list(s.output) or slice(len(s.node_names))] = 1.0 / (len(s.output) or len(s.node_names))
    return Data(
        positions=_pad_to(np.asarray(s.positions, dtype=float), b.nodes),
        T=T,
        padded=padded,
        springs=incidence(sp, b.springs),
        tension_only=_pad_to(np.array([m.tension_only for m in sp], dtype=bool), b.springs, False),
        constraints=incidence(cs, b.constraints, front=True),
        cable=front(np.array([m.type == "cable" for m in cs], dtype=bool), b.constraints, False),
        compression_only=front(np.array([m.compression_only for m in cs], dtype=bool), b.constraints, False),
        linear=linear,
        members=incidence(s.members, b.members),
        spring_member=_pad_to(lay.springs.astype(np.int32), b.springs, b.members),
        constraint_member=front(lay.constraints.astype(np.int32), b.constraints, b.members),
        src=StructureParams(
            stiffness=_pad_to(src([m.stiffness for m in sp]), b.springs, -1),
            rest_length=_pad_to(src([m.rest_length for m in sp]), b.springs, -1),
            length=front(src([m.length for m in cs]), b.constraints, -1),
            mass=_pad_to(src(s.masses), b.nodes, -1),
            gravity=np.full(3, -1, dtype=np.int32),
        ),
        output=weights,
        q_ref=np.zeros(b.coordinates) if q_ref is None else np.asarray(q_ref, dtype=float),
        u_ref=np.asarray(inputs_of(s) if u_ref is None else u_ref, dtype=float),
        params_ref=lay.pad_params(jax.tree.map(np.asarray, params_of(s) if params_ref is None else params_ref)),
        loads_ref=lay.pad_loads(np.asarray(s.loads if loads_ref is None else loads_ref)),
    )


def params_of(s: Structure) -> StructureParams:
    """The structure's numeric fields as a :class:`StructureParams` (input-driven entries hold the
    input's value)."""

    def value(v):
        return s.inputs[v] if isinstance(v, str) else v

    sp = [m for m in s.members if m.elastic]
    cs = [m for m in s.members if not m.elastic]
    return StructureParams(
        stiffness=jnp.array([value(m.stiffness) for m in sp], dtype=float),
        rest_length=jnp.array([value(m.rest_length) for m in sp], dtype=float),
        length=jnp.array([value(m.length) for m in cs], dtype=float),
        mass=jnp.array([value(v) for v in s.masses], dtype=float),
        gravity=jnp.asarray(s.gravity, dtype=float),
    )


def inputs_of(s: Structure) -> jax.Array:
    return jnp.array(list(s.inputs.values()), dtype=float)


# --- the model's functions: module-level, of the data ----------------------------------------------
