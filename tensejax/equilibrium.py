"""The equilibrium engine: KKT residual (Eq. 14), Broyden and damped Newton correctors, load
continuation, implicit derivatives.

Model-agnostic: it sees a :class:`~tensejax.model.Model` only. Unknowns ``z = (q, lambda)`` for the
direct problem (Sec. 3.1) and ``z = (q, lambda, u)`` for the inverse problem (Sec. 3.2, Eq. 16).
Everything runs inside ``jit``/``vmap``: no exceptions, a :class:`Status` per point.
"""

from __future__ import annotations

from enum import IntEnum
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .model import Model


class Status(IntEnum):
    """Per-point outcome of a solve; ``Status(code).message`` explains it."""

    CONVERGED = 0
    MAX_STEPS = 1
    NONFINITE = 2
    OUTSIDE_WORKSPACE = 3
    UNSTABLE = 4
    CABLE_SLACK = 5
    ACTUATOR_IN_TENSION = 6
    FOLD = 7
    JUMP = 8
    INVALID_INPUT = 9
    SADDLE = 10
    MAX_TRIPS = 11

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.CONVERGED: "converged under the full loads to a stable equilibrium (reduced Hessian positive definite) "
    "that the model admits (3-PUPS: taut cables, compressed actuators)",
    Status.MAX_STEPS: "Newton's method did not converge from the warm start",
    Status.NONFINITE: "the iteration produced a non-finite value",
    Status.OUTSIDE_WORKSPACE: "no reference equilibrium exists for these inputs (outside the workspace)",
    Status.UNSTABLE: "the equilibrium is not stable (reduced Hessian not positive definite); load_factor says how "
    "much of the load was reached",
    Status.CABLE_SLACK: "a cable went slack (non-positive tension)",
    Status.ACTUATOR_IN_TENSION: "an actuator went into tension",
    Status.FOLD: "load continuation could not proceed: the branch folds (no nearby equilibrium)",
    Status.JUMP: "load continuation could not proceed: the equilibrium jumps to another branch",
    Status.INVALID_INPUT: "non-finite inputs, parameters or loads",
    Status.SADDLE: "an equilibrium under the full loads, accepted by the paper's criterion, but not a minimum: "
    "the reduced Hessian is not positive definite",
    Status.MAX_TRIPS: "continuation ran out of Options.max_trips before reaching the full loads",
}


class Options(NamedTuple):
    """Solver options (static: changing one recompiles).

    tol: absolute tolerance on the infinity norm of the KKT residual (Eq. 14).
    increment_steps: Newton iterations allowed per continuation increment before it is halved.
    max_step: largest infinity-norm Newton step (keeps the iteration on its branch).
    min_increment: smallest load-factor increment before continuation gives up (fold resolution).
    max_correction: largest corrector move in q away from the predictor before a step counts as a jump
        (0.3 let a whole-load increment land past a fold on another branch; docs/reliability.md).
    max_trips: cap on the total number of Newton iterations and continuation decisions per point.
    broyden_steps: quasi-Newton iterations allowed to the first attempt, the whole load in one
        increment (:func:`first_increment`); a point it does not settle goes through adaptive continuation.
    criterion: ``"exact"`` stops continuation where the reduced Hessian loses definiteness;
        ``"paper"`` only where Newton fails or jumps (Sec. 3.3, condition 3).
    """

    tol: float = 1e-10
    increment_steps: int = 8
    max_step: float = 0.5
    min_increment: float = 1e-4
    max_correction: float = 0.05
    max_trips: int = 400
    broyden_steps: int = 16
    criterion: str = "exact"


