"""Dense linear algebra for the solver, batchable: LU solves, a null-space basis, symmetric
eigenvalues and a definiteness test.

Written with masks, loop-index or pivot-index slices and elementwise jnp ops over a static size, so that
vmap turns them into structure-of-arrays code along the batch axis: no LAPACK custom call (getrf,
geqrf, syevd) enters a batched solve, where batched custom calls hop threads and were seen to hang
the XLA CPU runtime (large vmapped chunks; any solve on two CPU devices). Every loop over the rows or
columns of a matrix is a rolled loop (:func:`_loop`): a program's size, and its compile time, do not grow
with the size of the model.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _loop(n: int, body, init):
    """``jax.lax.fori_loop(0, n, body, init)``, rolled (unrolled, the 3-PUPS's loops of 3 to 9 steps compile
    slower for no faster code)."""
    return jax.lax.fori_loop(0, n, body, init) if n else init


def _eliminate(M, B):
    """Gaussian elimination with partial pivoting of [M, B] (M n x n, n > 0), the rows left in place: step
    k takes as pivot the row of largest |entry| in column k among the rows not yet pivots and eliminates
    column k from the others (one rolled loop step per column, the pivot row read by its index, the other
    rows updated by a mask), so the program stays small to compile. Returns the eliminated [M', B'] and
    the pivot rows in order: row ``order[k]`` of M' holds zeros in columns 0..k-1 (M' with its rows in
    that order is upper triangular)."""
    n = M.shape[0]
    rows = jnp.arange(n)
    at = jax.lax.dynamic_index_in_dim

    def eliminate(k, carry):
        W, pivots, order = carry
        col = at(W, k, axis=1, keepdims=False)
        p = jnp.argmax(jnp.where(pivots, -1.0, jnp.abs(col)))
        row_p = at(W, p, axis=0, keepdims=False)
        others = ~pivots & (rows != p)
        W = W - jnp.where(others, col / row_p[k], 0.0)[:, None] * row_p[None, :]
        return W, pivots | (rows == p), order.at[k].set(p)

    start = (jnp.concatenate([M, B], axis=1), jnp.zeros(n, dtype=bool), jnp.zeros(n, dtype=int))
    W, _, order = jax.lax.fori_loop(0, n, eliminate, start)
    return W, order


def lu_solve(M, B):
    """Solve M X = B (M n x n, B n x r) by :func:`_eliminate` and back substitution (a rolled loop)."""
    n = M.shape[0]
    if n == 0:  # no unknowns (a model without constraints asks for its multipliers)
        return jnp.zeros_like(B)
    W, order = _eliminate(M, B)

    def substitute(j, X):
        i = n - 1 - j
        row = jax.lax.dynamic_index_in_dim(W, order[i], axis=0, keepdims=False)
        return X.at[i].set((row[n:] - row[:n] @ X) / row[i])

    return jax.lax.fori_loop(0, n, substitute, jnp.zeros_like(B))


def determinant(M):
    """det M (n x n) from :func:`_eliminate`: the product of the pivots, its sign that of the permutation
    of the pivot rows (-1 to the number of its inversions). Differentiable (through the elimination), and
    far smaller to differentiate than the product of :func:`eigh`."""
    W, order = _eliminate(M, jnp.zeros((M.shape[0], 0)))
    inversions = jnp.sum(order[:, None] > order[None, :], where=jnp.triu(jnp.ones((len(order),) * 2, dtype=bool), 1))
    return jnp.where(inversions % 2 == 0, 1.0, -1.0) * jnp.prod(W[order, jnp.arange(len(order))])


def linear_solve(M, B):
    """Solve M X = B (B (n,) or (n, r)) by :func:`lu_solve`, differentiable in M and B in forward and
    reverse mode: ``jax.lax.custom_linear_solve`` makes every derivative another solve with M or M^T
    (dX = M^{-1} (dB - dM X)), never the elimination loop differentiated or transposed."""

    def lu(A, b):
        return lu_solve(A, b[:, None])[:, 0] if b.ndim == 1 else lu_solve(A, b)

    return jax.lax.custom_linear_solve(
        lambda X: M @ X, B, solve=lambda _, b: lu(M, b), transpose_solve=lambda _, b: lu(M.T, b)
    )


def _reflector(x, k: int):
    """The unit vector v (zero above entry k) of the Householder reflection I - 2 v v^T that maps x's
    entries from k on onto a multiple of e_k; v = 0 (the identity) where those entries are all zero."""
    x = jnp.where(jnp.arange(x.shape[0]) >= k, x, 0.0)
    alpha = -jnp.where(x[k] >= 0, 1.0, -1.0) * jnp.linalg.norm(x)
    v = x.at[k].add(-alpha)
    norm = jnp.linalg.norm(v)
    return v / jnp.where(norm > 0, norm, 1.0)


def tangent_basis(A):
    """Orthonormal basis Z (n, n - m) of null(A), A (m, n) of full row rank: Householder reflections
    P_k turn A^T into [R; 0], and Z is the trailing n - m columns of P_1 ... P_m."""
    m, n = A.shape

    def reflect(k, carry):
        V, Q = carry
        v = _reflector(jax.lax.dynamic_index_in_dim(V, k, axis=1, keepdims=False), k)
        return V - 2.0 * jnp.outer(v, v @ V), Q - 2.0 * jnp.outer(Q @ v, v)

    _, Q = _loop(m, reflect, (A.T, jnp.eye(n)))
    return Q[:, m:]


def reduced_hessian(H, A):
    """Z^T H Z with Z = :func:`tangent_basis` of A (A m x n, full row rank), the reduced Hessian of the
    stability test (general form of Sec. 4.8, Eqs. 45-47)."""
    Z = tangent_basis(A)
    return Z.T @ H @ Z


def _sqrt0(x):
    """sqrt(x) for x >= 0 with a finite derivative at 0 (where it is taken as 0)."""
    return jnp.where(x > 0, jnp.sqrt(jnp.where(x > 0, x, 1.0)), 0.0)


def jacobi_eigh(S, vectors: bool = False, max_sweeps: int = 16):
    """Eigenvalues (ascending) of the symmetric S by cyclic Jacobi rotations (Numerical Recipes'
    update formulas: the rotated rows and columns, then the pivot entries set exactly), sweeps over every
    pair until the off-diagonal part is at rounding level (its squares below 1e-32 of the whole; at most
    ``max_sweeps``); convergence is quadratic (a 6 x 6 reaches rounding level in 5 or 6). With ``vectors``,
    also the orthonormal eigenvectors (columns, in the same order). Each rotation updates two rows and two
    columns, indexed by the pair (one rolled loop step), so that under vmap it is elementwise arithmetic on
    batch vectors; and no LAPACK custom call enters a batched program (a syevd after the continuation loop
    wedged two-device CPU runs)."""
    n = S.shape[0]
    pairs = jnp.asarray(np.array([(p, q) for p in range(n) for q in range(p + 1, n)], dtype=np.int32).reshape(-1, 2))

    def rotate(i, carry):
        A, V = carry
        p, q = pairs[i, 0], pairs[i, 1]
        app, aqq, apq = A[p, p], A[q, q], A[p, q]
        d = aqq - app
        # t = tan of the angle that zeroes a_pq, the smaller root (|angle| <= pi/4)
        den = jnp.abs(d) + _sqrt0(d * d + 4.0 * apq * apq)
        t = jnp.where(den > 0, 2.0 * apq * jnp.where(d >= 0, 1.0, -1.0) / jnp.where(den > 0, den, 1.0), 0.0)
        c = 1.0 / jnp.sqrt(1.0 + t * t)
        s = t * c

        def turn(M, axis):  # columns (axis 1) or rows (axis 0) p and q rotated
            at = lambda k: jax.lax.dynamic_index_in_dim(M, k, axis=axis, keepdims=False)  # noqa: E731
            mp, mq = at(p), at(q)
            put = lambda M, k, v: jax.lax.dynamic_update_index_in_dim(M, v, k, axis=axis)  # noqa: E731
            return put(put(M, p, c * mp - s * mq), q, s * mp + c * mq)

        A = turn(turn(A, 1), 0)
        A = A.at[p, p].set(app - t * apq).at[q, q].set(aqq + t * apq).at[p, q].set(0.0).at[q, p].set(0.0)
        return A, turn(V, 1) if vectors else V

    def sweep(carry):
        A, V, k = carry
        A, V = _loop(len(pairs), rotate, (A, V))
        return A, V, k + 1

    def going(carry):
        A, _, k = carry
        off = A - jnp.diag(jnp.diagonal(A))
        return (k < max_sweeps) & (jnp.sum(off * off) > 1e-32 * jnp.sum(A * A))

    A, V, _ = jax.lax.while_loop(going, sweep, (S, jnp.eye(n) if vectors else jnp.zeros((n, 0)), 0))
    w = jnp.diagonal(A)
    order = jnp.argsort(w)
    return (w[order], V[:, order]) if vectors else w[order]


@jax.custom_jvp
def eigh(S):
    """Eigenvalues (ascending) and orthonormal eigenvectors (columns) of the symmetric S, one
    :func:`jacobi_eigh` with vectors; the values differentiated by first-order perturbation theory,
    d lambda_i = v_i^T dS v_i (differentiating through the rotations instead made reverse mode some 600 times
    slower), the vectors without a derivative. One set of rotations serves both the values and their
    derivative."""
    return jacobi_eigh(S, vectors=True)


@eigh.defjvp
def _eigh_jvp(primals, tangents):
    w, V = eigh(primals[0])
    return (w, V), (jnp.einsum("ji,jk,ki->i", V, tangents[0], V), jnp.zeros_like(V))


def _tridiagonal(S):
    """The diagonal a and the off-diagonal b of T = P^T S P (S symmetric n x n, P orthogonal): n - 2
    Householder reflections, each applied from both sides; the eigenvalues are unchanged."""

    def reflect(k, S):
        v = _reflector(jax.lax.dynamic_index_in_dim(S, k, axis=1, keepdims=False), k + 1)
        S = S - 2.0 * jnp.outer(v, v @ S)
        return S - 2.0 * jnp.outer(S @ v, v)

    S = _loop(max(S.shape[0] - 2, 0), reflect, S)
    return jnp.diagonal(S), jnp.diagonal(S, offset=1)


#: bisection steps of :func:`smallest_eigenvalue`: the Gershgorin bracket halved down to 2^-64 of its width
BISECTIONS = 64


def _bisect_smallest(S):
    """The smallest eigenvalue of the symmetric S as the supremum of the shifts s for which T - s I is
    positive definite, T the tridiagonal form of S (:func:`_tridiagonal`): bisection of the bracket
    [Gershgorin's lower bound, min_i T_ii], each step the pivots d_i = a_i - s - b_{i-1}^2 / d_{i-1}
    of the shifted T (all positive: s lies below the spectrum; Sturm's count, Sylvester's inertia)."""
    a, b = _tridiagonal(S)
    if a.shape[0] == 1:
        return a[0]
    r = jnp.abs(jnp.concatenate([b, jnp.zeros(1)])) + jnp.abs(jnp.concatenate([jnp.zeros(1), b]))
    b2 = b * b

    def step(_, bracket):
        lo, hi = bracket
        s = 0.5 * (lo + hi)

        def pivot(i, c):
            d, below = c
            d = a[i + 1] - s - b2[i] / jnp.where(d != 0, d, 1.0)
            return d, below & (d > 0)

        _, below = _loop(a.shape[0] - 1, pivot, (a[0] - s, a[0] - s > 0))
        return jnp.where(below, s, lo), jnp.where(below, hi, s)

    lo, hi = jax.lax.fori_loop(0, BISECTIONS, step, (jnp.min(a - r), jnp.min(a)))
    return 0.5 * (lo + hi)


#: relative gap of the inverse iteration's shift below the eigenvalue (:func:`eigenvector`)
SHIFT = 1e-10


def eigenvector(S, lam):
    """A unit eigenvector of the symmetric S for its smallest eigenvalue ``lam``: two steps of inverse
    iteration, (S - s I) v_{k+1} = v_k with the shift s = lam - SHIFT max|S_ij| just below it, from a start
    vector with no zero entry (sin 1, ..., sin n). Each step shrinks the other eigenvectors' components by
    SHIFT max|S_ij| / gap (the gap to the next eigenvalue), and the near-singular solve is the classical
    accurate one: its error lies along v. Two LU solves (:func:`lu_solve`, rolled loops); where lam is
    repeated, v is a unit vector of its eigenspace."""
    n = S.shape[0]
    scale = jnp.max(jnp.abs(S))
    M = S - (lam - SHIFT * jnp.where(scale > 0, scale, 1.0)) * jnp.eye(n)
    v = jnp.sin(jnp.arange(1.0, n + 1.0))[:, None]
    for _ in range(2):
        v = lu_solve(M, v)
        v = v / jnp.linalg.norm(v)
    return v[:, 0]


@jax.custom_jvp
def smallest_eigenvalue(S):
    """The smallest eigenvalue of the symmetric S (n x n, n > 0) by bisection on its tridiagonal form
    (:func:`_bisect_smallest`): one reflection per column and a rolled loop of scalar pivots, a far
    smaller program than the Jacobi sweeps of :func:`eigh` (the stability test of every solve);
    differentiated by first-order perturbation theory, d lambda = v^T dS v, v by inverse iteration
    (:func:`eigenvector`: two LU solves, some 15 times smaller to compile than Jacobi's vectors)."""
    return _bisect_smallest(S)


@smallest_eigenvalue.defjvp
def _smallest_eigenvalue_jvp(primals, tangents):
    lam = smallest_eigenvalue(primals[0])
    v = eigenvector(primals[0], lam)
    return lam, v @ tangents[0] @ v


def symmetric_pivots(S):
    """The pivots d_k of the symmetric elimination of S (an unpivoted LDL^T, n steps): all positive
    exactly when S is positive definite (Sylvester's criterion), and their product is det S."""
    n = S.shape[0]
    rows = jnp.arange(n)

    def eliminate(k, carry):
        S, pivots = carry
        d = S[k, k]
        col = jnp.where(rows > k, jax.lax.dynamic_index_in_dim(S, k, axis=1, keepdims=False), 0.0)
        return S - jnp.outer(col, col) / d, pivots.at[k].set(d)

    return _loop(n, eliminate, (S, jnp.zeros(n)))[1]


def positive_definite(S):
    """Whether the symmetric S is positive definite: every pivot of its symmetric elimination is positive
    (:func:`symmetric_pivots`). Only the signs are read, no eigenvalue."""
    return jnp.all(symmetric_pivots(S) > 0)
