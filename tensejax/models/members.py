"""The nodal model (:mod:`tensejax.models.nodal`) member by member, for large structures.

The same energy and constraints (``x_k = p_k + B_k q_k``; springs ``1/2 k s^2``; bars and cables
``phi_c = |d_c|^2 - ell_c^2``; the gauge ``g_r^T q = 0`` of a structure free to move rigidly), written with
index arrays (gathers and scatter-adds) instead of the dense incidence matrices of :class:`~tensejax.models.nodal.Data`,
and with no padding: memory and work grow with the members. The Hessian of the Lagrangian is a 3 x 3 block per
member in the node coordinates x (:func:`blocks`), which :func:`kkt_matrix` assembles, on the host, into the
sparse KKT matrix of Eq. 14 in q, K = [[T^T H_x T, A^T], [A, 0]]; :mod:`tensejax.engine.sparse` solves with it.

Unknowns ``z = (q, lambda)``, lambda the structure's own bars and cables (member order) then the gauge.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp

from ..engine.solution import Status
from ..structures.description import Structure
from .arrays import StructureParams, inputs_of, node_map, params_of, rigid_motions
from .nodal import resolve, stretch


class Members(NamedTuple):
    """A structure as index arrays (jax, one structure, no padding): drawn ``positions`` (N, 3); the coordinate
    map x = p + T q as COO entries ``t_rows``, ``t_cols``, ``t_vals`` of T (3N, n_q); spring ends ``spring_i``,
    ``spring_j``, ``tension_only``; bar and cable ends ``con_i``, ``con_j``, ``cable``, ``compression_only``; the
    ``gauge`` (r, n_q); the ``output`` weights (N,); ``src`` the input driving each parameter entry (as
    :class:`~tensejax.models.nodal.Data`); where springs and constraints sit in member order."""

    positions: jax.Array
    t_rows: jax.Array
    t_cols: jax.Array
    t_vals: jax.Array
    spring_i: jax.Array
    spring_j: jax.Array
    tension_only: jax.Array
    con_i: jax.Array
    con_j: jax.Array
    cable: jax.Array
    compression_only: jax.Array
    gauge: jax.Array
    output: jax.Array
    src: StructureParams
    spring_member: jax.Array
    constraint_member: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class Sparse:
    """A structure in member-by-member form: its :class:`Members` (``data``), the host's sparse coordinate map
    ``T`` (3N, n_q), its rigid motions (``gauge``, ``combos``, as :class:`~tensejax.models.arrays.Layout`), and the
    sizes."""

    structure: Structure
    data: Members
    T: sp.csr_matrix
    gauge: np.ndarray
    combos: np.ndarray
    springs: np.ndarray  # member indices of the springs (and elastic bars and cables)
    constraints: np.ndarray  # member indices of rigid bars and cables

    @property
    def n_q(self) -> int:
        return self.T.shape[1]

    @property
    def n_lam(self) -> int:
        return len(self.constraints) + len(self.gauge)

    @property
    def n_z(self) -> int:
        return self.n_q + self.n_lam


def build(s: Structure) -> Sparse:
    """The member-by-member form of ``s``."""
    T = sp.csr_matrix(node_map(s))
    gauge, combos = rigid_motions(s)
    springs = np.array([k for k, m in enumerate(s.members) if m.elastic], dtype=np.int32)
    cons = np.array([k for k, m in enumerate(s.members) if not m.elastic], dtype=np.int32)
    names = s.input_names

    def src(values):
        return np.array([names.index(v) if isinstance(v, str) else -1 for v in values], dtype=np.int32)

    sm, cm = [s.members[k] for k in springs], [s.members[k] for k in cons]
    ends = lambda ms, a: np.array([getattr(m, a) for m in ms], dtype=np.int32)  # noqa: E731
    flags = lambda ms, f: np.array([f(m) for m in ms], dtype=bool)  # noqa: E731
    coo = T.tocoo()
    weights = np.zeros(len(s.node_names))
    weights[list(s.output) or slice(None)] = 1.0 / (len(s.output) or len(s.node_names))
    data = Members(
        positions=np.asarray(s.positions, dtype=float),
        t_rows=coo.row.astype(np.int32),
        t_cols=coo.col.astype(np.int32),
        t_vals=coo.data,
        spring_i=ends(sm, "i"),
        spring_j=ends(sm, "j"),
        tension_only=flags(sm, lambda m: m.tension_only),
        con_i=ends(cm, "i"),
        con_j=ends(cm, "j"),
        cable=flags(cm, lambda m: m.type == "cable"),
        compression_only=flags(cm, lambda m: m.compression_only),
        gauge=gauge,
        output=weights,
        src=StructureParams(
            stiffness=src([m.stiffness for m in sm]),
            rest_length=src([m.rest_length for m in sm]),
            length=src([m.length for m in cm]),
            mass=src(s.masses),
            gravity=np.full(3, -1, dtype=np.int32),
        ),
        spring_member=springs,
        constraint_member=cons,
    )
    return Sparse(s, jax.tree.map(jnp.asarray, data), T, gauge, combos, springs, cons)


def reference(s: Structure):
    """The described (inputs, params, loads) of ``s``: the reference problem."""
    return inputs_of(s), params_of(s), jnp.asarray(s.loads, dtype=float)


# --- the model's functions, of the data (jax) -----------------------------------------------------


def positions(d: Members, q) -> jax.Array:
    """Node positions x (N, 3)."""
    n = d.positions.size
    return d.positions + jax.ops.segment_sum(d.t_vals * q[d.t_cols], d.t_rows, num_segments=n).reshape(-1, 3)


def _spring_energy(v, k, rest, tension_only):
    return 0.5 * k * stretch(v, rest, tension_only) ** 2


def energy(d: Members, q, u, params: StructureParams, loads) -> jax.Array:
    """U of :func:`tensejax.models.nodal.energy` (springs, gravity, the work of the node loads)."""
    p = resolve(d, u, params)
    x = positions(d, q)
    v = x[d.spring_j] - x[d.spring_i]
    springs = jnp.sum(_spring_energy(v, p.stiffness, p.rest_length, d.tension_only))
    return springs - jnp.sum(p.mass * (x @ p.gravity)) - jnp.sum(loads * x)


def constraints(d: Members, q, u, params: StructureParams) -> jax.Array:
    """phi: |d_c|^2 - ell_c^2 of every bar and cable, then the gauge g_r^T q."""
    p = resolve(d, u, params)
    x = positions(d, q)
    v = x[d.con_j] - x[d.con_i]
    return jnp.concatenate([jnp.sum(v * v, axis=-1) - p.length**2, d.gauge @ q])


def lagrangian(d: Members, q, lam, u, params, loads):
    """eta = U + lambda^T phi (Eq. 13)."""
    return energy(d, q, u, params, loads) + jnp.dot(lam, constraints(d, q, u, params))


def residual(d: Members, z, u, params, loads):
    """F(z) = [d eta/dq ; phi] (Eq. 14)."""
    n = d.gauge.shape[1]
    q, lam = z[:n], z[n:]
    return jnp.concatenate([jax.grad(lagrangian, argnums=1)(d, q, lam, u, params, loads), constraints(d, q, u, params)])


def blocks(d: Members, z, u, params):
    """The KKT matrix's pieces at z, member by member: each spring's Hessian block (S, 3, 3) in its member vector
    d = x_j - x_i, each bar or cable's 2 lambda_c (its block 2 lambda_c I) and constraint gradient 2 d_c (C, 3)."""
    n = d.gauge.shape[1]
    p = resolve(d, u, params)
    x = positions(d, z[:n])
    v = x[d.spring_j] - x[d.spring_i]
    hess = jax.vmap(jax.hessian(_spring_energy))(v, p.stiffness, p.rest_length, d.tension_only)
    w = x[d.con_j] - x[d.con_i]
    return hess, 2.0 * z[n : n + d.con_i.shape[0]], 2.0 * w