class Equilibrium(NamedTuple):
    """An equilibrium (or the last one reached) with everything a user reads off it.

    Every field keeps the leading batch shape of the inputs. ``rho`` holds the actuator inputs
    (solved for by the inverse problem), ``actuator_force`` is dEta/du (compression when positive),
    ``load_factor`` the fraction of the loads reached by continuation (1 when converged).
    """

    x: jax.Array
    q: jax.Array
    lam: jax.Array
    rho: jax.Array
    nodes: dict
    cable_tension: jax.Array
    actuator_force: jax.Array
    spring_length: jax.Array
    residual: jax.Array
    iterations: jax.Array
    min_reduced_hessian_eig: jax.Array
    stable: jax.Array
    status: jax.Array
    load_factor: jax.Array


# --- small dense linear algebra -------------------------------------------------------------------
# Written with masks, static or loop-index slices and elementwise jnp ops over a static size, so that
# vmap turns them into structure-of-arrays code along the batch axis: no LAPACK custom call (getrf,
# geqrf, syevd) enters a batched solve, where batched custom calls hop threads and were seen to hang
# the XLA CPU runtime (large vmapped chunks; any solve on two CPU devices).


def lu_solve(M, B):
    """Solve M X = B (M n x n, B n x r) by Gaussian elimination with partial pivoting: one rolled loop
    step per column, row swaps by masks (no gather), so the program stays small to compile."""
    n = M.shape[0]
    if n == 0:  # no unknowns (a model without constraints asks for its multipliers)
        return jnp.zeros_like(B)
    W = jnp.concatenate([M, B], axis=1)
    rows = jnp.arange(n)
    at = jax.lax.dynamic_index_in_dim

    def eliminate(k, W):
        col = at(W, k, axis=1, keepdims=False)
        is_p = rows == jnp.argmax(jnp.where(rows >= k, jnp.abs(col), -1.0))
        is_k = rows == k
        row_p = jnp.sum(jnp.where(is_p[:, None], W, 0.0), axis=0)
        W = jnp.where(is_k[:, None], row_p, jnp.where(is_p[:, None], at(W, k, axis=0, keepdims=False), W))
        col = jnp.where(is_k, jnp.sum(jnp.where(is_p, col, 0.0)), jnp.where(is_p, at(col, k, 0, keepdims=False), col))
        return W - jnp.where(rows > k, col / row_p[k], 0.0)[:, None] * row_p[None, :]

    W = jax.lax.fori_loop(0, n - 1, eliminate, W)

    def substitute(j, X):
        i = n - 1 - j
        row = at(W, i, axis=0, keepdims=False)
        return jax.lax.dynamic_update_index_in_dim(X, (row[n:] - row[:n] @ X) / at(row, i, 0, keepdims=False), i, 0)

    return jax.lax.fori_loop(0, n, substitute, jnp.zeros_like(B))


def linear_solve(M, B):
    """Solve M X = B (B (n,) or (n, r)) by :func:`lu_solve`, differentiable in M and B in forward and
    reverse mode: ``jax.lax.custom_linear_solve`` makes every derivative another solve with M or M^T
    (dX = M^{-1} (dB - dM X)), never the elimination loop differentiated or transposed."""

    def lu(A, b):
        return lu_solve(A, b[:, None])[:, 0] if b.ndim == 1 else lu_solve(A, b)

    return jax.lax.custom_linear_solve(
        lambda X: M @ X, B, solve=lambda _, b: lu(M, b), transpose_solve=lambda _, b: lu(M.T, b)
    )


def tangent_basis(A):
    """Orthonormal basis Z (n, n - m) of null(A), A (m, n) of full row rank: Householder reflections
    P_k turn A^T into [R; 0], and Z is the trailing n - m columns of P_1 ... P_m."""
    m, n = A.shape
    V, Q = A.T, jnp.eye(n)
    for k in range(m):
        x = V[k:, k]
        alpha = -jnp.where(x[0] >= 0, 1.0, -1.0) * jnp.linalg.norm(x)
        v = jnp.zeros(n).at[k:].set(x.at[0].add(-alpha))
        v = v / jnp.linalg.norm(v)
        V = V - 2.0 * jnp.outer(v, v @ V)
        Q = Q - 2.0 * jnp.outer(Q @ v, v)
    return Q[:, m:]


