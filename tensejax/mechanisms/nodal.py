"""The nodal model of any described structure (:mod:`tensejax.structure`): free nodal coordinates,
bars and cables as length constraints, springs, gravity and node loads in the energy.

Node ``k`` sits at ``x_k = p_k + B_k q_k``, ``p_k`` its drawn position and ``B_k`` empty (fixed), one
direction (line), two orthonormal vectors spanning the plane (plane) or the identity (free); ``q`` stacks
the ``q_k``. With member vector ``d = x_j - x_i`` and length ``l = |d|``:

    U = sum_springs 1/2 k s^2 - sum_k m_k g^T x_k - sum_k f_k^T x_k,   s = l - l0  (max(l - l0, 0) if tension-only)
    phi_c = |d_c|^2 - ell_c^2 for every bar and cable c                          (as Eq. 10 for the 3-PUPS)

A bar or cable's force (tension positive) is ``2 lambda ell``; a spring's ``k s``. A tension-only spring's
energy is C1 at ``l = l0`` and its Hessian jumps there: Newton uses the one-sided Hessian of the side the
iterate is on (no smoothing), which converges once the iterates stay on one side, as they do unless the
equilibrium sits exactly at the kink.

The reference problem is the described one (its inputs, parameters and loads); its equilibrium comes
from the drawing by :func:`tensejax.relax.relax`, and every other input, parameter or load is reached
from it by continuation (:func:`tensejax.equilibrium.solve_direct` with ``u_start``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model import Description, Model
from ..solution import Status
from ..structure import Structure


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


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    """Index bookkeeping of a structure, all static (numpy): the coordinate map ``T`` (3N x n_q), the
    members split into springs and constraints, and for each numeric field where an input drives it
    (index into the inputs, -1 for a constant)."""

    structure: Structure
    T: np.ndarray
    springs: np.ndarray  # member indices of the springs
    constraints: np.ndarray  # member indices of bars and cables
    spring_ends: np.ndarray  # (S, 2) node indices
    constraint_ends: np.ndarray  # (C, 2)
    tension_only: np.ndarray  # (S,) bool
    cable: np.ndarray  # (C,) bool: must stay taut
    compression_only: np.ndarray  # (C,) bool: must stay compressed
    src: StructureParams  # input index per entry (-1: constant), gravity all -1

    @property
    def n_q(self) -> int:
        return self.T.shape[1]


def layout(s: Structure) -> Layout:
    bases = [support_basis(kind, d) for kind, d in s.supports]
    n_q = sum(b.shape[1] for b in bases)
    T = np.zeros((3 * len(bases), n_q))
    col = 0
    for k, b in enumerate(bases):
        T[3 * k : 3 * k + 3, col : col + b.shape[1]] = b
        col += b.shape[1]
    names = s.input_names

    def src(values):
        return np.array([names.index(v) if isinstance(v, str) else -1 for v in values], dtype=int)

    springs = np.array([k for k, m in enumerate(s.members) if m.type == "spring"], dtype=int)
    cons = np.array([k for k, m in enumerate(s.members) if m.type != "spring"], dtype=int)
    sp = [s.members[k] for k in springs]
    cs = [s.members[k] for k in cons]
    return Layout(
        structure=s,
        T=T,
        springs=springs,
        constraints=cons,
        spring_ends=np.array([[m.i, m.j] for m in sp], dtype=int).reshape(-1, 2),
        constraint_ends=np.array([[m.i, m.j] for m in cs], dtype=int).reshape(-1, 2),
        tension_only=np.array([m.tension_only for m in sp], dtype=bool),
        cable=np.array([m.type == "cable" for m in cs], dtype=bool),
        compression_only=np.array([m.compression_only for m in cs], dtype=bool),
        src=StructureParams(
            stiffness=src([m.stiffness for m in sp]),
            rest_length=src([m.rest_length for m in sp]),
            length=src([m.length for m in cs]),
            mass=src(s.masses),
            gravity=np.full(3, -1),
        ),
    )


def params_of(s: Structure) -> StructureParams:
    """The structure's numeric fields as a :class:`StructureParams` (input-driven entries hold the
    input's value)."""

    def value(v):
        return s.inputs[v] if isinstance(v, str) else v

    sp = [m for m in s.members if m.type == "spring"]
    cs = [m for m in s.members if m.type != "spring"]
    return StructureParams(
        stiffness=jnp.array([value(m.stiffness) for m in sp], dtype=float),
        rest_length=jnp.array([value(m.rest_length) for m in sp], dtype=float),
        length=jnp.array([value(m.length) for m in cs], dtype=float),
        mass=jnp.array([value(v) for v in s.masses], dtype=float),
        gravity=jnp.asarray(s.gravity, dtype=float),
    )


def inputs_of(s: Structure) -> jax.Array:
    return jnp.array(list(s.inputs.values()), dtype=float)


def resolve(lay: Layout, u, params: StructureParams) -> StructureParams:
    """Parameters with the input-driven entries taken from u."""
    u = jnp.atleast_1d(u)
    take = lambda src, v: v if not np.any(src >= 0) else jnp.where(src >= 0, u[np.maximum(src, 0)], v)  # noqa: E731
    return StructureParams(*(take(src, v) for src, v in zip(lay.src, params, strict=True)))


def positions(lay: Layout, q) -> jax.Array:
    """Node positions x (N, 3) from the free coordinates q."""
    return jnp.asarray(lay.structure.positions) + (jnp.asarray(lay.T) @ q).reshape(-1, 3)


