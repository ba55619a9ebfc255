"""The small dense linear algebra of the solver (no LAPACK inside batched programs) against NumPy's LAPACK."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tensejax.engine.linalg import (
    determinant,
    eigenvector,
    eigh,
    jacobi_eigh,
    lu_solve,
    positive_definite,
    reduced_hessian,
    smallest_eigenvalue,
)

RNG = np.random.default_rng(7)


def test_lu_solve_matches_lapack_including_pivoting():
    for n, m in ((12, 3), (15, 3), (24, 6)):  # direct and inverse KKT sizes of the 3-PUPS, and the nodal one's
        M = RNG.normal(size=(50, n, n))
        M[:, 0, 0] = 0.0  # a zero leading entry forces a row exchange
        M[:, n - m :, n - m :] = 0.0  # and the zero block of a KKT matrix (its constraints' rows)
        B = RNG.normal(size=(50, n, 2))
        X = jax.vmap(lu_solve)(jnp.asarray(M), jnp.asarray(B))
        # both are backward stable; condition numbers of these draws stay below ~1e4
        np.testing.assert_allclose(X, np.linalg.solve(M, B), rtol=0, atol=1e-10)


def test_determinant_matches_lapack_with_the_sign_of_the_row_swaps_and_its_derivative():
    for n in (1, 2, 6):
        M = RNG.normal(size=(40, n, n))
        M[:20, 0, 0] = 0.0  # row exchanges forced: an odd or even number of them
        np.testing.assert_allclose(jax.vmap(determinant)(jnp.asarray(M)), np.linalg.det(M), rtol=1e-12, atol=0)
    # permutation matrices: every pivot is a 1 found in another row, the determinant the permutation's sign
    for _ in range(20):
        perm = RNG.permutation(7)
        P = np.eye(7)[perm]
        assert float(determinant(jnp.asarray(P))) == np.linalg.det(P).round()
    M, dM = RNG.normal(size=(2, 6, 6))
    _, slope = jax.jvp(determinant, (jnp.asarray(M),), (jnp.asarray(dM),))
    # Jacobi's formula d det = det tr(M^-1 dM)
    assert float(slope) == pytest.approx(np.linalg.det(M) * np.trace(np.linalg.solve(M, dM)), rel=1e-11)


def test_reduced_hessian_has_the_eigenvalues_of_any_orthonormal_null_space_basis():
    H = RNG.normal(size=(9, 9))
    H = H + H.T
    A = RNG.normal(size=(3, 9))
    Z = np.linalg.qr(A.T, mode="complete")[0][:, 3:]  # another orthonormal basis of null(A)
    S = np.asarray(reduced_hessian(jnp.asarray(H), jnp.asarray(A)))
    np.testing.assert_allclose(S, S.T, atol=1e-12)  # orthogonal congruence keeps symmetry
    np.testing.assert_allclose(np.linalg.eigvalsh(S), np.linalg.eigvalsh(Z.T @ H @ Z), atol=1e-12)


def test_positive_definite_agrees_with_the_smallest_eigenvalue():
    G = RNG.normal(size=(200, 6, 6))
    S = G @ np.swapaxes(G, 1, 2) + RNG.uniform(-3.0, 1.0, size=(200, 1, 1)) * np.eye(6)
    pd = np.asarray(jax.jit(jax.vmap(positive_definite))(jnp.asarray(S)))
    truth = np.linalg.eigvalsh(S)[:, 0] > 0
    assert 0 < truth.sum() < 200 and np.array_equal(pd, truth)  # both answers occur


def test_jacobi_eigenvalues_match_lapack_including_repeated_ones():
    Q = np.linalg.qr(RNG.normal(size=(6, 6)))[0]
    repeated = Q @ np.diag([-1.0, 1.0, 1.0, 2.0, 2.0, 3.0]) @ Q.T  # the symmetric pose has equal pairs
    G = RNG.normal(size=(100, 6, 6))
    S = np.concatenate([np.stack([repeated, np.diag([3.0, -2.0, 1.0, 0.0, 5.0, 4.0])]), G + np.swapaxes(G, 1, 2)])
    w = jax.jit(jax.vmap(lambda S: eigh(S)[0]))(jnp.asarray(S))  # batched, as the solver calls it
    np.testing.assert_allclose(w, np.linalg.eigvalsh(S), rtol=0, atol=1e-12)


def test_jacobi_smallest_eigenvalue_has_the_perturbation_derivative():
    """d lambda_min / dS = v v^T for a simple eigenvalue with unit eigenvector v (first-order perturbation)."""
    G = RNG.normal(size=(6, 6))
    S, D = G + G.T, RNG.normal(size=(6, 6))
    D = D + D.T
    w, V = np.linalg.eigh(S)
    _, dlam = jax.jvp(lambda S: eigh(S)[0][0], (jnp.asarray(S),), (jnp.asarray(D),))
    np.testing.assert_allclose(dlam, V[:, 0] @ D @ V[:, 0], rtol=1e-9)
    grad = jax.grad(lambda S: eigh(S)[0][0])(jnp.asarray(S))  # reverse mode: the transposed rule
    np.testing.assert_allclose(grad, np.outer(V[:, 0], V[:, 0]), atol=1e-10)


def test_smallest_eigenvalue_matches_lapack_and_has_the_perturbation_derivative():
    """Bisection on the tridiagonal form against LAPACK's syevd, to rounding level relative to |S|: random
    symmetric matrices of the solver's sizes, a zero, a diagonal, a multiple of I (a repeated smallest
    eigenvalue), and scales 1e-9 and 1e9; the derivative as for :func:`eigh`, forward and reverse."""
    for n in (1, 2, 6, 12):
        G = RNG.normal(size=(60, n, n))
        S = G + np.swapaxes(G, 1, 2)
        S[0], S[1], S[2] = 0.0, np.diag(RNG.normal(size=n)), 2.5 * np.eye(n)
        S[3] *= 1e-9
        S[4] *= 1e9
        w = np.asarray(jax.jit(jax.vmap(smallest_eigenvalue))(jnp.asarray(S)))
        truth = np.linalg.eigvalsh(S)
        scale = np.maximum(np.abs(truth).max(axis=1), 1e-300)
        assert np.max(np.abs(w - truth[:, 0]) / scale) < 1e-14
    G = RNG.normal(size=(6, 6))
    S, D = G + G.T, RNG.normal(size=(6, 6))
    D = D + D.T
    V = np.linalg.eigh(S)[1]
    _, dlam = jax.jvp(smallest_eigenvalue, (jnp.asarray(S),), (jnp.asarray(D),))
    np.testing.assert_allclose(dlam, V[:, 0] @ D @ V[:, 0], rtol=1e-9)
    np.testing.assert_allclose(jax.grad(smallest_eigenvalue)(jnp.asarray(S)), np.outer(V[:, 0], V[:, 0]), atol=1e-10)


def test_inverse_iteration_eigenvector_matches_lapack():
    """The smallest eigenvalue's unit eigenvector by inverse iteration (the derivative rule's v) against
    LAPACK's, up to sign, for random symmetric matrices of the solver's sizes, scaled by 1e-9 and 1e9, and
    with a gap of 1e-4 |S| above the smallest eigenvalue; where it is repeated (a multiple of I, a double
    eigenvalue), a unit vector of its eigenspace; for S = 0, a unit vector."""
    for n in (1, 2, 6, 9):
        G = RNG.normal(size=(40, n, n))
        S = G + np.swapaxes(G, 1, 2)
        S[1] *= 1e-9
        S[2] *= 1e9
        w, V = np.linalg.eigh(S)
        if n > 1:  # the next eigenvalue 1e-4 |S| above the smallest
            w[3, 1] = w[3, 0] + 1e-4 * np.abs(w[3]).max()
            S[3] = V[3] @ np.diag(w[3]) @ V[3].T
        v = np.asarray(jax.jit(jax.vmap(eigenvector))(jnp.asarray(S), jnp.asarray(w[:, 0])))
        np.testing.assert_allclose(np.abs(np.sum(v * V[:, :, 0], axis=1)), 1.0, rtol=0, atol=1e-12)
    Q = np.linalg.qr(RNG.normal(size=(6, 6)))[0]
    for S in (Q @ np.diag([-1.0, -1.0, 1.0, 2.0, 2.0, 3.0]) @ Q.T, 2.5 * np.eye(6), np.zeros((6, 6))):
        lam = np.linalg.eigvalsh(S)[0]
        v = np.asarray(eigenvector(jnp.asarray(S), lam))
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(S @ v, lam * v, rtol=0, atol=1e-12)


def test_jacobi_eigenvectors_diagonalise():
    G = RNG.normal(size=(6, 6))
    S = G + G.T
    w, V = jacobi_eigh(jnp.asarray(S), vectors=True)
    np.testing.assert_allclose(np.asarray(V).T @ np.asarray(V), np.eye(6), atol=1e-12)
    np.testing.assert_allclose(np.asarray(V).T @ S @ np.asarray(V), np.diag(w), atol=1e-12)
