"""The engine's algorithms for large models, on sparse matrices: the KKT solve (Eq. 14) by a sparse LU
factorisation (SuperLU, :func:`scipy.sparse.linalg.splu`, after a fill-reducing column ordering), the
stability test by an inertia count (Sylvester's law on a sparse LDL^T), the reduced Hessian's smallest
eigenvalue by shift-invert Lanczos, load continuation (Sec. 3.3) and relaxation from a drawing.

The dense engine (:mod:`tensejax.engine.continuation`, :mod:`tensejax.engine.relax`) holds n^2 numbers per
point and costs n^3 per factorisation; here memory and work follow the nonzeros of the KKT matrix: a few per
member. The iterations run on the host, each of them one call of a compiled residual or Jacobian program
(:mod:`tensejax.models.members`) and one factorisation; the decisions are the dense continuation's (the same
:class:`~tensejax.engine.continuation.Options`, statuses and acceptance tests), without its Broyden start.

A problem is what :func:`continuation` and :func:`relax` ask of a model along a path theta(t), t in [0, 1]
(:class:`Problem`): the residual F(z; t), its Jacobian's blocks H (n_q, n_q) and A (m, n_q) as sparse matrices,
dF/dt, and the admissibility rule of the model's multipliers.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .continuation import Options, exact_criterion
from .solution import Status


class Problem(Protocol):
    n_q: int

    def residual(self, z: np.ndarray, t: float) -> np.ndarray: ...

    def matrices(self, z: np.ndarray, t: float) -> tuple[sp.csr_matrix, sp.csr_matrix]: ...

    def dF_dt(self, z: np.ndarray, t: float) -> np.ndarray: ...

    def admissible(self, z: np.ndarray) -> int: ...


def kkt(H, A) -> sp.csc_matrix:
    """K = [[H, A^T], [A, 0]], the KKT matrix of Eq. 14."""
    return sp.bmat([[H, A.T], [A, None]], format="csc")


def factor(K: sp.spmatrix):
    """The sparse LU factorisation of K (SuperLU, COLAMD column ordering, partial pivoting); ``.solve(b)``."""
    return spla.splu(sp.csc_matrix(K))


#: the relative regularisation delta of the inertia test (:func:`stable`)
INERTIA_DELTA = 1e-9


def stable(H, A) -> bool:
    """Whether the reduced Hessian Z^T H Z (Z a basis of null(A)) is positive definite (Sec. 4.8, Eqs. 45-47).

    By Sylvester's law of inertia on a symmetric LDL^T of K_delta = [[H, A^T], [A, -delta I]] (SuperLU with
    diagonal pivots in a symmetric ordering, which is an LDL^T of the permuted matrix: U = D L^T): its
    negative pivots are the m of the -delta I block's Schur complement and those of H + A^T A / delta, which
    for a small delta (``INERTIA_DELTA`` relative to A's and H's scales) has the inertia of Z^T H Z on null(A)
    and is positive on the rest. Stable iff exactly m pivots are negative. Where the symmetric factorisation
    needs an off-diagonal pivot (a zero pivot met), the smallest eigenvalue decides instead."""
    m = A.shape[0]
    h = max(abs(H).max(), np.finfo(float).tiny) if H.nnz else 1.0
    a = abs(A).max() if A.nnz else 1.0
    delta = INERTIA_DELTA * a * a / h
    K = sp.bmat([[H, A.T], [A, -delta * sp.eye(m)]], format="csc")
    try:
        lu = spla.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:  # exactly singular: not positive definite on null(A)
        return False
    if np.array_equal(lu.perm_r, lu.perm_c):
        return int(np.sum(lu.U.diagonal() < 0)) == m
    return lowest_eigenvalue(factor(kkt(H, A)), H.shape[0]) > 0


def lowest_eigenvalue(lu, n_q: int, positive: bool | None = None) -> float:
    """The smallest eigenvalue of the reduced Hessian Z^T H Z from the factorisation ``lu`` of the KKT matrix K:
    the operator S v = (K^-1 [v; 0])_q is Z (Z^T H Z)^-1 Z^T, whose eigenvalues are 1 / mu (and zeros on
    range(A^T)); shift-invert Lanczos (ARPACK) gives its largest, 1 / mu_min, where the reduced Hessian is
    positive definite (``positive``; None: not known), and its most negative, whose mu is the negative eigenvalue
    nearest zero, where it is not."""
    n_z = lu.shape[0]

    def apply(v):
        return lu.solve(np.concatenate([v, np.zeros(n_z - n_q)]))[:n_q]

    S = spla.LinearOperator((n_q, n_q), matvec=apply, dtype=float)
    if n_q <= 2:
        vals = np.linalg.eigvalsh(np.column_stack([apply(e) for e in np.eye(n_q)]))
    else:
        ends = [] if positive is False else ["LA"]
        ends += [] if positive is True else ["SA"]
        vals = np.concatenate([spla.eigsh(S, k=1, which=w, tol=1e-12, v0=np.ones(n_q))[0] for w in ends])
    lo, hi = vals.min(), vals.max()
    scale = max(abs(lo), abs(hi), np.finfo(float).tiny)
    if lo < -1e-12 * scale and positive is not True:
        return float(1.0 / lo)
    return float(1.0 / hi) if hi > 0 else -np.inf


class Reached(NamedTuple):
    """The last accepted equilibrium z at load factor t, why continuation stopped (CONVERGED at t = 1), the Newton
    iterations, the residual there and the factorisation of its KKT matrix (None where none was accepted)."""

    z: np.ndarray
    t: float
    status: int
    iterations: int
    residual: float
    lu: object


def _check(problem: Problem, z, H, A, exact: bool) -> int:
    status = problem.admissible(z)
    if exact and status == Status.CONVERGED and not stable(H, A):
        return Status.UNSTABLE
    return status


def _corrected(problem: Problem, z, t, opts: Options, steps: int):
    """Newton at load factor t from z: (z, its residual, iterations, why it failed or None), with the
    dense continuation's monotonicity test (a residual that grows from the third iteration on) and step cap."""
    r_prev = np.inf
    for k in range(steps + 1):
        F = problem.residual(z, t)
        r = float(np.max(np.abs(F), initial=0.0))
        if r <= opts.tol:
            return z, r, k, None
        if k == steps or not np.isfinite(r) or (k >= 3 and r > r_prev):
            return z, r, k, Status.NONFINITE if not np.isfinite(r) else Status.FOLD
        dz = factor(kkt(*problem.matrices(z, t))).solve(-F)
        z = z + dz * min(1.0, float(opts.max_step) / max(float(np.max(np.abs(dz))), np.finfo(float).tiny))
        r_prev = r
    raise AssertionError("unreachable")


