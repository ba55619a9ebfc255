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
(:class:`Problem`): the residual F(z; t), its Jacobian, the KKT matrix K = [[H, A^T], [A, 0]], as a sparse
matrix (with shifts of its two diagonal blocks, for the inertia test and the relaxation), dF/dt, and the
admissibility rule of the model's multipliers.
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

    ordering: str  # SuperLU's settings for its KKT matrices (:func:`ordering_of`)
    constant: Start | None  # where K is the same at every z and t of the path (a linear structure): its start

    def kkt(self, z: np.ndarray, t: float, *, shift_q=0.0, shift_lam=0.0, hessian=1.0) -> sp.csc_matrix:
        """[[hessian H + shift_q I, A^T], [A, shift_lam I]] at z, t."""

    def scales(self, K: sp.csc_matrix) -> tuple[float, float]:
        """The largest entries of K's H and A blocks."""

    def dF_dt(self, z: np.ndarray, t: float) -> np.ndarray: ...

    def admissible(self, z: np.ndarray) -> int: ...


#: SuperLU's settings that :func:`ordering_of` chooses from, by name: a symmetric minimum-degree ordering (on
#: K + K^T) with threshold pivoting that keeps the diagonal unless another entry of its column is 10 times larger
#: (where it keeps it, the factorisation is an LDL^T: :func:`negative_pivots`), and COLAMD with partial pivoting
ORDERINGS = {
    "symmetric": {"permc_spec": "MMD_AT_PLUS_A", "diag_pivot_thresh": 0.1, "options": {"SymmetricMode": True}},
    "colamd": {"permc_spec": "COLAMD", "diag_pivot_thresh": 1.0},
}


class Kronecker(NamedTuple):
    """The factorisation of K = L kron I_3 (three identical, independent systems, one per coordinate: a structure
    of free nodes and springs of rest length 0, whose Hessian blocks are k I, as a force density network) by the
    factorisation ``lu`` of L, a third of K's size."""

    lu: object

    @property
    def shape(self):
        return (3 * self.lu.shape[0], 3 * self.lu.shape[1])

    def solve(self, b):
        b = np.asarray(b)
        n = self.lu.shape[0]
        return self.lu.solve(b.reshape(n, -1)).reshape(b.shape)


def _kronecker_factor(K: sp.spmatrix) -> sp.csc_matrix | None:
    """L where K = L kron I_3 (to 1e-13 of K's largest entry: the rounding of its member blocks), else None."""
    if K.shape[0] % 3 or not K.nnz:
        return None
    L = sp.csc_matrix(K[::3, ::3])
    return L if abs(sp.kron(L, sp.eye(3), format="csc") - K).max() <= 1e-13 * abs(K).max() else None


def factor(K: sp.spmatrix, ordering: str = "symmetric"):
    """The sparse LU factorisation of K (SuperLU with the settings ``ORDERINGS[ordering]``); ``.solve(b)``. With
    ``"kronecker"``, a :class:`Kronecker` factorisation where K = L kron I_3, else the symmetric one."""
    if ordering == "kronecker":
        L = _kronecker_factor(K)
        return factor(K) if L is None else Kronecker(factor(L))
    return spla.splu(sp.csc_matrix(K), **ORDERINGS[ordering])


def ordering_of(K: sp.spmatrix) -> str:
    """``"kronecker"`` where K = L kron I_3 (:class:`Kronecker`), else the settings of :data:`ORDERINGS` whose factors
    of K have the fewest nonzeros (chosen once per structure, at its reference equilibrium: minimum degree suits
    grids such as nets, COLAMD chains of bars such as towers)."""
    if _kronecker_factor(K) is not None:
        return "kronecker"

    def fill(o):
        try:
            return factor(K, o).nnz
        except RuntimeError:  # singular
            return np.inf

    return min(ORDERINGS, key=fill)


def ldl(K: sp.spmatrix):
    """A symmetric factorisation of K that pivots on the diagonal only (SuperLU's symmetric mode, threshold 0, a
    minimum-degree ordering): an LDL^T of the permuted K for :func:`negative_pivots`. RuntimeError at a zero pivot."""
    return spla.splu(
        sp.csc_matrix(K), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
    )


def negative_pivots(lu) -> int | None:
    """The number of negative eigenvalues of K from its factorisation (:func:`factor`), by Sylvester's law of
    inertia: where the rows were permuted as the columns (diagonal pivots only), U = D L^T and the signs of D are
    those of K's eigenvalues; None where an off-diagonal pivot was taken."""
    if isinstance(lu, Kronecker):
        n = negative_pivots(lu.lu)
        return None if n is None else 3 * n
    return int(np.sum(lu.U.diagonal() < 0)) if np.array_equal(lu.perm_r, lu.perm_c) else None


#: the relative regularisation delta of the inertia count on K_delta (:func:`stability`)
INERTIA_DELTA = 1e-9


#: the eigenvalue of the reduced Hessian nearest zero, relative to H's scale, above which an inertia count that
#: finds a negative one stands alone (:func:`stability`): the count on K_delta rounds some 1e-16 / INERTIA_DELTA
TRUSTED = 1e-6


