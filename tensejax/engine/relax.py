"""A stable equilibrium from a drawing: the globalised solve for models without a closed form.

Two phases, both inside one ``jit``/``vmap``-able program with a status per point:

1. Augmented Lagrangian minimisation of the energy (Nocedal & Wright, Alg. 17.4),
   ``L_A(q) = U(q) + lambda^T phi(q) + mu/2 |phi(q)|^2``, each subproblem by Levenberg-Marquardt steps
   ``(H + tau I) dq = -grad L_A`` accepted only when they lower L_A (tau shrinks after a success and
   grows after a failure, so far from a minimum the steps are short gradient steps and near one
   they are Newton steps). Between subproblems ``lambda += mu phi``, and mu grows tenfold when
   the constraint violation did not fall fourfold (unless it is within the hand-over tolerance).
   Descent on L_A is what makes it global: it goes to
   a local minimum of the energy on the constraint manifold, not to a saddle.
2. Newton on the KKT system (Eq. 14) from the positions phase 1 reached and their least-squares
   multipliers, to the engine's tolerance; the equilibrium is then checked as every other (reduced
   Hessian, cable and bar signs).

Scales (for the tolerances): ``ell`` the mean member length, ``k`` the mean spring stiffness.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .continuation import Options, exact_criterion
from .kkt import kkt_residual, linearise, multipliers, point_status, reduced_pivots
from .linalg import lu_solve
from .model import Model
from .solution import Status


class Relaxed(NamedTuple):
    """The equilibrium reached from a drawing: ``z = (q, lambda)``, its status, the KKT residual and
    the iterations of each phase."""

    z: jax.Array
    status: jax.Array
    residual: jax.Array
    iterations: jax.Array


class _State(NamedTuple):
    q: jax.Array
    lam: jax.Array
    mu: jax.Array
    tau: jax.Array
    violation: jax.Array  # |phi| at the last multiplier update
    k: jax.Array  # steps in the current subproblem
    trips: jax.Array
    done: jax.Array


def relax(
    model: Model,
    q0,
    u,
    params,
    loads,
    *,
    ell: float = 1.0,
    k: float = 1.0,
    opts: Options = Options(),
    max_trips: int = 600,
    sub_steps: int = 40,
    newton_steps: int = 20,
) -> Relaxed:
    """From q0 (the drawing) to a stable equilibrium of ``model`` at (u, params, loads)."""
    n, m = model.n_q, model.n_constraints

    def aug(q, lam, mu):
        phi = model.constraints(q, u, params)
        return model.energy(q, u, params, loads) + lam @ phi + 0.5 * mu * phi @ phi

    # hand-over to Newton, which converges quadratically from there: near the minimum a step can lower
    # L_A by less than float64 resolves, so tighter tolerances would be met by chance only
    grad_tol = 1e-7 * k * ell
    phi_tol = 1e-8 * ell**2

    def body(s: _State) -> _State:
        value, g = jax.value_and_grad(aug)(s.q, s.lam, s.mu)
        H = jax.hessian(aug)(s.q, s.lam, s.mu)
        phi = model.constraints(s.q, u, params)
        violation = jnp.max(jnp.abs(phi), initial=0.0)
        solved = (jnp.max(jnp.abs(g)) <= grad_tol) | (s.k >= sub_steps)
        # a subproblem solved: update the multipliers (and the penalty if the violation did not fall)
        lam = jnp.where(solved, s.lam + s.mu * phi, s.lam)
        mu = jnp.where(solved & (violation > 0.25 * s.violation) & (violation > phi_tol), 10.0 * s.mu, s.mu)
        finished = solved & (violation <= phi_tol) & (jnp.max(jnp.abs(g)) <= grad_tol)
        # otherwise a Levenberg-Marquardt step, kept if it lowers L_A
        dq = lu_solve(H + s.tau * jnp.eye(n), -g[:, None])[:, 0]
        trial = s.q + dq
        better = jnp.isfinite(aug(trial, s.lam, s.mu)) & (aug(trial, s.lam, s.mu) < value)
        step = ~solved & better
        return _State(
            q=jnp.where(step, trial, s.q),
            lam=lam,
            mu=mu,
            tau=jnp.where(solved, s.tau, jnp.where(better, s.tau / 3.0, 4.0 * s.tau)),
            violation=jnp.where(solved, violation, s.violation),
            k=jnp.where(solved, 0, s.k + 1),
            trips=s.trips + 1,
            done=finished | ~jnp.isfinite(value),
        )

    init = _State(
        q=jnp.asarray(q0, dtype=float),
        lam=jnp.zeros(m),
        mu=jnp.asarray(10.0 * k / ell**2),
        tau=jnp.asarray(1e-3 * k),
        violation=jnp.asarray(jnp.inf),
        k=jnp.asarray(0),
        trips=jnp.asarray(0),
        done=jnp.asarray(False),
    )
    s = jax.lax.while_loop(lambda s: ~s.done & (s.trips < max_trips), body, init)

    # phase 2: Newton on the KKT system (same residual and Jacobian as the engine's continuation)
    theta = (u, params, loads)

    def newton(c):
        z, i = c
        F, J, _ = linearise(model, False, z, theta, theta, 0.0, with_t=False)
        dz = lu_solve(J, -F[:, None])[:, 0]
        return z + dz * jnp.minimum(1.0, opts.max_step / jnp.max(jnp.abs(dz))), i + 1

    def going(c):
        r = jnp.max(jnp.abs(kkt_residual(model, False, c[0], theta)))
        return (r > opts.tol) & (c[1] < newton_steps) & jnp.isfinite(r)

    # the multipliers of the augmented Lagrangian can be far off where the penalty grew large: start
    # Newton from the least-squares multipliers at the positions reached instead
    lam = multipliers(model, s.q, u, params, loads)
    z, it = jax.lax.while_loop(going, newton, (jnp.concatenate([s.q, lam]), 0))
    F, J, _ = linearise(model, False, z, theta, theta, 0.0, with_t=False)
    residual = jnp.max(jnp.abs(F))
    status = point_status(model, False, exact_criterion(opts.criterion), z, theta, reduced_pivots(model, J))
    status = jnp.where(residual <= opts.tol, status, Status.MAX_STEPS)
    status = jnp.where(jnp.all(jnp.isfinite(z)), status, Status.NONFINITE)
    return Relaxed(z=z, status=status.astype(jnp.int32), residual=residual, iterations=s.trips + it)