def reduced_hessian(H, A):
    """Z^T H Z with Z = :func:`tangent_basis` of A (A m x n, full row rank), the reduced Hessian of the
    stability test (general form of Sec. 4.8, Eqs. 45-47)."""
    Z = tangent_basis(A)
    return Z.T @ H @ Z


def _sqrt0(x):
    """sqrt(x) for x >= 0 with a finite derivative at 0 (where it is taken as 0)."""
    return jnp.where(x > 0, jnp.sqrt(jnp.where(x > 0, x, 1.0)), 0.0)


def jacobi_eigh(S, vectors: bool = False, sweeps: int = 8):
    """Eigenvalues (ascending) of the symmetric S by cyclic Jacobi rotations (Numerical Recipes'
    update formulas), ``sweeps`` rolled sweeps over every pair; convergence is quadratic (a 6 x 6
    reaches rounding level in 5 or 6). With ``vectors``, also the orthonormal eigenvectors (columns,
    in the same order). Every entry is held as a separate scalar, so that under vmap each rotation is
    elementwise arithmetic on batch vectors; and no LAPACK custom call enters a batched program (a
    syevd after the continuation loop wedged two-device CPU runs)."""
    n = S.shape[0]
    pairs = [(i, j) for i in range(n) for j in range(i, n)]
    cells = [(i, j) for i in range(n) for j in range(n)] if vectors else []

    def sweep(_, carry):
        a = dict(zip(pairs, carry[0], strict=True))
        v = dict(zip(cells, carry[1], strict=True))
        get = lambda i, j: a[(min(i, j), max(i, j))]  # noqa: E731
        for p in range(n):
            for q in range(p + 1, n):
                d, apq = a[(q, q)] - a[(p, p)], a[(p, q)]
                # t = tan of the angle that zeroes a_pq, the smaller root (|angle| <= pi/4)
                den = jnp.abs(d) + _sqrt0(d * d + 4.0 * apq * apq)
                t = jnp.where(den > 0, 2.0 * apq * jnp.where(d >= 0, 1.0, -1.0) / jnp.where(den > 0, den, 1.0), 0.0)
                c = 1.0 / jnp.sqrt(1.0 + t * t)
                s = t * c
                for k in range(n):
                    if k not in (p, q):
                        akp, akq = get(k, p), get(k, q)
                        a[(min(k, p), max(k, p))] = c * akp - s * akq
                        a[(min(k, q), max(k, q))] = s * akp + c * akq
                    if vectors:
                        vkp, vkq = v[(k, p)], v[(k, q)]
                        v[(k, p)], v[(k, q)] = c * vkp - s * vkq, s * vkp + c * vkq
                a[(p, p)], a[(q, q)], a[(p, q)] = a[(p, p)] - t * apq, a[(q, q)] + t * apq, jnp.zeros_like(apq)
        return jnp.stack([a[ij] for ij in pairs]), jnp.stack([v[ij] for ij in cells]) if vectors else carry[1]

    start = (jnp.stack([S[ij] for ij in pairs]), jnp.eye(n).reshape(-1) if vectors else jnp.zeros(0))
    flat, vflat = jax.lax.fori_loop(0, sweeps, sweep, start)
    w = jnp.stack([flat[pairs.index((i, i))] for i in range(n)])
    order = jnp.argsort(w)
    return (w[order], vflat.reshape(n, n)[:, order]) if vectors else w[order]


@jax.custom_jvp
def eigvalsh(S):
    """Eigenvalues (ascending) of the symmetric S (:func:`jacobi_eigh`), differentiated by first-order
    perturbation theory, d lambda_i = v_i^T dS v_i (differentiating through the rotations instead
    made reverse mode some 600 times slower)."""
    return jacobi_eigh(S)


@eigvalsh.defjvp
def _eigvalsh_jvp(primals, tangents):
    w, V = jacobi_eigh(primals[0], vectors=True)
    return w, jnp.einsum("ji,jk,ki->i", V, tangents[0], V)