def _vectors(x, ends):
    return x[ends[:, 1]] - x[ends[:, 0]]


def _norm(d):
    """|d| row-wise, with a finite derivative at d = 0."""
    sq = jnp.sum(d * d, axis=-1)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


def spring_stretch(lay: Layout, x, p: StructureParams):
    s = _norm(_vectors(x, lay.spring_ends)) - p.rest_length
    return jnp.where(jnp.asarray(lay.tension_only), jnp.maximum(s, 0.0), s)


def energy(lay: Layout, q, u, params: StructureParams, loads) -> jax.Array:
    """U = springs + gravity - work of the node loads (module docstring)."""
    p = resolve(lay, u, params)
    x = positions(lay, q)
    springs = 0.5 * jnp.sum(p.stiffness * spring_stretch(lay, x, p) ** 2)
    return springs - jnp.sum(p.mass * (x @ p.gravity)) - jnp.sum(loads * x)


def constraints(lay: Layout, q, u, params: StructureParams) -> jax.Array:
    p = resolve(lay, u, params)
    d = _vectors(positions(lay, q), lay.constraint_ends)
    return jnp.sum(d * d, axis=-1) - p.length**2


def member_lengths(lay: Layout, x) -> jax.Array:
    """Length of every member, in member order."""
    ends = np.array([[m.i, m.j] for m in lay.structure.members], dtype=int)
    return _norm(_vectors(x, ends))


def member_forces(lay: Layout, q, lam, u, params: StructureParams) -> jax.Array:
    """Force of every member, in member order, tension positive: ``k s`` (springs), ``2 lambda ell``
    (bars and cables)."""
    p = resolve(lay, u, params)
    x = positions(lay, q)
    f = jnp.zeros(len(lay.structure.members), dtype=float)
    f = f.at[lay.springs].set(p.stiffness * spring_stretch(lay, x, p))
    return f.at[lay.constraints].set(2.0 * lam * p.length)


def admissible(lay: Layout, lam, actuator_force) -> jax.Array:
    """Cables taut (lambda > 0) and compression-only bars compressed (lambda < 0)."""
    del actuator_force  # inputs may drive any field: dEta/du is not an actuator force in general
    status = jnp.where(
        jnp.all(jnp.where(lay.compression_only, lam < 0, True)), Status.CONVERGED, Status.ACTUATOR_IN_TENSION
    )
    return jnp.where(jnp.all(jnp.where(lay.cable, lam > 0, True)), status, Status.CABLE_SLACK)


def model(lay: Layout, q_ref=None, u_ref=None, params_ref=None, loads_ref=None) -> Model:
    """The engine's :class:`~tensejax.model.Model` of a structure. Its reference problem is
    (u_ref, params_ref, loads_ref) with the equilibrium q_ref (from :func:`tensejax.relax.relax`);
    without q_ref the warm start is the drawing (q = 0), which is not an equilibrium: use it only to
    relax."""
    s = lay.structure
    q_ref = jnp.zeros(lay.n_q) if q_ref is None else jnp.asarray(q_ref)
    u_ref = inputs_of(s) if u_ref is None else jnp.asarray(u_ref)
    params_ref = params_of(s) if params_ref is None else params_ref
    loads_ref = jnp.asarray(s.loads) if loads_ref is None else jnp.asarray(loads_ref)
    out = np.asarray(s.output)
    yes = jnp.asarray(True)
    return Model(
        n_q=lay.n_q,
        n_constraints=len(lay.constraints),
        energy=lambda q, u, p, f: energy(lay, q, u, p, f),
        constraints=lambda q, u, p: constraints(lay, q, u, p),
        output=lambda q, u, p: jnp.mean(positions(lay, q)[out], axis=0),
        warm_start=lambda u, p: (q_ref, yes),
        inverse_warm_start=lambda x, p: (u_ref, yes),
        reference=lambda p, f: (params_ref, loads_ref),
        describe=lambda q, lam, u, p: Description(
            nodes=positions(lay, q),
            cable_tension=2.0 * lam * resolve(lay, u, p).length,
            spring_length=_norm(_vectors(positions(lay, q), lay.spring_ends)),
        ),
        admissible=lambda lam, force: admissible(lay, lam, force),
    )


def mass_matrix(lay: Layout, u, params: StructureParams, rods=None) -> jax.Array:
    """Mass matrix in q (constant: the coordinates are linear in q): point masses ``m_k`` at the nodes
    and, with ``rods`` (one mass per member, 0 for none), members as uniform thin rods, whose kinetic
    energy (m/6)(|v_i|^2 + v_i.v_j + |v_j|^2) gives the blocks m/3 I, m/6 I on their two nodes."""
    p = resolve(lay, u, params)
    n = len(lay.structure.node_names)
    nodes = jnp.diag(jnp.repeat(p.mass, 3))
    if rods is not None:
        ends = np.array([[m.i, m.j] for m in lay.structure.members], dtype=int).reshape(-1, 2)
        W = jnp.zeros((n, n))
        W = W.at[ends[:, 0], ends[:, 0]].add(rods / 3.0).at[ends[:, 1], ends[:, 1]].add(rods / 3.0)
        W = W.at[ends[:, 0], ends[:, 1]].add(rods / 6.0).at[ends[:, 1], ends[:, 0]].add(rods / 6.0)
        nodes = nodes + jnp.kron(W, jnp.eye(3))
    T = jnp.asarray(lay.T)
    return T.T @ nodes @ T