def _accepted(problem: Problem, z, t, opts: Options):
    """At a converged z: the factorisation there, the tangent dz/dt and z polished by one free Newton step."""
    H, A = problem.matrices(z, t)
    lu = factor(kkt(H, A))
    sol = lu.solve(-np.stack([problem.residual(z, t), problem.dF_dt(z, t)], axis=1))
    polish = sol[:, 0] if np.max(np.abs(sol[:, 0])) < 1e-8 else 0.0
    return z + polish, sol[:, 1], lu, H, A


def continuation(problem: Problem, z0: np.ndarray, opts: Options) -> Reached:
    """Follow the equilibrium from t = 0 (z0 one) to t = 1 (:mod:`tensejax.engine.continuation`'s decisions):
    the tangent predictor, Newton's corrector; an increment is accepted when converged, near its predictor
    (``max_correction``, else JUMP) and admissible (stable under the exact criterion); it doubles after an
    acceptance (unless it follows a halving) and halves after a failure, down to ``min_increment``, where the
    last failure's reason is the status; ``max_trips`` caps the Newton iterations and decisions."""
    exact = exact_criterion(opts.criterion)
    z, r, it, why = _corrected(problem, np.asarray(z0, dtype=float), 0.0, opts, int(opts.increment_steps))
    if why is not None:
        return Reached(z, 0.0, Status.MAX_STEPS if why == Status.FOLD else why, it, r, None)
    z, zdot, lu, H, A = _accepted(problem, z, 0.0, opts)
    status = _check(problem, z, H, A, exact)
    if status != Status.CONVERGED:
        return Reached(z, 0.0, status, it, r, lu)
    t_acc, dt, retry, trips = 0.0, 1.0, False, it
    while trips < opts.max_trips:
        t = 1.0 if dt >= 1.0 - t_acc else t_acc + dt
        pred = z + (t - t_acc) * zdot
        zc, rc, k, why = _corrected(problem, pred, t, opts, int(opts.increment_steps))
        trips, it = trips + k + 1, it + k
        if why is None and np.max(np.abs(zc[: problem.n_q] - pred[: problem.n_q])) > opts.max_correction:
            why = Status.JUMP
        if why is None:
            zc, zdot_c, lu_c, H, A = _accepted(problem, zc, t, opts)
            why = _check(problem, zc, H, A, exact)
            why = None if why == Status.CONVERGED else why
        if why is None:
            z, zdot, lu, t_acc, r = zc, zdot_c, lu_c, t, rc
            if t_acc >= 1.0:
                return Reached(z, 1.0, Status.CONVERGED, it, r, lu)
            dt = dt if retry else 2.0 * dt
            retry = False
        else:
            if 0.5 * dt < opts.min_increment:
                return Reached(z, t_acc, why, it, r, lu)
            dt, retry = 0.5 * dt, True
        dt = min(dt, 1.0 - t_acc)
    return Reached(z, t_acc, Status.MAX_TRIPS, it, r, lu)