#: the Lanczos restarts allowed to one end of the spectrum (:func:`stability`)
LANCZOS_RESTARTS = 20


def stability(problem: Problem, z, t, lu=None) -> tuple[bool, float]:
    """Whether the reduced Hessian Z^T H Z (Z a basis of null(A)) at z, t is positive definite (Sec. 4.8,
    Eqs. 45-47), and its smallest eigenvalue; ``lu``: the factorisation (:func:`factor`) of the KKT matrix K there,
    if at hand.

    The spectrum: the operator S v = (K^-1 [v; 0])_q is Z (Z^T H Z)^-1 Z^T, eigenvalues 1 / mu and zeros on
    range(A^T); its eigenvalue of largest magnitude (shift-invert Lanczos, ARPACK) gives mu_0, the eigenvalue
    nearest zero: the smallest where all are positive, and a proof of instability where negative (as past a
    fold). The inertia: K has m + (the negative mu) negative eigenvalues (Gould's theorem, A of full rank), which
    Sylvester's law counts on the factorisation where it took diagonal pivots only (:func:`negative_pivots`);
    elsewhere (a zero diagonal met) on a symmetric LDL^T of K_delta = [[H, A^T], [A, -delta I]], whose negative
    pivots are the m of the -delta I block and those of its Schur complement H + A^T A / delta (Finsler): the
    negative mu above the rounding (:data:`TRUSTED`). Stable where mu_0 > 0 and no negative mu is counted;
    unstable where one is counted and mu_0 is above the rounding; otherwise the most negative eigenvalue of S
    decides (a negative one beyond 1e-12 of the largest, the rounding of its zeros: unstable) and gives the
    smallest mu. That end of S's spectrum lies next to its cluster of zeros, where Lanczos converges slowly: after
    :data:`LANCZOS_RESTARTS` restarts without a negative eigenvalue the point counts as stable (mu_0 > 0 then,
    below TRUSTED of H's scale: a structure near neutral stability, such as a tall tower near buckling)."""
    n_q = problem.n_q
    lu = lu or factor(problem.kkt(z, t), problem.ordering)
    m = lu.shape[0] - n_q

    def apply(v):
        return lu.solve(np.concatenate([v, np.zeros(m)]))[:n_q]

    def end(which):
        if n_q <= 8:  # ARPACK needs more unknowns than its Krylov space
            vals = np.linalg.eigvalsh(np.column_stack([apply(e) for e in np.eye(n_q)])) if n_q else np.ones(1)
            return float({"LM": vals[np.argmax(np.abs(vals))], "SA": vals.min()}[which])
        S = spla.LinearOperator((n_q, n_q), matvec=apply, dtype=float)
        try:
            return float(spla.eigsh(S, k=1, which=which, tol=1e-12, v0=np.ones(n_q), maxiter=LANCZOS_RESTARTS,
                                    return_eigenvectors=False)[0])  # fmt: skip
        except spla.ArpackNoConvergence as err:  # the end near S's cluster of zeros: none negative found
            return float(np.min(err.eigenvalues, initial=0.0))

    largest = end("LM")
    mu_0 = 1.0 / largest if largest else np.inf
    if mu_0 < 0:
        return False, mu_0
    negative = negative_pivots(lu)
    if negative == m:
        return True, mu_0
    h, a = problem.scales(problem.kkt(z, t))
    if negative is None:
        try:
            negative = negative_pivots(ldl(problem.kkt(z, t, shift_lam=-INERTIA_DELTA * a * a / h)))
        except RuntimeError:  # a zero pivot
            pass
    extra = None if negative is None else negative - m
    if extra == 0:
        return True, mu_0
    lo = end("SA")
    if extra is not None and mu_0 > TRUSTED * h or lo < -1e-12 * abs(largest):
        return False, 1.0 / lo if lo < 0 else -np.inf
    return True, mu_0


class Reached(NamedTuple):
    """The last accepted equilibrium z at load factor t, why continuation stopped (CONVERGED at t = 1), the Newton
    iterations, the residual there, the factorisation of its KKT matrix (None where none was accepted) and its
    :func:`stability` (None where not computed: the paper's criterion)."""

    z: np.ndarray
    t: float
    status: int
    iterations: int
    residual: float
    lu: object
    stability: tuple[bool, float] | None = None


class Start(NamedTuple):
    """An accepted equilibrium at t = 0 to continue from: z, its residual, its KKT factorisation and stability."""

    z: np.ndarray
    residual: float
    lu: object
    stability: tuple[bool, float] | None


def _factor_at(problem: Problem, z, t):
    """The factorisation of K at z, t: the start's where K is constant along the path."""
    return problem.constant.lu if problem.constant else factor(problem.kkt(z, t), problem.ordering)


