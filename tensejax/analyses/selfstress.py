"""Self-stress states and infinitesimal mechanisms of a structure at a given geometry (Pellegrino &
Calladine's equilibrium-matrix analysis, as TsgFEM and tnsgrt report it).

The equilibrium matrix ``A`` (n_free x b) maps the members' force densities ``q = force / length``
(tension positive) to the external node forces that balance them, ``A q = f``: the column of member
(i, j) holds ``B_i^T (x_i - x_j)`` in the rows of node i and ``B_j^T (x_j - x_i)`` in those of node j,
``B_k`` the support basis of node k (:func:`tensejax.models.arrays.support_basis`: empty for a fixed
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
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..engine.sparse import ldl, negative_pivots
from ..models.arrays import node_map, support_basis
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


def equilibrium_matrix(s: description.Structure, x: np.ndarray, *, sparse: bool = False):
    """A (n_free x b): column of member (i, j) holds B_i^T (x_i - x_j) and B_j^T (x_j - x_i); a SciPy sparse
    matrix with ``sparse``: T^T D with D (3N x b) the member vectors at their two nodes."""
    i = np.array([m.i for m in s.members], dtype=int)
    j = np.array([m.j for m in s.members], dtype=int)
    d = x[j] - x[i]
    c = np.arange(len(s.members))
    rows = np.concatenate([3 * i[:, None] + np.arange(3), 3 * j[:, None] + np.arange(3)], axis=1).ravel()
    D = sp.csr_matrix((np.concatenate([-d, d], axis=1).ravel(), (rows, np.repeat(c, 6))), shape=(3 * len(x), len(c)))
    A = (node_map(s).T @ D).tocsr()
    return A if sparse else A.toarray()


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
    sv, vt = np.linalg.svd(C, full_matrices=False)[1:]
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


#: ``solver="auto"`` analyses the equilibrium matrix as a sparse one above this many entries (n_free b)
SPARSE_ENTRIES = 4_000_000

#: the most null vectors (self-stress states, mechanisms and rigid motions) the sparse analysis computes
SPARSE_ZEROS = 256


def selfstress(
    structure, positions=None, *, rtol: float = RTOL, solver: str = "auto", states: bool = True
) -> SelfStress:
    """Self-stress states and mechanisms of ``structure`` (a :class:`~tensejax.structure.Structure`, a
    description dict, a JSON path or a :class:`~tensejax.tensegrity.Tensegrity`) at ``positions``: the
    drawing by default, a node array (N, 3) or one :class:`~tensejax.tensegrity.StructureEquilibrium`.

    rank r counts the singular values of A above ``rtol`` times the largest (:data:`RTOL`). The states
    are the right singular vectors of the b - r smallest (zero) singular values, an orthonormal basis of
    null(A) before scaling: with several states any other basis of the same space is as valid, so
    compare spaces, not vectors. Each state is then scaled to a largest absolute value of 1, its sign
    chosen so that cables and springs pull and bars push on balance (``sum_tension q - sum_bars q > 0``;
    where that sum is zero, the first entry of largest magnitude is positive). Whether a state is
    feasible (every cable in tension) is not checked.

    ``solver``: ``"dense"`` (the SVD above), ``"sparse"`` (:func:`_null_space`: an inertia count for the rank and
    Lanczos for the null vectors, for structures of thousands of members; ``singular_values`` then holds the largest
    and those found near zero, ``matrix`` is a SciPy sparse matrix) or ``"auto"``: sparse above
    :data:`SPARSE_ENTRIES` entries of A. ``states=False`` (the sparse analysis): the counts without the states (an
    empty array), for structures with more than :data:`SPARSE_ZEROS` null vectors."""
    if solver not in ("auto", "dense", "sparse"):
        raise ValueError(f"solver must be 'auto', 'dense' or 'sparse', got {solver!r}")
    s = _structure(structure)
    x = _positions(s, positions)
    A = equilibrium_matrix(s, x, sparse=True)
    b = A.shape[1]
    if solver == "sparse" or solver == "auto" and A.shape[0] * b > SPARSE_ENTRIES:
        r, sv, null = _null_space(A, rtol, states)
    else:
        A = A.toarray()
        if A.shape[0]:
            _, sv, vt = np.linalg.svd(A)
        else:  # every node fixed: every member is a self-stress state
            sv, vt = np.zeros(0), np.eye(b)
        r = _rank(sv, rtol)
        null = vt[r:]
    kinds = np.array([-1.0 if m.type == "bar" else 1.0 for m in s.members])
    found = np.array([_fix_sign(v, kinds) for v in null]).reshape(len(null), b)
    n_rigid = rigid_motions(s, x, rtol)
    return SelfStress(
        rank=r,
        self_stress_states=b - r,
        mechanisms=A.shape[0] - r - n_rigid,
        states=found,
        singular_values=sv,
        matrix=A,
        rigid_motions=n_rigid,
    )


def _zeros(M: sp.spmatrix, tau: float) -> int | None:
    """The eigenvalues of the symmetric M in [-tau, tau): Sylvester's law on symmetric LDL^T factorisations of
    M + tau I and M - tau I (:func:`tensejax.engine.sparse.negative_pivots`), None where one needed an off-diagonal
    pivot."""
    counts = []
    for shift in (tau, -tau):
        try:
            counts.append(negative_pivots(ldl(M + shift * sp.eye(M.shape[0]))))
        except RuntimeError:  # a zero pivot
            return None
    return None if None in counts else counts[1] - counts[0]


def _null_space(A: sp.csr_matrix, rtol: float, want_states: bool):
    """rank A, singular values and an orthonormal basis (b - r, b) of null(A) from M = [[0, A], [A^T, 0]], whose
    eigenvalues are +-sigma and zeros on null(A) and null(A^T): the count z of its eigenvalues within ``rtol`` of
    the largest singular value (Lanczos on A^T A) by an inertia count (:func:`_zeros`) gives r = (n + b - z) / 2;
    the states are the member parts of the eigenvectors of those z eigenvalues (shift-invert Lanczos, ARPACK),
    computed where ``want_states`` and z is at most :data:`SPARSE_ZEROS`."""
    n, b = A.shape
    if not n or not A.nnz:
        return 0, np.zeros(0), np.eye(b)  # every node fixed: every member is a self-stress state
    smax = float(np.sqrt(spla.eigsh(A.T @ A, k=1, which="LA", return_eigenvectors=False)[0])) if b > 1 else (
        float(np.linalg.norm(A.toarray())))  # fmt: skip
    M = sp.bmat([[None, A], [A.T, None]], format="csc")
    z = _zeros(M, rtol * smax)
    if z is None or (n + b - z) % 2:
        raise ValueError("the sparse rank count failed (a zero pivot); use solver='dense'")
    r = (n + b - z) // 2
    if not want_states:
        return r, np.array([smax]), np.zeros((0, b))
    if z > SPARSE_ZEROS:
        raise ValueError(
            f"{b - r} self-stress states and {n - r} mechanisms and rigid motions: more than the {SPARSE_ZEROS} "
            "null vectors the sparse analysis computes; pass states=False for the counts alone"
        )
    k = min(z + 1, n + b - 1)
    vals, vecs = spla.eigsh(M, k=k, sigma=-1e-10 * smax, which="LM", tol=1e-13)
    zero = np.argsort(np.abs(vals))[:z]
    # the zero eigenspace is null(A^T) x {0} + {0} x null(A): its member parts span null(A)
    u, w, _ = np.linalg.svd(vecs[n:, zero], full_matrices=False)
    small = np.sort(np.abs(vals[vals >= -rtol * smax]))[::-1]
    return r, np.concatenate([[smax], small]), u[:, w > 0.5].T