def positive_definite(S):
    """Whether the symmetric S is positive definite: every pivot of its symmetric elimination (an
    unpivoted LDL^T) is positive (Sylvester's criterion). Only the sign is computed, no eigenvalue."""
    ok = jnp.asarray(True)
    for k in range(S.shape[0]):
        d = S[k, k]
        ok = ok & (d > 0)
        S = S.at[k + 1 :, k + 1 :].add(-jnp.outer(S[k + 1 :, k], S[k, k + 1 :]) / d)
    return ok


# --- the KKT system -------------------------------------------------------------------------------


def lagrangian(model: Model, q, lam, u, params, loads):
    """eta = U - sum f_i^T c_i + lambda^T phi (Eq. 13)."""
    return model.energy(q, u, params, loads) + jnp.dot(lam, model.constraints(q, u, params))


def _split(model: Model, z, theta, inverse: bool):
    """(q, lam, u) from the unknowns z and the parameters theta = (u or x, params, loads)."""
    n, m = model.n_q, model.n_constraints
    u = z[n + m :] if inverse else theta[0]
    return z[:n], z[n : n + m], u


@partial(jax.jit, static_argnums=(0, 1))  # traced once per program, not at each of its call sites
def kkt_residual(model: Model, inverse: bool, z, theta):
    """F(z) = [d eta/dq ; phi] (Eq. 14), plus ``output - x`` (Eq. 16) for the inverse problem."""
    q, lam, u = _split(model, z, theta, inverse)
    _, params, loads = theta
    grad_q = jax.grad(lagrangian, argnums=1)(model, q, lam, u, params, loads)
    parts = [grad_q, model.constraints(q, u, params)]
    if inverse:
        parts.append(model.output(q, u, params) - theta[0])
    return jnp.concatenate(parts)


def reduced_hessian_min_eig(H, A):
    """Smallest eigenvalue of Z^T H Z, Z an orthonormal basis of null(A); H = d2 eta/dq2, A = d phi/dq.

    Positive means a strict local minimum of U on the constraint manifold: the general form of
    the paper's Sec. 4.8 test (Eqs. 45-47). Both blocks are read off the KKT matrix.
    """
    return eigvalsh(reduced_hessian(H, A))[0]


def actuator_force(model: Model, q, lam, u, params, loads):
    """d eta/du at the equilibrium (envelope theorem): the force each actuator pushes with."""
    return jax.grad(lagrangian, argnums=3)(model, q, lam, u, params, loads)


def multipliers(model: Model, q, u, params, loads):
    """Least-squares lambda for given q: argmin |dU/dq + (d phi/dq)^T lambda|."""
    g = jax.grad(model.energy)(q, u, params, loads)
    A = jax.jacfwd(model.constraints)(q, u, params)
    return lu_solve(A @ A.T, -(A @ g)[:, None])[:, 0]


def _check(model: Model, inverse: bool, criterion: str, z, theta, J):
    """Status of a converged point: stability (exact criterion: the reduced Hessian is positive
    definite) and the model's admissibility rule (for the 3-PUPS: cable tension lambda > 0, actuator
    compression d eta/du > 0). J is the KKT matrix at z."""
    n, m = model.n_q, model.n_constraints
    q, lam, u = _split(model, z, theta, inverse)
    _, params, loads = theta
    status = model.admissible(lam, actuator_force(model, q, lam, u, params, loads))
    if criterion == "exact":
        stable = positive_definite(reduced_hessian(J[:n, :n], J[n : n + m, :n]))
        status = jnp.where(stable, status, Status.UNSTABLE)
    return status


# --- continuation: one Newton iteration or one decision per trip ----------------------------------


def _lerp(a, b, t):
    return jax.tree.map(lambda x, y: x + t * (y - x), a, b)


