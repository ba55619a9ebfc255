"""Load continuation (Sec. 3.3): from a reference equilibrium to the requested inputs and loads, a
Broyden corrector for the whole load at once, then damped Newton with adaptive increments.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .batch import Point, map_points, traced
from .kkt import fold_margin, kkt_residual, lerp, linearise, point_status, reduced_pivots
from .linalg import lu_solve
from .model import Model
from .solution import Status


class Options(NamedTuple):
    """Solver options. The front ends (:func:`tensejax.solve`, :func:`tensejax.inverse`, the structures')
    pass them to the compiled solver as data (:func:`option_values`), so that solves with another
    criterion, tolerance, increment or cap reuse one program.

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
    first_pass_trips: a batch runs first with its trips capped at this many, then again, in chunks of
        their own, for the points that reached the cap (:func:`map_solves`): a chunk runs as long as its
        slowest lane, so the few that fold no longer hold up the rest. The results are those of one pass;
        0 runs one pass (a search that takes every point to its limit, where most points would run twice),
        and so does a batch that fits one chunk.
    """

    tol: float = 1e-10
    increment_steps: int = 8
    max_step: float = 0.5
    min_increment: float = 1e-4
    max_correction: float = 0.05
    max_trips: int = 400
    broyden_steps: int = 16
    criterion: str = "exact"
    first_pass_trips: int = 32


NUMERIC_OPTIONS = tuple(f for f in Options._fields if f not in ("criterion", "first_pass_trips"))
"""The fields each point's program reads, as data (:func:`option_values`)."""


def option_values(opts: Options, shape: tuple[int, ...] = ()) -> np.ndarray:
    """``opts`` as one float array, broadcast to ``shape + (8,)`` (one row per point of a batch, data to
    the compiled solver): the fields of :data:`NUMERIC_OPTIONS`, then 1 for the exact criterion, 0 for
    the paper's."""
    values = np.array([getattr(opts, f) for f in NUMERIC_OPTIONS] + [opts.criterion == "exact"], dtype=float)
    return np.broadcast_to(values, tuple(shape) + values.shape)


def from_values(values) -> Options:
    """The :class:`Options` of one point inside a program, from :func:`option_values`: every field of
    :data:`NUMERIC_OPTIONS` traced, ``criterion`` as its flag (:func:`exact_criterion` reads either form)."""
    return Options(**{f: values[i] for i, f in enumerate(NUMERIC_OPTIONS)}, criterion=values[len(NUMERIC_OPTIONS)])


def map_solves(
    point: Point, args: tuple, shape: tuple[int, ...], chunk: int, opts: Options, status_of, devices=None, shared=()
):
    """:func:`~tensejax.engine.batch.map_points` of a solver's per-point function ``point(*shared, *args,
    values)`` (values: :func:`option_values` of ``opts``) in two passes: every point with its trips capped at
    ``opts.first_pass_trips``, then the points whose status (``status_of(output)``) is MAX_TRIPS again with
    ``opts.max_trips``, gathered into chunks of their own, and their outputs put back in place. Each lane of
    a chunk computes its own point alone, and a cap only ends a lane's loop sooner, so the outputs are those
    of a single pass. One pass where the cap does not apply (0, or not below ``max_trips``), for an empty
    batch, for a batch of one chunk (on every device: a second pass would run a whole chunk again for the
    points it takes, so it cannot end sooner) and under a transformation (the statuses are only known when
    the program runs). ``devices`` and ``shared``: as for :func:`~tensejax.engine.batch.map_points` (default:
    every device, nothing shared).

    Under a transformation (jit, grad, vmap of the caller's code) the continuation is traced into the caller's
    program: no program is ever executed from inside a running one (a host callback into the engine's own
    chunks, tried before, waited forever for the devices that the calling program held, on several devices)."""
    values, n, cap = option_values(opts, shape), math.prod(shape), int(opts.first_pass_trips)
    if traced((args, shared)) or not 0 < cap < opts.max_trips or not n or n <= chunk * len(devices or jax.devices()):
        return map_points(point, (*args, values), shape, chunk, devices, shared)
    capped = option_values(opts._replace(max_trips=cap), shape)
    out = map_points(point, (*args, capped), shape, chunk, devices, shared)
    again = np.flatnonzero(np.asarray(status_of(out)).reshape(n) == Status.MAX_TRIPS)
    if not again.size:
        return out
    points = lambda a: a.reshape((n,) + a.shape[len(shape) :])  # noqa: E731  (the batch as one axis)
    subset = jax.tree.map(lambda a: points(np.asarray(a))[again], (*args, values))
    rest = map_points(point, subset, again.shape, chunk, devices, shared)

    def put(a, b):
        a = np.array(a)
        points(a)[again] = np.asarray(b)
        return jax.device_put(a)

    return jax.tree.map(put, out, rest)


def exact_criterion(criterion) -> bool | jax.Array:
    """Whether loss of stability stops continuation: the criterion's name (``"exact"`` or ``"paper"``)
    or, inside a program (:func:`from_values`), its flag."""
    return criterion == "exact" if isinstance(criterion, str) else criterion > 0.5


class _Trip(NamedTuple):
    z: jax.Array  # current Newton iterate at load factor t_try
    z_acc: jax.Array  # last accepted equilibrium
    zdot_acc: jax.Array  # tangent dz/dt there
    z_pred: jax.Array  # predictor of the current increment
    t_acc: jax.Array
    t_try: jax.Array
    dt: jax.Array
    k: jax.Array  # Newton iterations in this increment
    r: jax.Array  # the residual norm of the previous iterate in this increment (inf at its start)
    trips: jax.Array
    iterations: jax.Array
    status: jax.Array
    done: jax.Array
    started: jax.Array  # whether the reference point (t = 0) has been accepted
    retry: jax.Array  # whether the current increment follows a failed one
    d_acc: jax.Array  # fold margin (kkt.fold_margin) at the last accepted equilibrium (NaN: unknown)
    t_prev: jax.Array  # load factor of the accepted equilibrium before it
    d_prev: jax.Array  # and its fold margin


class Reached(NamedTuple):
    """What :func:`continuation` returns: the last accepted equilibrium z at load factor t, why
    continuation stopped (``status``, CONVERGED when t = 1) and the Newton (and quasi-Newton)
    iterations it took."""

    z: jax.Array
    t: jax.Array
    status: jax.Array
    iterations: jax.Array


#: fraction of the predicted distance to a fold that an increment covers (:func:`fold_approach`)
FOLD_APPROACH = 0.9


def fold_approach(t_prev, d_prev, t_acc, d_acc, min_increment):
    """The largest increment from t_acc that the fold margins (:func:`~tensejax.engine.kkt.fold_margin`) d_prev at
    t_prev and d_acc at t_acc allow: where the margin falls (d_prev > d_acc > 0), its straight line through
    both reaches zero at t* = t_acc + (t_acc - t_prev) d_acc / (d_prev - d_acc), the fold predicted, and the
    increment is the largest power of two not above FOLD_APPROACH (t* - t_acc), at least the one in
    (min_increment, 2 min_increment]; elsewhere no bound (inf). Near a fold the increments close in on it
    without the failed trials beyond it that halving takes. Powers of two, like the halved and doubled
    increments, keep every load factor tried exact, so a point's continuation is the same bit for bit in
    any program that computes it."""
    falls = (t_prev < t_acc) & (d_prev > d_acc) & (d_acc > 0)
    step = FOLD_APPROACH * (t_acc - t_prev) * d_acc / jnp.where(falls, d_prev - d_acc, 1.0)
    step = jnp.maximum(_power_of_two_below(jnp.where(falls, step, 1.0)), _power_of_two_below(2.0 * min_increment))
    return jnp.where(falls, step, jnp.inf)


def _power_of_two_below(x):
    """2^(e - 1) for x = m 2^e, m in [0.5, 1) (x > 0): the largest power of two not above x, exactly."""
    _, e = jnp.frexp(x)
    return jnp.ldexp(jnp.ones_like(x), e - 1)


def first_increment(model: Model, inverse: bool, z0, theta0, theta1, opts: Options):
    """The corrector of the first increment, the whole load at once (for most points the only one):
    the tangent predictor from the reference z0, then Broyden iterations at t = 1 starting from the
    inverse of the reference's KKT matrix (one factorisation, then residuals only). Returns whether
    the reference is admissible, the iterate reached, the predictor, the tangent dz/dt at the
    reference, and the iteration count; :func:`continuation` tests or corrects the iterate."""
    fun = partial(kkt_residual, model, inverse)
    F0, J0, dF0 = linearise(model, inverse, z0, theta0, theta1, 0.0)
    ok = (jnp.max(jnp.abs(F0)) <= opts.tol) & (
        point_status(model, inverse, exact_criterion(opts.criterion), z0, theta0, reduced_pivots(model, J0))
        == Status.CONVERGED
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
    (stable for the exact criterion, cables taut, actuators compressed), and the increment doubles (unless
    it follows a halving: then the next one is the same, so that the load factor that failed is tried
    again from nearer instead of passed, and a limit is bracketed in two trials per halving, not three);
    otherwise, after ``increment_steps`` iterations, or as soon as Newton's residual grows from the third
    iteration on (a monotonicity test: beyond a fold the iterates wander for all ``increment_steps``), the
    increment halves, down to ``min_increment``; an increment of at least 4 ``min_increment`` whose predictor
    is already inadmissible halves at once, before any Newton step (the decisions that end continuation are
    always taken at corrected points). Where the fold margin (:func:`~tensejax.engine.kkt.fold_margin`) falls from
    the last accepted equilibrium but one to the last, every new increment, grown or halved, is at most
    :data:`FOLD_APPROACH` of the distance to the fold its straight line predicts (:func:`fold_approach`).
    Returns the last accepted equilibrium, its load factor, and why it stopped when ``t < 1``.
    """
    n = model.n_q

    def body(s: _Trip) -> _Trip:
        F, J, dFdt = linearise(model, inverse, s.z, theta0, theta1, s.t_try)
        sol = lu_solve(J, -jnp.stack([F, dFdt], axis=1))
        dz, zdot = sol[:, 0], sol[:, 1]
        r = jnp.max(jnp.abs(F))
        conv = r <= opts.tol
        pivots = reduced_pivots(model, J)
        check = point_status(
            model, inverse, exact_criterion(opts.criterion), s.z, lerp(theta0, theta1, s.t_try), pivots
        )
        jump = s.started & (jnp.max(jnp.abs(s.z[:n] - s.z_pred[:n])) > opts.max_correction)
        reason = jnp.where(jump, Status.JUMP, check)
        accept = conv & (reason == Status.CONVERGED)
        # monotonicity test: from the third iteration of an increment on, a residual that grows means this
        # increment will not converge (a predictor that does is in Newton's quadratic regime by then)
        diverging = (s.k >= 3) & (r > s.r)
        # a predictor already inadmissible (J is at it) ends a coarse increment before Newton corrects it:
        # the increment halves; near the limit (dt < 4 min_increment) every decision is a corrected one
        coarse = s.started & (s.trips > 0) & (s.k == 0) & (s.dt >= 4.0 * opts.min_increment)
        hopeless = diverging | (coarse & (check != Status.CONVERGED))
        fail = (conv & ~accept) | (~conv & ((s.k >= opts.increment_steps) | ~jnp.isfinite(r) | hopeless))
        fail_reason = jnp.where(conv, reason, jnp.where(s.started, Status.FOLD, Status.MAX_STEPS))

        t_acc = jnp.where(accept, s.t_try, s.t_acc)
        t_prev = jnp.where(accept, s.t_acc, s.t_prev)
        d_prev = jnp.where(accept, s.d_acc, s.d_prev)
        d_acc = jnp.where(accept, fold_margin(pivots), s.d_acc)
        toward = fold_approach(t_prev, d_prev, t_acc, d_acc, opts.min_increment)
        # the Newton step at a converged point is free and small: take it (quadratic polish)
        polish = jnp.where(jnp.max(jnp.abs(dz)) < 1e-8, dz, 0.0)
        z_acc = jnp.where(accept, s.z + polish, s.z_acc)
        zdot_acc = jnp.where(accept, zdot, s.zdot_acc)
        finished = accept & (s.t_try >= 1.0)
        grown = jnp.where(s.started & ~s.retry, 2.0 * s.dt, s.dt)
        dt = jnp.where(accept, grown, jnp.where(fail, 0.5 * s.dt, s.dt))
        dt = jnp.where(accept | fail, jnp.minimum(dt, toward), dt)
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
            r=jnp.where(new_increment, jnp.inf, r),
            trips=s.trips + 1,
            iterations=s.iterations + jnp.where(new_increment, 0, 1),
            status=jnp.where(gave_up, fail_reason, jnp.where(finished, Status.CONVERGED, s.status)),
            done=gave_up | finished,
            started=s.started | accept,
            retry=jnp.where(new_increment, fail, s.retry),
            d_acc=d_acc,
            t_prev=t_prev,
            d_prev=d_prev,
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
        r=jnp.asarray(jnp.inf),
        trips=0,
        iterations=jnp.where(ok, k, 0),
        status=jnp.asarray(Status.MAX_STEPS, jnp.int32),
        done=False,
        started=ok,
        retry=False,
        d_acc=jnp.asarray(jnp.nan),
        t_prev=zero,
        d_prev=jnp.asarray(jnp.nan),
    )
    s = jax.lax.while_loop(lambda s: ~s.done & (s.trips < opts.max_trips), body, init)
    status = jnp.where(s.done, s.status, Status.MAX_TRIPS)  # stopped by the trip cap, not by a decision
    return Reached(z=s.z_acc, t=s.t_acc, status=status, iterations=s.iterations)
