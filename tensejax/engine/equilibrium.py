"""The equilibrium of one point: continuation from the model's reference equilibrium
(:mod:`tensejax.engine.continuation`), then the equilibrium reached described and made differentiable by the
implicit function theorem.

Model-agnostic: it sees a :class:`~tensejax.engine.model.Model` only. Unknowns ``z = (q, lambda)`` for the
direct problem (Sec. 3.1) and ``z = (q, lambda, u)`` for the inverse problem (Sec. 3.2, Eq. 16).
Everything runs inside ``jit``/``vmap``: no exceptions, a :class:`Status` per point.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from .continuation import Options, continuation, exact_criterion
from .kkt import actuator_force, kkt_matrix, kkt_residual, lerp, multipliers, reduced_hessian_min_eig, split_unknowns
from .linalg import linear_solve
from .model import Model
from .solution import Equilibrium, Status

# --- implicit differentiation ---------------------------------------------------------------------


@partial(jax.custom_jvp, nondiff_argnums=(1,))
def implicit(model: Model, inverse: bool, z, theta):
    """Return the root z of the KKT residual F(., theta) (Eq. 14; Eq. 16 too for the inverse problem)
    with derivatives from the implicit function theorem: dz = -J^{-1} (dF/dtheta) dtheta, J = dF/dz
    the KKT matrix (:func:`kkt_matrix`).

    ``z`` must already be a root; its own tangent is ignored. Forward and reverse mode both work
    (:func:`linear_solve` is transposable), and so do higher orders, since the rule re-enters itself.
    No LAPACK call: the rule stays batchable and shardable. The model's data (a structure's arrays) carries
    no derivative.
    """
    return z


@implicit.defjvp
def _implicit_jvp(inverse, primals, tangents):
    model, z, theta = primals
    z = implicit(model, inverse, z, theta)
    _, J = kkt_matrix(model, inverse, z, theta)
    _, rhs = jax.jvp(partial(kkt_residual, model, inverse, z), (theta,), (tangents[2],))
    return z, -linear_solve(J, rhs)


# --- direct and inverse problems for one point ----------------------------------------------------


def detached_unless(ok, tree):
    """``tree`` where ``ok``, else the same values through ``stop_gradient``, selected by jnp.where (not
    by a product with NaN): whatever a failed point then computes, NaN included, carries no derivative
    to the inputs, so a gradient of a reduction over a batch stays finite."""
    return jax.tree.map(lambda a: jnp.where(ok, a, jax.lax.stop_gradient(a)), tree)


def _finite(tree):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree.leaves(tree)]))


def _equilibrium(
    model: Model, inverse: bool, z0, start, theta, opts: Options, a0=None, loaded: bool = False
) -> Equilibrium:
    """Continuation from the reference equilibrium z0 to theta = (inputs or output, params, loads):
    from the reference parameters and loads at the same inputs, or, with ``a0``, at the inputs (or
    output) a0, along one straight path in all of them; with ``loaded``, z0 is an equilibrium under theta's
    own parameters and loads at a0, and the path is that of the inputs alone. ``start`` is CONVERGED where z0
    exists, else the status to report (OUTSIDE_WORKSPACE)."""
    reference = (lambda params, loads: (params, loads)) if loaded else model.reference
    ok = start == Status.CONVERGED
    stop = jax.lax.stop_gradient
    finite = _finite(theta)
    ref = reference(theta[1], theta[2])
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
    theta0 = (stop(a0), *reference(params, loads))
    # the last equilibrium reached lies at load factor t (1 when converged): describe and differentiate it there
    theta_t = lerp(theta0, theta, stop(t))
    z = implicit(model, inverse, stop(reached.z), theta_t)
    q, lam, u = split_unknowns(model, z, theta_t, inverse)
    _, params_t, loads_t = theta_t
    F, J = kkt_matrix(model, inverse, z, theta_t)
    n, m = model.n_q, model.n_constraints
    eig = reduced_hessian_min_eig(J[:n, :n], J[n : n + m, :n], model.padded())
    # one stability test for the status and for ``stable``: the smallest eigenvalue at the point returned
    # (a saddle that the paper's criterion accepted, or a rounding-level disagreement with the pivots)
    not_min = (status == Status.CONVERGED) & ~(eig > 0)
    status = jnp.where(not_min, jnp.where(exact_criterion(opts.criterion), Status.UNSTABLE, Status.SADDLE), status)
    force = actuator_force(model, q, lam, u, params_t, loads_t)
    info = model.describe(q, lam, u, params_t, force)
    keep = partial(jax.tree.map, lambda a: jnp.where(found, a, jnp.nan))
    return Equilibrium(
        x=keep(model.output(q, u, params_t)),
        q=keep(q),
        lam=keep(lam),
        rho=keep(u),
        nodes=keep(info.nodes),
        cable_tension=keep(info.cable_tension),
        actuator_force=keep(force),
        spring_length=keep(info.spring_length),
        member_length=keep(info.member_length),
        member_force=keep(info.member_force),
        residual=keep(jnp.max(jnp.abs(F))),
        iterations=it,
        min_reduced_hessian_eig=keep(eig),
        stable=found & (t >= 1.0) & (eig > 0),  # stable under the full loads, not a point short of them
        status=status.astype(jnp.int32),
        load_factor=keep(t),
    )


def solve_direct(
    model: Model, u, params, loads, opts: Options = Options(), u_start=None, q_start=None, lam_start=None
) -> Equilibrium:
    """Direct static problem (Sec. 3.1) at one input u: minimise eta over q subject to phi = 0.

    Starts from the model's exact reference equilibrium at u and ramps gravity and loads, or, with
    ``u_start``, from the reference equilibrium at u_start along the straight path of the actuators
    (the paper's actuator-path continuation) and of the loads together; ``load_factor`` is then the
    fraction of that path reached (``rho`` the inputs reached). ``q_start``, with ``u_start``, is that
    equilibrium itself (one of the reference problem at u_start) in place of the model's warm start. With
    ``lam_start`` too, (q_start, lam_start) is an equilibrium at u_start under ``params`` and ``loads``
    themselves (tracking: the previous point of a path), and only the inputs move along the path.
    """
    if lam_start is not None:
        z0 = jnp.concatenate([q_start, lam_start])
        start = jnp.where(jnp.all(jnp.isfinite(z0)), Status.CONVERGED, Status.INVALID_INPUT)
        return _equilibrium(model, False, z0, start, (u, params, loads), opts, u_start, loaded=True)
    p0, l0 = model.reference(params, loads)
    u0 = u if u_start is None else u_start
    q0, ok = model.warm_start(u0, params) if q_start is None else (q_start, jnp.all(jnp.isfinite(q_start)))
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
