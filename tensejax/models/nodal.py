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
equilibrium sits exactly at the kink. A spring within rounding of its kink (``s <= KINK l``) counts as slack,
its side with no stiffness: a structure whose tension-only members all rest exactly at their rest lengths
(a loose assembly that relaxation reached from the taut side) is then not mistaken for a stable, stiff one.

**A structure is data** (:mod:`tensejax.models.arrays`): every number of it enters the model's functions as
arrays padded to a size bucket, so that one compiled program serves every structure of a bucket.

The reference problem is the described one (its inputs, parameters and loads); its equilibrium comes
from the drawing by :func:`tensejax.engine.relax.relax`, and every other input, parameter or load is reached
from it by continuation (:func:`tensejax.engine.equilibrium.solve_direct` with ``u_start``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.model import Description, Kind, Model
from ..engine.solution import Status
from .arrays import Bucket, Data, Layout, StructureParams, data
from .arrays import rigid_motions as rigid_motions  # its name before tensejax.models.arrays
from .arrays import support_basis as support_basis  # its name before tensejax.models.arrays


def resolve(d: Data, u, params: StructureParams) -> StructureParams:
    """Parameters with the input-driven entries taken from u."""
    u = jnp.atleast_1d(u)
    if u.shape[-1] == 0:
        return params
    take = lambda src, v: jnp.where(src >= 0, u[jnp.maximum(src, 0)], v)  # noqa: E731
    return StructureParams(*(take(src, v) for src, v in zip(d.src, params, strict=True)))


def positions(d: Data, q) -> jax.Array:
    """Node positions x (N, 3) from the free coordinates q."""
    return d.positions + (d.T @ q).reshape(-1, 3)


def project(d: Data, dx: np.ndarray) -> np.ndarray:
    """The coordinates q (..., n_q) of node displacements dx (..., N, 3) projected onto each node's free
    directions (the columns of each basis are orthonormal); numpy, on the host."""
    n = dx.shape[-2]
    return dx.reshape(dx.shape[:-2] + (3 * n,)) @ np.asarray(d.T)[: 3 * n]


def _norm(v):
    """|v| row-wise, with a finite derivative at v = 0."""
    sq = jnp.sum(v * v, axis=-1)
    return jnp.where(sq > 0, jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)


#: a tension-only spring stretched by at most this fraction of its length counts as slack (module docstring)
KINK = 1e-12


def stretch(v, rest_length, tension_only):
    """The stretch s = |v| - l0 of springs of member vectors v (..., 3); 0 for a tension-only one within
    :data:`KINK` of its rest length or shorter."""
    length = _norm(v)
    s = length - rest_length
    return jnp.where(tension_only & (s <= KINK * length), 0.0, s)


def spring_stretch(d: Data, x, p: StructureParams):
    return stretch(d.springs @ x, p.rest_length, d.tension_only)


def energy(d: Data, q, u, params: StructureParams, loads) -> jax.Array:
    """U = springs + gravity - work of the node loads (module docstring), plus q^2 / 2 on the padding."""
    p = resolve(d, u, params)
    x = positions(d, q)
    springs = 0.5 * jnp.sum(p.stiffness * spring_stretch(d, x, p) ** 2)
    return springs - jnp.sum(p.mass * (x @ p.gravity)) - jnp.sum(loads * x) + 0.5 * jnp.sum(d.padded * q * q)


def constraints(d: Data, q, u, params: StructureParams) -> jax.Array:
    """|d_c|^2 - ell_c^2 (rigid bars and cables); q_c for the padding constraint c, g_c^T q for a gauge one."""
    p = resolve(d, u, params)
    v = d.constraints @ positions(d, q)
    return jnp.sum(v * v, axis=-1) - p.length**2 + d.linear @ q


def output(d: Data, q, u, params) -> jax.Array:
    """The effector point: the mean of the output nodes (of every node where the structure names none)."""
    return d.output @ positions(d, q)


def member_lengths(d: Data, x) -> jax.Array:
    """Length of every member, in member order (padded to the bucket)."""
    return _norm(d.members @ x)


def member_forces(d: Data, q, lam, u, params: StructureParams) -> jax.Array:
    """Force of every member, in member order (padded to the bucket), tension positive: ``k s`` (springs),
    ``2 lambda ell`` (bars and cables)."""
    p = resolve(d, u, params)
    f = jnp.zeros(d.members.shape[0], dtype=float)
    f = f.at[d.spring_member].set(p.stiffness * spring_stretch(d, positions(d, q), p), mode="drop")
    return f.at[d.constraint_member].set(2.0 * lam * p.length, mode="drop")


def admissible(d: Data, lam, actuator_force) -> jax.Array:
    """Cables taut (lambda > 0) and compression-only bars compressed (lambda < 0)."""
    del actuator_force  # inputs may drive any field: dEta/du is not an actuator force in general
    status = jnp.where(jnp.all(~d.compression_only | (lam < 0)), Status.CONVERGED, Status.ACTUATOR_IN_TENSION)
    return jnp.where(jnp.all(~d.cable | (lam > 0)), status, Status.CABLE_SLACK)


def _warm_start(d: Data, u, params):
    return d.q_ref, jnp.asarray(True)


def _inverse_warm_start(d: Data, x, params):
    return d.u_ref, jnp.asarray(True)


def _reference(d: Data, params, loads):
    return d.params_ref, d.loads_ref


def _describe(d: Data, q, lam, u, params, actuator_force) -> Description:
    x = positions(d, q)
    return Description(
        nodes=x,
        cable_tension=2.0 * lam * resolve(d, u, params).length,
        spring_length=_norm(d.springs @ x),
        member_length=member_lengths(d, x),
        member_force=member_forces(d, q, lam, u, params),
    )


def _nodes(d: Data, q, u):
    return positions(d, q)


def _padded(d: Data):
    return d.padded


@functools.cache
def kind(bucket: Bucket) -> Kind:
    """The :class:`~tensejax.engine.model.Kind` of every structure of ``bucket``: the same object for each, so
    that their programs are one."""
    return Kind(
        name=f"nodal{tuple(bucket)}",
        n_q=bucket.coordinates,
        n_constraints=bucket.constraints,
        energy=energy,
        constraints=constraints,
        output=output,
        warm_start=_warm_start,
        inverse_warm_start=_inverse_warm_start,
        reference=_reference,
        describe=_describe,
        admissible=admissible,
        padded=_padded,
        nodes=_nodes,
    )


def model(lay: Layout, **reference) -> Model:
    """The engine's :class:`~tensejax.engine.model.Model` of a laid-out structure: its bucket's kind and its
    :func:`data` (``reference``: q_ref, u_ref, params_ref, loads_ref)."""
    return Model(kind(lay.bucket), data(lay, **reference))


def mass_matrix(d: Data, u, params: StructureParams, rods) -> jax.Array:
    """Mass matrix in q (constant: the coordinates are linear in q): point masses ``m_k`` at the nodes
    and members as uniform thin rods (``rods``, one mass per member in member order, padded; 0 for none),
    whose kinetic energy (m/6)(|v_i|^2 + v_i.v_j + |v_j|^2) gives the blocks m/3 I, m/6 I on their two
    nodes; 1 on the padding coordinates."""
    p = resolve(d, u, params)
    ends = jnp.abs(d.members)  # 1 at both ends of each member
    W = jnp.diag(p.mass) + (ends.T @ (rods[:, None] * ends) + jnp.diag(rods @ ends)) / 6.0
    return d.T.T @ jnp.kron(W, jnp.eye(3)) @ d.T + jnp.diag(d.padded)