def _check(problem: Problem, z, t, lu, exact: bool):
    """The status of an equilibrium (admissible, and stable under the exact criterion) and its stability."""
    status = problem.admissible(z)
    if not exact or status != Status.CONVERGED:
        return status, None
    stab = problem.constant.stability if problem.constant and problem.constant.stability else None
    stab = stab or stability(problem, z, t, lu)
    return (Status.CONVERGED if stab[0] else Status.UNSTABLE), stab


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
        try:
            dz = _factor_at(problem, z, t).solve(-F)
        except RuntimeError:  # K exactly singular: no Newton step (a mechanism, e.g. once cables slacken)
            return z, r, k, Status.FOLD
        z = z + dz * min(1.0, float(opts.max_step) / max(float(np.max(np.abs(dz))), np.finfo(float).tiny))
        r_prev = r
    raise AssertionError("unreachable")


def _accepted(problem: Problem, z, t):
    """At a converged z: z polished by one Newton step where it is small (quadratic convergence), and the
    factorisation of the KKT matrix there."""
    lu = _factor_at(problem, z, t)
    dz = lu.solve(-problem.residual(z, t))
    return (z + dz if np.max(np.abs(dz)) < 1e-8 else z), lu


def start(problem: Problem, z0: np.ndarray, opts: Options) -> Reached | Start:
    """The equilibrium at t = 0 from z0 (Newton to the tolerance), accepted (a :class:`Start`) or why not (a
    :class:`Reached` at t = 0)."""
    z, r, it, why = _corrected(problem, np.asarray(z0, dtype=float), 0.0, opts, int(opts.increment_steps))
    if why is not None:
        return Reached(z, 0.0, Status.MAX_STEPS if why == Status.FOLD else why, it, r, None)
    z, lu = _accepted(problem, z, 0.0)
    status, stab = _check(problem, z, 0.0, lu, exact_criterion(opts.criterion))
    return Start(z, r, lu, stab) if status == Status.CONVERGED else Reached(z, 0.0, status, it, r, lu, stab)


def continuation(problem: Problem, origin: Start, opts: Options) -> Reached:
    """Follow the equilibrium from the accepted ``origin`` at t = 0 (:func:`start`) to t = 1, with
    :mod:`tensejax.engine.continuation`'s decisions: the tangent predictor, Newton's corrector; an increment is
    accepted when converged, near its predictor (``max_correction``, else JUMP) and admissible (stable under the
    exact criterion); it doubles after an acceptance (unless it follows a halving) and halves after a failure,
    down to ``min_increment``, where the last failure's reason is the status; ``max_trips`` caps the Newton
    iterations and decisions."""
    exact = exact_criterion(opts.criterion)
    z, r, lu, stab = origin
    zdot = lu.solve(-problem.dF_dt(z, 0.0))
    t_acc, dt, retry, trips, it = 0.0, 1.0, False, 0, 0
    while trips < opts.max_trips:
        t = 1.0 if dt >= 1.0 - t_acc else t_acc + dt
        pred = z + (t - t_acc) * zdot
        zc, rc, k, why = _corrected(problem, pred, t, opts, int(opts.increment_steps))
        trips, it = trips + k + 1, it + k
        if why is None and np.max(np.abs(zc[: problem.n_q] - pred[: problem.n_q])) > opts.max_correction:
            why = Status.JUMP
        if why is None:
            try:
                zc, lu_c = _accepted(problem, zc, t)
                why, stab_c = _check(problem, zc, t, lu_c, exact)
                why = None if why == Status.CONVERGED else why
            except RuntimeError:  # K exactly singular at a converged point: not a strict minimum
                why = Status.UNSTABLE
        if why is None:
            z, lu, stab, t_acc, r = zc, lu_c, stab_c, t, rc
            if t_acc >= 1.0:
                return Reached(z, 1.0, Status.CONVERGED, it, r, lu, stab)
            zdot = lu.solve(-problem.dF_dt(z, t))
            dt = dt if retry else 2.0 * dt
            retry = False
        else:
            if 0.5 * dt < opts.min_increment:
                return Reached(z, t_acc, why, it, r, lu, stab)
            dt, retry = 0.5 * dt, True
        dt = min(dt, 1.0 - t_acc)
    return Reached(z, t_acc, Status.MAX_TRIPS, it, r, lu, stab)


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
        M = problem.kkt(z_aug, 0.0, shift_q=tau, shift_lam=-1.0 / mu)
        dq = factor(M, problem.ordering).solve(np.concatenate([-g, np.zeros(m)]))[:n]
        trial = q + dq
        better = aug(trial, lam, mu)[0]
        if np.isfinite(better) and better < value:
            q, tau = trial, tau / 3.0
        else:
            tau *= 4.0
        steps += 1
    # least-squares multipliers at the positions reached: [[I, A^T], [A, 0]] [r; lambda] = [-dU/dq; 0]
    z = np.concatenate([q, np.zeros(m)])
    g = problem.residual(z, 0.0)[:n]
    lam = factor(problem.kkt(z, 0.0, shift_q=1.0, hessian=0.0), problem.ordering).solve(
        np.concatenate([-g, np.zeros(m)])
    )[n:]
    return np.concatenate([q, lam]), trips