def kkt_matrix(model: Model, inverse: bool, z, theta):
    """F(z; theta) and the KKT matrix J = dF/dz, from one forward Jacobian in q (and u for the inverse
    problem) at fixed parameters: since eta is linear in lambda and phi and the output do not depend
    on it, the lambda columns are [A^T; 0] with A = d phi/dq, read off the q columns."""
    n, m = model.n_q, model.n_constraints
    lam = z[n : n + m]

    def f(w):
        F = kkt_residual(model, inverse, jnp.concatenate([w[:n], lam, w[n:]]), theta)
        return F, F

    Jw, F = jax.jacfwd(f, has_aux=True)(jnp.concatenate([z[:n], z[n + m :]]))
    lam_cols = jnp.zeros((len(z), m)).at[:n].set(Jw[n : n + m, :n].T)
    return F, jnp.concatenate([Jw[:, :n], lam_cols, Jw[:, n:]], axis=1)


def linearise(model: Model, inverse: bool, z, theta0, theta1, t, with_t: bool = True):
    """F, dF/dz (the KKT matrix J, :func:`kkt_matrix`) and dF/dt at load factor t.

    dF/dt is a separate directional derivative (through parameters and loads, which the q tangents
    of J then need not carry). ``with_t=False`` skips it (None is returned in its place).
    """
    fun = partial(kkt_residual, model, inverse)
    F, J = kkt_matrix(model, inverse, z, _lerp(theta0, theta1, t))
    if not with_t:
        return F, J, None
    return F, J, jax.jvp(lambda t: fun(z, _lerp(theta0, theta1, t)), (t,), (jnp.ones_like(t),))[1]


class _Trip(NamedTuple):
    z: jax.Array  # current Newton iterate at load factor t_try
    z_acc: jax.Array  # last accepted equilibrium
    zdot_acc: jax.Array  # tangent dz/dt there
    z_pred: jax.Array  # predictor of the current increment
    t_acc: jax.Array
    t_try: jax.Array
    dt: jax.Array
    k: jax.Array  # Newton iterations in this increment
    trips: jax.Array
    iterations: jax.Array
    status: jax.Array
    done: jax.Array
    started: jax.Array  # whether the reference point (t = 0) has been accepted


class Reached(NamedTuple):
    """What :func:`continuation` returns: the last accepted equilibrium z at load factor t, why
    continuation stopped (``status``, CONVERGED when t = 1) and the Newton (and quasi-Newton)
    iterations it took."""

    z: jax.Array
    t: jax.Array
    status: jax.Array
    iterations: jax.Array


def first_increment(model: Model, inverse: bool, z0, theta0, theta1, opts: Options):
    """The corrector of the first increment, the whole load at once (for most points the only one):
    the tangent predictor from the reference z0, then Broyden iterations at t = 1 starting from the
    inverse of the reference's KKT matrix (one factorisation, then residuals only). Returns whether
    the reference is admissible, the iterate reached, the predictor, the tangent dz/dt at the
    reference, and the iteration count; :func:`continuation` tests or corrects the iterate."""
    fun = partial(kkt_residual, model, inverse)
    F0, J0, dF0 = linearise(model, inverse, z0, theta0, theta1, 0.0)
    ok = (jnp.max(jnp.abs(F0)) <= opts.tol) & (
        _check(model, inverse, opts.criterion, z0, theta0, J0) == Status.CONVERGED
    )
    sol = lu_solve(J0, jnp.concatenate([jnp.eye(len(z0)), -dF0[:, None]], axis=1))
    zdot = sol[:, -1]

    def broyden(c):
        z, F, H, k = c
        dz = -H @ F
        dz = dz * jnp.minimum(1.0, opts.max_step / jnp.max(jnp.abs(dz)))
        z = z + dz
        F_new = fun(z, theta1)
        # Broyden's ("good") update of the inverse Jacobian: H y = dz afterwards
        Hy = H @ (F_new - F)
        d = dz @ Hy
        H = H + jnp.where(d != 0.0, 1.0, 0.0) * jnp.outer(dz - Hy, dz @ H) / jnp.where(d != 0.0, d, 1.0)
        return z, F_new, H, k + 1

    def going(c):
        r = jnp.max(jnp.abs(c[1]))
        return (r > opts.tol) & (c[3] < opts.broyden_steps) & jnp.isfinite(r)

    z_pred = z0 + zdot
    z, _, _, k = jax.lax.while_loop(going, broyden, (z_pred, fun(z_pred, theta1), sol[:, :-1], 0))
    return ok, z, z_pred, zdot, k