def output(d: Members, q) -> jax.Array:
    return d.output @ positions(d, q)


def member_forces(d: Members, z, u, params, members: int):
    """Member lengths and forces (tension positive) in member order, and the springs' lengths."""
    n = d.gauge.shape[1]
    p = resolve(d, u, params)
    x = positions(d, z[:n])
    v = x[d.spring_j] - x[d.spring_i]
    w = x[d.con_j] - x[d.con_i]
    length = jnp.zeros(members).at[d.spring_member].set(jnp.linalg.norm(v, axis=-1))
    length = length.at[d.constraint_member].set(jnp.linalg.norm(w, axis=-1))
    force = jnp.zeros(members).at[d.spring_member].set(p.stiffness * stretch(v, p.rest_length, d.tension_only))
    force = force.at[d.constraint_member].set(2.0 * z[n : n + d.con_i.shape[0]] * p.length)
    return length, force, jnp.linalg.norm(v, axis=-1)


def admissible(d: Members, lam) -> jax.Array:
    """Cables taut (lambda > 0) and compression-only bars compressed (lambda < 0), as the nodal model's rule."""
    status = jnp.where(jnp.all(~d.compression_only | (lam < 0)), Status.CONVERGED, Status.ACTUATOR_IN_TENSION)
    return jnp.where(jnp.all(~d.cable | (lam > 0)), status, Status.CABLE_SLACK)


# --- the sparse KKT matrix, on the host ----------------------------------------------------------


def _block_pattern(i: np.ndarray, j: np.ndarray):
    """x-space rows and columns (M, 4, 3, 3) of the blocks [[K, -K], [-K, K]] of members (i, j), in the order
    (i i, j j, i j, j i)."""
    a = 3 * i[:, None] + np.arange(3)
    b = 3 * j[:, None] + np.arange(3)
    rows = np.stack([a, b, a, b], axis=1)[:, :, :, None]
    cols = np.stack([a, b, b, a], axis=1)[:, :, None, :]
    shape = rows.shape[:3] + (3,)
    return np.broadcast_to(rows, shape).ravel(), np.broadcast_to(cols, shape).ravel()


