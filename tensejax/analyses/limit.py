"""The allowable load as a smooth function of the parameters: where the allowable force set of
:mod:`tensejax.loads` ends at a smooth limit (a cable slackening, an actuator going into tension, loss of
stability, a fold), the limiting magnitude is the root of the KKT system (Eq. 14) extended by that limit's
condition, and differentiable by the implicit function theorem.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ..engine.batch import jit
from ..engine.continuation import Options
from ..engine.kkt import actuator_force, kkt_residual, lagrangian
from ..engine.linalg import determinant, linear_solve, reduced_hessian, smallest_eigenvalue
from ..engine.solution import Status
from ..models.pups3 import MODEL, Loads, Params
from .loads import MAX_CORRECTION
from .statics import solve

#: limiting conditions whose crossing is a smooth scalar equation (a jump is a discontinuity)
SMOOTH_LIMITS = (Status.CABLE_SLACK, Status.ACTUATOR_IN_TENSION, Status.UNSTABLE, Status.FOLD)


def _limit_condition(reason: int, z, rho, params, loads, index):
    """The scalar that crosses zero at the limit: the slackening cable's multiplier, the actuator force
    going into tension, the smallest reduced-Hessian eigenvalue (loss of stability) or, at a fold, the
    determinant of the reduced Hessian (the KKT matrix turns singular there)."""
    q, lam = z[:9], z[9:]
    if reason == Status.CABLE_SLACK:
        return lam[index]
    if reason == Status.ACTUATOR_IN_TENSION:
        return actuator_force(MODEL, q, lam, rho, params, loads)[index]
    H = jax.hessian(lagrangian, argnums=1)(MODEL, q, lam, rho, params, loads)
    S = reduced_hessian(H, jax.jacfwd(MODEL.constraints)(q, rho, params))
    return smallest_eigenvalue(S) if reason == Status.UNSTABLE else determinant(S)


def limit_load(
    rho, params: Params, d, *, reason: int, guess: float, criterion: str = "exact", steps: int = 12
) -> jax.Array:
    """The limit ||f_T||/K in the unit direction ``d`` at actuator lengths ``rho``, as the root of the
    extended system [F(z; f K d) = 0 (Eq. 14); g(z; f) = 0] in (z, f), g the condition of ``reason``
    (one of ``SMOOTH_LIMITS``: what :func:`tensejax.loads.allowable_forces` reported there). Newton (``steps``
    iterations) from the equilibrium at ``guess`` (the bracketed magnitude, reached by load continuation
    under ``criterion``), wrapped in
    ``jax.lax.custom_root``: differentiable in rho, every Params leaf and d, forward and reverse, by the
    implicit function theorem. Where the limit is a jump the magnitude is not a smooth function of the
    parameters, and this function refuses it (ValueError). The Newton iteration (:func:`_root`) compiles once
    per ``reason`` and ``steps``; later calls reuse it."""
    if int(reason) not in [int(r) for r in SMOOTH_LIMITS]:
        raise ValueError(f"the limit {Status(int(reason)).name.lower()} is not a smooth root: not differentiable")
    reason = int(reason)
    rho, d = jnp.asarray(rho, dtype=float), jnp.asarray(d, dtype=float)
    params = Params(*(jnp.asarray(v, dtype=float) for v in params))
    stop = jax.lax.stop_gradient
    opts = Options(criterion=criterion, max_correction=MAX_CORRECTION)
    # the engine's solve, its equilibrium a constant to the root finding below
    e = solve(stop(rho), stop(params), tripod=guess * stop(params).K * stop(d), options=opts)
    index = jnp.argmin(e.lam if reason == Status.CABLE_SLACK else e.actuator_force)
    return _root(reason, steps, stop(jnp.concatenate([e.q, e.lam, jnp.reshape(guess, (1,))])), index, rho, params, d)


def _loads(f, params, d):
    return Loads(jnp.zeros((3, 3)), f * params.K * d)


@partial(jax.jit, static_argnums=0)  # traced once, its derivatives reused at each of _root's call sites
def _residual(reason: int, w, index, rho, params, d):
    """The extended system of :func:`limit_load` at w = (z, f): [F(z; f K d) (Eq. 14); the limit's condition]."""
    z, loads = w[:12], _loads(w[12], params, d)
    F = kkt_residual(MODEL, False, z, (rho, params, loads))
    return jnp.append(F, _limit_condition(reason, z, rho, params, loads, index))


@partial(jit, static_argnums=(0, 1))  # one program per reason and step count, reused by every later call
def _root(reason: int, steps: int, w0, index, rho, params, d):
    """The root (z, f) of the extended system of :func:`limit_load` by ``steps`` Newton iterations from
    w0, in ``jax.lax.custom_root`` (derivatives in rho, params and d by the implicit function theorem);
    returns f."""

    def newton(fun, w):
        step = lambda _, w: w - linear_solve(jax.jacfwd(fun)(w), fun(w))  # noqa: E731
        return jax.lax.fori_loop(0, steps, step, w)

    def tangent_solve(g, y):
        return linear_solve(jax.jacfwd(g)(y), y)

    return jax.lax.custom_root(lambda w: _residual(reason, w, index, rho, params, d), w0, newton, tangent_solve)[12]