def continuation(model: Model, inverse: bool, z0, theta0, theta1, opts: Options) -> Reached:
    """Follow the equilibrium from theta0 (where z0 is one) to theta1 along theta(t) = lerp, t in [0, 1].

    The first increment is the whole load, corrected by :func:`first_increment`; from there a flat
    state machine, one Newton iteration or one decision per trip (so a batch costs the largest total
    iteration count, not products of nested maxima): Newton corrects the iterate at t_try; once
    converged, the point is accepted if it is near its tangent predictor (no jump) and admissible
    (stable for the exact criterion, cables taut, actuators compressed), and the increment doubles;
    otherwise, or after ``increment_steps`` iterations, the increment halves, down to
    ``min_increment``. Returns the last accepted equilibrium, its load factor, and why it stopped
    when ``t < 1``.
    """
    n = model.n_q

    def body(s: _Trip) -> _Trip:
        F, J, dFdt = linearise(model, inverse, s.z, theta0, theta1, s.t_try)
        sol = lu_solve(J, -jnp.stack([F, dFdt], axis=1))
        dz, zdot = sol[:, 0], sol[:, 1]
        r = jnp.max(jnp.abs(F))
        conv = r <= opts.tol
        check = _check(model, inverse, opts.criterion, s.z, _lerp(theta0, theta1, s.t_try), J)
        jump = s.started & (jnp.max(jnp.abs(s.z[:n] - s.z_pred[:n])) > opts.max_correction)
        reason = jnp.where(jump, Status.JUMP, check)
        accept = conv & (reason == Status.CONVERGED)
        fail = (conv & ~accept) | (~conv & ((s.k >= opts.increment_steps) | ~jnp.isfinite(r)))
        fail_reason = jnp.where(conv, reason, jnp.where(s.started, Status.FOLD, Status.MAX_STEPS))

        t_acc = jnp.where(accept, s.t_try, s.t_acc)
        # the Newton step at a converged point is free and small: take it (quadratic polish)
        polish = jnp.where(jnp.max(jnp.abs(dz)) < 1e-8, dz, 0.0)
        z_acc = jnp.where(accept, s.z + polish, s.z_acc)
        zdot_acc = jnp.where(accept, zdot, s.zdot_acc)
        finished = accept & (s.t_try >= 1.0)
        dt = jnp.where(accept, jnp.where(s.started, 2.0 * s.dt, s.dt), jnp.where(fail, 0.5 * s.dt, s.dt))
        dt = jnp.minimum(dt, 1.0 - t_acc)
        gave_up = fail & (~s.started | (0.5 * s.dt < opts.min_increment))
        new_increment = accept | fail
        t_try = jnp.where(dt >= 1.0 - t_acc, 1.0, t_acc + dt)
        z_pred = z_acc + (t_try - t_acc) * zdot_acc
        step = dz * jnp.minimum(1.0, opts.max_step / jnp.max(jnp.abs(dz)))
        return _Trip(
            z=jnp.where(new_increment, z_pred, s.z + step),
            z_acc=z_acc,
            zdot_acc=zdot_acc,
            z_pred=jnp.where(new_increment, z_pred, s.z_pred),
            t_acc=t_acc,
            t_try=jnp.where(new_increment, t_try, s.t_try),
            dt=dt,
            k=jnp.where(new_increment, 0, s.k + 1),
            trips=s.trips + 1,
            iterations=s.iterations + jnp.where(new_increment, 0, 1),
            status=jnp.where(gave_up, fail_reason, jnp.where(finished, Status.CONVERGED, s.status)),
            done=gave_up | finished,
            started=s.started | accept,
        )

    # where the reference is admissible, the machine starts at the corrected first increment (t = 1);
    # elsewhere at the reference (t = 0), whose first trip reports why it cannot be accepted
    ok, z1, z_pred, zdot, k = first_increment(model, inverse, z0, theta0, theta1, opts)
    zero = jnp.zeros(())
    init = _Trip(
        z=jnp.where(ok, z1, z0),
        z_acc=z0,
        zdot_acc=jnp.where(ok, zdot, 0.0),
        z_pred=jnp.where(ok, z_pred, z0),
        t_acc=zero,
        t_try=jnp.where(ok, 1.0, zero),
        dt=jnp.ones(()),
        k=0,
        trips=0,
        iterations=jnp.where(ok, k, 0),
        status=jnp.asarray(Status.MAX_STEPS, jnp.int32),
        done=False,
        started=ok,
    )
    s = jax.lax.while_loop(lambda s: ~s.done & (s.trips < opts.max_trips), body, init)
    status = jnp.where(s.done, s.status, Status.MAX_TRIPS)  # stopped by the trip cap, not by a decision
    return Reached(z=s.z_acc, t=s.t_acc, status=status, iterations=s.iterations)


