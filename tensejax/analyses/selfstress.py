"""Self-stress states and infinitesimal mechanisms of a structure at a given geometry (Pellegrino &
Calladine's equilibrium-matrix analysis, as TsgFEM and tnsgrt report it).

The equilibrium matrix ``A`` (n_free x b) maps the members' force densities ``q = force / length``
(tension positive) to the external node forces that balance them, ``A q = f``: the column of member
(i, j) holds ``B_i^T (x_i - x_j)`` in the rows of node i and ``B_j^T (x_j - x_i)`` in those of node j,
``B_k`` the support basis of node k (:func:`tensejax.models.nodal.support_basis`: empty for a fixed
node, the line's direction, two vectors spanning the plane, the identity for a free node). A tension
``q l`` pulls node i towards j with ``q (x_j - x_i)``, so ``f = A q`` is the load it balances.

With r = rank A (SVD), b members and n_free free coordinates (Maxwell's rule as Calladine extended it):

    s = b - r                  independent self-stress states (null(A): A q = 0)
    m = n_free - r - n_rigid   independent infinitesimal mechanisms (null(A^T), rigid motions removed)

``n_rigid`` is the dimension of the rigid-body motions ``v_k = t + w x x_k`` that the supports allow
(each ``v_k`` in the span of ``B_k``), computed by the same rank test rather than assumed: 6 for a
free-standing structure, 5 when all its nodes are collinear, 3 for nodes held on parallel planes
(a planar analysis), 0 once the supports hold the structure. Rigid motions change no member length,
so they always lie in null(A^T).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..models.nodal import support_basis
from ..structures import description
from .tensegrity import Tensegrity

RTOL = 1e-8
"""Default rank tolerance, relative to the largest singular value. A geometry that comes from an
equilibrium solve is known to the solver's tolerance (KKT residual 1e-10), so a self-stress of it leaves
|A q| of that order, far above machine precision: numpy's default (~1e-15 sigma_max) would miss it. Genuine
non-zero singular values of the examples are above 1e-2 sigma_max; ``singular_values`` shows the gap."""


class SelfStress(NamedTuple):
    """rank: r = rank A; self_stress_states: s = b - r; mechanisms: m = n_free - r - rigid_motions;
    states (s, b): a basis of null(A) as force densities in member order, each scaled so that its
    largest absolute value is 1 (see :func:`selfstress` for the sign); singular_values: of A,
    descending (min(n_free, b) of them); matrix: A (n_free, b); rigid_motions: the dimension of the
    rigid-body motions the supports allow."""

    rank: int
    self_stress_states: int
    mechanisms: int
    states: np.ndarray
    singular_values: np.ndarray
    matrix: np.ndarray
    rigid_motions: int


def _structure(s) -> description.Structure:
    if isinstance(s, description.Structure):
        return s
    if isinstance(s, Tensegrity):
        return s.structure
    return description.from_dict(s) if isinstance(s, dict) else description.load(s)


def _positions(s: description.Structure, positions) -> np.ndarray:
    if positions is None:
        return np.asarray(s.positions, dtype=float)
    x = np.asarray(getattr(positions, "nodes", positions), dtype=float)
    if x.shape != (len(s.node_names), 3):
        raise ValueError(f"positions must have shape ({len(s.node_names)}, 3), one geometry, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions must be finite")
    return x


def _rank(sv: np.ndarray, rtol: float) -> int:
    return int(np.sum(sv > rtol * sv[0])) if sv.size and sv[0] > 0 else 0


def equilibrium_matrix(s: description.Structure, x: np.ndarray) -> np.ndarray:
    """A (n_free x b): column of member (i, j) holds B_i^T (x_i - x_j) and B_j^T (x_j - x_i)."""
    bases = [support_basis(kind, d) for kind, d in s.supports]
    start = np.cumsum([0] + [b.shape[1] for b in bases])
    A = np.zeros((start[-1], len(s.members)))
    for c, m in enumerate(s.members):
        d = x[m.j] - x[m.i]
        A[start[m.i] : start[m.i + 1], c] -= bases[m.i].T @ d
        A[start[m.j] : start[m.j + 1], c] += bases[m.j].T @ d
    return A


def rigid_motions(s: description.Structure, x: np.ndarray, rtol: float = RTOL) -> int:
    """Dimension of the rigid-body motions v_k = t + w x x_k with every v_k in the span of B_k."""
    size = np.max(np.linalg.norm(x - x.mean(axis=0), axis=1))
    y = (x - x.mean(axis=0)) / (size if size > 0 else 1.0)  # O(1) columns: translations and rotations alike
    allowed, free = [], []
    for (kind, d), yk in zip(s.supports, y, strict=True):
        cross = np.array([[0.0, yk[2], -yk[1]], [-yk[2], 0.0, yk[0]], [yk[1], -yk[0], 0.0]])  # w x y = cross @ w
        R = np.hstack([np.eye(3), cross])  # v_k = R (t, w)
        B = support_basis(kind, d)
        allowed.append((np.eye(3) - B @ B.T) @ R)  # the part of v_k the support forbids must vanish
        free.append(B.T @ R)
    C = np.vstack(allowed)
    sv, vt = np.linalg.svd(C)[1:]
    null = vt[_rank(sv, rtol) :].T  # admissible (t, w), an orthonormal basis
    if null.shape[1] == 0:
        return 0
    return _rank(np.linalg.svd(np.vstack(free) @ null, compute_uv=False), rtol)


def _fix_sign(state: np.ndarray, kinds: np.ndarray) -> np.ndarray:
    """Sign: cables and springs in tension and bars in compression on balance (sum of kinds * q > 0,
    kinds +1 for cables and springs, -1 for bars); where that sum vanishes, the first entry of largest
    magnitude positive. Then scaled so that the largest absolute value is 1."""
    big = np.max(np.abs(state))
    balance = float(kinds @ state)
    if abs(balance) <= 1e-9 * big:
        balance = state[np.argmax(np.abs(state) >= (1 - 1e-9) * big)]
    return np.sign(balance) * state / big


def selfstress(structure, positions=None, *, rtol: float = RTOL) -> SelfStress:
    """Self-stress states and mechanisms of ``structure`` (a :class:`~tensejax.structure.Structure`, a
    description dict, a JSON path or a :class:`~tensejax.tensegrity.Tensegrity`) at ``positions``: the
    drawing by default, a node array (N, 3) or one :class:`~tensejax.tensegrity.StructureEquilibrium`.

    rank r counts the singular values of A above ``rtol`` times the largest (:data:`RTOL`). The states
    are the right singular vectors of the b - r smallest (zero) singular values, an orthonormal basis of
    null(A) before scaling: with several states any other basis of the same space is as valid, so
    compare spaces, not vectors. Each state is then scaled to a largest absolute value of 1, its sign
    chosen so that cables and springs pull and bars push on balance (``sum_tension q - sum_bars q > 0``;
    where that sum is zero, the first entry of largest magnitude is positive). Whether a state is
    feasible (every cable in tension) is not checked."""
    s = _structure(structure)
    x = _positions(s, positions)
    A = equilibrium_matrix(s, x)
    b = A.shape[1]
    if A.shape[0]:
        _, sv, vt = np.linalg.svd(A)
    else:  # every node fixed: every member is a self-stress state
        sv, vt = np.zeros(0), np.eye(b)
    r = _rank(sv, rtol)
    kinds = np.array([-1.0 if m.type == "bar" else 1.0 for m in s.members])
    states = np.array([_fix_sign(v, kinds) for v in vt[r:]]).reshape(b - r, b)
    n_rigid = rigid_motions(s, x, rtol)
    return SelfStress(
        rank=r,
        self_stress_states=b - r,
        mechanisms=A.shape[0] - r - n_rigid,
        states=states,
        singular_values=sv,
        matrix=A,
        rigid_motions=n_rigid,
    )