class Relaxable(Problem, Protocol):
    def energy(self, q: np.ndarray) -> float: ...

    def constraints(self, q: np.ndarray) -> np.ndarray: ...


def relax(problem: Relaxable, q0: np.ndarray, *, ell: float, k: float, opts: Options, max_trips: int = 600,
          sub_steps: int = 40) -> tuple[np.ndarray, int]:  # fmt: skip
    """From q0 (the drawing) to an equilibrium at t = 0, as :func:`tensejax.engine.relax.relax`: augmented
    Lagrangian minimisation (Nocedal & Wright, Alg. 17.4) by Levenberg-Marquardt steps, each the sparse system
    [[H~ + tau I, A^T], [A, -I / mu]] [dq; w] = [-grad L_A; 0] (H~ the Hessian of the Lagrangian at the
    multipliers lambda + mu phi: its Schur complement is the Hessian of L_A); then the multipliers by least
    squares and Newton on the KKT system. Returns z = (q, lambda) and the relaxation's trips."""
    n, grad_tol, phi_tol = problem.n_q, 1e-7 * k * ell, 1e-8 * ell**2
    q = np.asarray(q0, dtype=float)
    m = len(problem.constraints(q))
    lam, mu, tau, violation, steps = np.zeros(m), 10.0 * k / ell**2, 1e-3 * k, np.inf, 0

    def aug(q, lam, mu):
        phi = problem.constraints(q)
        return problem.energy(q) + lam @ phi + 0.5 * mu * phi @ phi, phi

    trips = 0
    for trips in range(1, max_trips + 1):  # noqa: B007  (trips is returned)
        value, phi = aug(q, lam, mu)
        z_aug = np.concatenate([q, lam + mu * phi])
        g = problem.residual(z_aug, 0.0)[:n]
        violation_now = float(np.max(np.abs(phi), initial=0.0))
        gnorm = float(np.max(np.abs(g), initial=0.0))
        solved = gnorm <= grad_tol or steps >= sub_steps
        if solved:
            if violation_now <= phi_tol and gnorm <= grad_tol or not np.isfinite(value):
                break
            lam = lam + mu * phi
            if violation_now > 0.25 * violation and violation_now > phi_tol:
                mu *= 10.0
            violation, steps = violation_now, 0
            continue
        H, A = problem.matrices(z_aug, 0.0)
        M = sp.bmat([[H + tau * sp.eye(n), A.T], [A, -sp.eye(m) / mu]], format="csc")
        dq = factor(M).solve(np.concatenate([-g, np.zeros(m)]))[:n]
        trial = q + dq
        better = aug(trial, lam, mu)[0]
        if np.isfinite(better) and better < value:
            q, tau = trial, tau / 3.0
        else:
            tau *= 4.0
        steps += 1
    # least-squares multipliers at the positions reached: [[I, A^T], [A, 0]] [r; lambda] = [-dU/dq; 0]
    g = problem.residual(np.concatenate([q, np.zeros(m)]), 0.0)[:n]
    _, A = problem.matrices(np.concatenate([q, np.zeros(m)]), 0.0)
    lam = factor(kkt(sp.eye(n), A)).solve(np.concatenate([-g, np.zeros(m)]))[n:]
    return np.concatenate([q, lam]), trips