# --- implicit differentiation ---------------------------------------------------------------------


@partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def implicit(model: Model, inverse: bool, z, theta):
    """Return the root z of the KKT residual F(., theta) (Eq. 14; Eq. 16 too for the inverse problem)
    with derivatives from the implicit function theorem: dz = -J^{-1} (dF/dtheta) dtheta, J = dF/dz
    the KKT matrix (:func:`kkt_matrix`).

    ``z`` must already be a root; its own tangent is ignored. Forward and reverse mode both work
    (:func:`linear_solve` is transposable), and so do higher orders, since the rule re-enters itself.
    No LAPACK call: the rule stays batchable and shardable.
    """
    return z


@implicit.defjvp
def _implicit_jvp(model, inverse, primals, tangents):
    z, theta = primals
    z = implicit(model, inverse, z, theta)
    _, J = kkt_matrix(model, inverse, z, theta)
    _, rhs = jax.jvp(partial(kkt_residual, model, inverse, z), (theta,), (tangents[1],))
    return z, -linear_solve(J, rhs)


# --- direct and inverse problems for one point ----------------------------------------------------


def detached_unless(ok, tree):
    """``tree`` where ``ok``, else the same values through ``stop_gradient``, selected by jnp.where (not
    by a product with NaN): whatever a failed point then computes, NaN included, carries no derivative
    to the inputs, so a gradient of a reduction over a batch stays finite."""
    return jax.tree.map(lambda a: jnp.where(ok, a, jax.lax.stop_gradient(a)), tree)


def _finite(tree):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree.leaves(tree)]))