def _t_rows(T: sp.csr_matrix, x: np.ndarray):
    """T's entries in the rows x: (k, a, w) with T[x[k], a] = w, every entry of each row."""
    counts = np.diff(T.indptr)[x]
    k = np.repeat(np.arange(len(x)), counts)
    pos = np.repeat(T.indptr[x], counts) + np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return k, T.indices[pos], T.data[pos]


def _to_q(T: sp.csr_matrix, rows, cols):
    """The entries of T^T M T from x-space entries (rows, cols) of M: (entry, a, b, weight), M_q[a, b] += weight
    M_x[rows[entry], cols[entry]]."""
    k1, a, w1 = _t_rows(T, rows)
    k2, b, w2 = _t_rows(T, cols[k1])
    return k1[k2], a[k2], b, w1[k2] * w2


@dataclasses.dataclass(frozen=True, eq=False)
class Pattern:
    """The fixed sparsity of a structure's KKT matrix K = [[H, A^T], [A, 0]] (n_z, n_z), computed once: where
    each member block's entries and each constraint gradient's land among K's nonzeros (CSC order, the whole
    diagonal included so that shifts cost nothing), with their weights from T."""

    n_q: int
    n_z: int
    indices: np.ndarray
    indptr: np.ndarray
    slots: np.ndarray  # CSC position of each entry below, in order: H, A, A^T, gauge, gauge^T, diagonal
    h_entry: np.ndarray  # which member-block value (flattened (M, 4, 3, 3)) each H entry takes
    h_weight: np.ndarray
    a_entry: np.ndarray  # which constraint-gradient value (flattened (C, 2, 3)) each A entry takes
    a_weight: np.ndarray
    gauge: np.ndarray  # the gauge's values
    in_h: np.ndarray  # CSC positions in the H block (the scales of :func:`tensejax.engine.sparse.stable`)
    in_a: np.ndarray


def pattern(m: Sparse) -> Pattern:
    d = jax.tree.map(np.asarray, m.data)
    n_q, n_c, n_z = m.n_q, len(d.con_i), m.n_z
    rows, cols = _block_pattern(np.concatenate([d.spring_i, d.con_i]), np.concatenate([d.spring_j, d.con_j]))
    h_entry, ha, hb, h_weight = _to_q(m.T, rows, cols)
    x_cols = np.concatenate([3 * d.con_j[:, None] + np.arange(3), 3 * d.con_i[:, None] + np.arange(3)], axis=1).ravel()
    a_entry, aq, a_weight = _t_rows(m.T, x_cols)  # A_q = A_x T
    a_row = n_q + np.repeat(np.arange(n_c), 6)[a_entry]
    g_rows, g_cols = np.nonzero(m.gauge)
    g_rows = n_q + n_c + g_rows
    diag = np.arange(n_z)
    r = np.concatenate([ha, a_row, aq, g_rows, g_cols, diag])
    c = np.concatenate([hb, aq, a_row, g_cols, g_rows, diag])
    keys, slots = np.unique(c.astype(np.int64) * n_z + r, return_inverse=True)
    indptr = np.searchsorted(keys // n_z, np.arange(n_z + 1))
    block = np.repeat(np.arange(6), [len(ha), len(aq), len(aq), len(g_rows), len(g_rows), n_z])
    return Pattern(
        n_q=n_q, n_z=n_z, indices=(keys % n_z).astype(np.int32), indptr=indptr.astype(np.int32), slots=slots,
        h_entry=h_entry, h_weight=h_weight, a_entry=a_entry, a_weight=a_weight,
        gauge=m.gauge[np.nonzero(m.gauge)], in_h=np.unique(slots[block == 0]), in_a=np.unique(slots[block == 1]),
    )  # fmt: skip


def kkt_matrix(pat: Pattern, spring_blocks, con_scale, con_grad, *, shift_q=0.0, shift_lam=0.0, hessian=1.0):
    """K = [[hessian H + shift_q I, A^T], [A, shift_lam I]] (Eq. 14's Jacobian with shifted diagonals), sparse
    (CSC), from :func:`blocks`: H = T^T H_x T, A = d phi / dq (the gauge's rows last)."""
    K = np.concatenate([np.asarray(spring_blocks), np.asarray(con_scale)[:, None, None] * np.eye(3)])
    hx = (K[:, None] * np.array([1.0, 1.0, -1.0, -1.0])[None, :, None, None]).ravel()
    g = np.asarray(con_grad)
    ax = np.concatenate([g, -g], axis=1).ravel()
    a = pat.a_weight * ax[pat.a_entry]
    diag = np.concatenate([np.full(pat.n_q, float(shift_q)), np.full(pat.n_z - pat.n_q, float(shift_lam))])
    vals = np.concatenate([hessian * pat.h_weight * hx[pat.h_entry], a, a, pat.gauge, pat.gauge, diag])
    data = np.bincount(pat.slots, weights=vals, minlength=len(pat.indices))
    return sp.csc_matrix((data, pat.indices, pat.indptr), shape=(pat.n_z, pat.n_z))