def _equilibrium(model: Model, inverse: bool, z0, start, theta, opts: Options, a0=None) -> Equilibrium:
    """Continuation from the reference equilibrium z0 to theta = (inputs or output, params, loads):
    from the reference parameters and loads at the same inputs, or, with ``a0``, at the inputs (or
    output) a0, along one straight path in all of them. ``start`` is CONVERGED where z0 exists, else
    the status to report (OUTSIDE_WORKSPACE)."""
    ok = start == Status.CONVERGED
    stop = jax.lax.stop_gradient
    finite = _finite(theta)
    ref = model.reference(theta[1], theta[2])
    z0 = jnp.where(ok & finite, z0, jnp.nan)
    a0 = theta[0] if a0 is None else a0
    reached = continuation(model, inverse, stop(z0), stop((a0, *ref)), stop(theta), opts)
    t, status, it = reached.t, reached.status, reached.iterations
    status = jnp.where(ok, status, start)
    status = jnp.where(finite, status, Status.INVALID_INPUT)
    found = ok & finite & jnp.all(jnp.isfinite(reached.z))
    status = jnp.where(found | ~finite | ~ok, status, Status.NONFINITE)
    # where no equilibrium was found, the inputs are detached and every field is NaN (by jnp.where)
    theta = detached_unless(found, theta)
    _, params, loads = theta
    theta0 = (stop(a0), *model.reference(params, loads))
    # the last equilibrium reached lies at load factor t (1 when converged): describe and differentiate it there
    theta_t = _lerp(theta0, theta, stop(t))
    z = implicit(model, inverse, stop(reached.z), theta_t)
    q, lam, u = _split(model, z, theta_t, inverse)
    _, params_t, loads_t = theta_t
    F, J = kkt_matrix(model, inverse, z, theta_t)
    n, m = model.n_q, model.n_constraints
    eig = reduced_hessian_min_eig(J[:n, :n], J[n : n + m, :n])
    # one stability test for the status and for ``stable``: the smallest eigenvalue at the point returned
    # (a saddle that the paper's criterion accepted, or a rounding-level disagreement with the pivots)
    not_min = (status == Status.CONVERGED) & ~(eig > 0)
    status = jnp.where(not_min, Status.SADDLE if opts.criterion == "paper" else Status.UNSTABLE, status)
    force = actuator_force(model, q, lam, u, params_t, loads_t)
    info = model.describe(q, lam, u, params_t)
    keep = partial(jax.tree.map, lambda a: jnp.where(found, a, jnp.nan))
    return Equilibrium(
        x=keep(model.output(q, u, params_t)),
        q=keep(q),
        lam=keep(lam),
        rho=keep(u),
        nodes=keep(info["nodes"]),
        cable_tension=keep(info["cable_tension"]),
        actuator_force=keep(force),
        spring_length=keep(info["spring_length"]),
        residual=keep(jnp.max(jnp.abs(F))),
        iterations=it,
        min_reduced_hessian_eig=keep(eig),
        stable=found & (t >= 1.0) & (eig > 0),  # stable under the full loads, not a point short of them
        status=status.astype(jnp.int32),
        load_factor=keep(t),
    )


def solve_direct(model: Model, u, params, loads, opts: Options = Options(), u_start=None) -> Equilibrium:
    """Direct static problem (Sec. 3.1) at one input u: minimise eta over q subject to phi = 0.

    Starts from the model's exact reference equilibrium at u and ramps gravity and loads, or, with
    ``u_start``, from the reference equilibrium at u_start along the straight path of the actuators
    (the paper's actuator-path continuation) and of the loads together; ``load_factor`` is then the
    fraction of that path reached (``rho`` the inputs reached).
    """
    p0, l0 = model.reference(params, loads)
    u0 = u if u_start is None else u_start
    q0, ok = model.warm_start(u0, params)
    z0 = jnp.concatenate([q0, multipliers(model, q0, u0, p0, l0)])
    start = jnp.where(ok, Status.CONVERGED, Status.OUTSIDE_WORKSPACE)
    return _equilibrium(model, False, z0, start, (u, params, loads), opts, u_start)


def solve_inverse(model: Model, x, params, loads, opts: Options = Options(), x_start=None) -> Equilibrium:
    """Inverse static problem (Sec. 3.2) at one pose x: Eq. 14 with the output constraint Eq. 16,
    unknowns (q, lambda, u), warm-started by the model's inverse (a closed form for the 3-PUPS), or,
    with ``x_start``, by following the reference equilibrium whose output is x_start along the
    straight path of the output (and of the loads) to x (for models without a closed-form inverse)."""
    x0 = x if x_start is None else x_start
    u0, ok_u = model.inverse_warm_start(x0, params)
    q0, ok_q = model.warm_start(u0, params)
    p0, l0 = model.reference(params, loads)
    lam0 = multipliers(model, q0, u0, p0, l0)
    z0 = jnp.concatenate([q0, lam0, u0])
    start = jnp.where(ok_u & ok_q, Status.CONVERGED, Status.OUTSIDE_WORKSPACE)
    return _equilibrium(model, True, z0, start, (x, params, loads), opts, x_start)
