"""The KKT system of an equilibrium (Eqs. 13-14, Eq. 16 for the inverse problem): the Lagrangian, its
residual F(z; theta), the KKT matrix J = dF/dz, and what is read off them at a point (multipliers,
actuator forces, stability and admissibility).

Unknowns ``z = (q, lambda)`` for the direct problem (Sec. 3.1) and ``z = (q, lambda, u)`` for the
inverse problem (Sec. 3.2); ``theta = (u or x, params, loads)``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from .linalg import lu_solve, reduced_hessian, smallest_eigenvalue, symmetric_pivots
from .model import Model
from .solution import Status


def lagrangian(model: Model, q, lam, u, params, loads):
    """eta = U - sum f_i^T c_i + lambda^T phi (Eq. 13)."""
    return model.energy(q, u, params, loads) + jnp.dot(lam, model.constraints(q, u, params))


def split_unknowns(model: Model, z, theta, inverse: bool):
    """(q, lam, u) from the unknowns z and the parameters theta = (u or x, params, loads)."""
    n, m = model.n_q, model.n_constraints
    u = z[n + m :] if inverse else theta[0]
    return z[:n], z[n : n + m], u


@partial(jax.jit, static_argnums=1)  # traced once per program, not at each of its call sites
def kkt_residual(model: Model, inverse: bool, z, theta):
    """F(z) = [d eta/dq ; phi] (Eq. 14), plus ``output - x`` (Eq. 16) for the inverse problem."""
    q, lam, u = split_unknowns(model, z, theta, inverse)
    _, params, loads = theta
    grad_q = jax.grad(lagrangian, argnums=1)(model, q, lam, u, params, loads)
    parts = [grad_q, model.constraints(q, u, params)]
    if inverse:
        parts.append(model.output(q, u, params) - theta[0])
    return jnp.concatenate(parts)


def reduced_hessian_min_eig(H, A, padded=None):
    """Smallest eigenvalue of Z^T H Z, Z an orthonormal basis of null(A); H = d2 eta/dq2, A = d phi/dq.

    Positive means a strict local minimum of U on the constraint manifold: the general form of
    the paper's Sec. 4.8 test (Eqs. 45-47). Both blocks are read off the KKT matrix. ``padded``
    (:meth:`~tensejax.engine.model.Model.padded`) marks coordinates that only pad a model to its size: each is
    decoupled, with curvature 1, and is given here a curvature above every eigenvalue of H (Gershgorin's
    bound), so that the eigenvalue is the model's own whatever the padding.
    """
    if padded is not None:
        H = H + jnp.diag(padded * jnp.max(jnp.sum(jnp.abs(H), axis=1)))
    return smallest_eigenvalue(reduced_hessian(H, A))


def actuator_force(model: Model, q, lam, u, params, loads):
    """d eta/du at the equilibrium (envelope theorem): the force each actuator pushes with."""
    return jax.grad(lagrangian, argnums=3)(model, q, lam, u, params, loads)


def multipliers(model: Model, q, u, params, loads):
    """Least-squares lambda for given q: argmin |dU/dq + (d phi/dq)^T lambda|."""
    g = jax.grad(model.energy)(q, u, params, loads)
    A = jax.jacfwd(model.constraints)(q, u, params)
    return lu_solve(A @ A.T, -(A @ g)[:, None])[:, 0]


def reduced_pivots(model: Model, J):
    """The symmetric pivots (:func:`~tensejax.engine.linalg.symmetric_pivots`) of the reduced Hessian Z^T H Z read
    off the KKT matrix J: all positive exactly at a strict local minimum (Sec. 4.8, Eqs. 45-47)."""
    n, m = model.n_q, model.n_constraints
    return symmetric_pivots(reduced_hessian(J[:n, :n], J[n : n + m, :n]))


def point_status(model: Model, inverse: bool, exact, z, theta, pivots):
    """Status of a converged point: stability (with ``exact``, a bool or a traced flag, the exact
    criterion: the reduced Hessian is positive definite, every one of its ``pivots``,
    :func:`reduced_pivots` at z, positive) and the model's admissibility rule (for the 3-PUPS: cable
    tension lambda > 0, actuator compression d eta/du > 0)."""
    q, lam, u = split_unknowns(model, z, theta, inverse)
    _, params, loads = theta
    status = model.admissible(lam, actuator_force(model, q, lam, u, params, loads))
    stable = jnp.all(pivots > 0)
    return jnp.where(jnp.logical_and(exact, ~stable), Status.UNSTABLE, status)


def fold_margin(pivots):
    """(det Z^T H Z)^2 from the reduced Hessian's ``pivots`` (:func:`reduced_pivots`): it falls to zero at a
    limit of the load (a quadratic fold, where one eigenvalue of the reduced Hessian vanishes like the
    square root of the distance to it, Sec. 4.8), so that it falls about linearly there; continuation
    extrapolates it to place its increments short of the fold (:func:`tensejax.engine.continuation.continuation`)."""
    return jnp.prod(pivots) ** 2


def lerp(a, b, t):
    """The point at t of the straight path from a to b (pytrees): theta(t) of load continuation."""
    return jax.tree.map(lambda x, y: x + t * (y - x), a, b)


def kkt_matrix(model: Model, inverse: bool, z, theta):
    """F(z; theta) and the KKT matrix J = dF/dz, from one forward Jacobian in q (and u for the inverse
    problem) at fixed parameters: since eta is linear in lambda and phi and the output do not depend
    on it, the lambda columns are [A^T; 0] with A = d phi/dq, read off the q columns."""
    F, J, _ = _jacobian(model, inverse, z, lambda _: theta, None)
    return F, J


def _jacobian(model: Model, inverse: bool, z, theta_at, t):
    """F, J (:func:`kkt_matrix`) at theta_at(t), and with a load factor t (not None) dF/dt as one more
    column of the same forward Jacobian."""
    n, m = model.n_q, model.n_constraints
    lam = z[n : n + m]
    w0 = jnp.concatenate([z[:n], z[n + m :]] + ([] if t is None else [jnp.reshape(t, (1,))]))

    def f(w):
        u = w[n:] if t is None else w[n:-1]
        F = kkt_residual(model, inverse, jnp.concatenate([w[:n], lam, u]), theta_at(None if t is None else w[-1]))
        return F, F

    Jw, F = jax.jacfwd(f, has_aux=True)(w0)
    dFdt = None if t is None else Jw[:, -1]
    Jw = Jw if t is None else Jw[:, :-1]
    lam_cols = jnp.zeros((len(z), m)).at[:n].set(Jw[n : n + m, :n].T)
    return F, jnp.concatenate([Jw[:, :n], lam_cols, Jw[:, n:]], axis=1), dFdt


def linearise(model: Model, inverse: bool, z, theta0, theta1, t, with_t: bool = True):
    """F, dF/dz (the KKT matrix J, :func:`kkt_matrix`) and dF/dt at load factor t, all from one forward
    Jacobian (dF/dt its one more column). ``with_t=False`` skips dF/dt (None is returned in its place)."""
    if not with_t:
        return (*kkt_matrix(model, inverse, z, lerp(theta0, theta1, t)), None)
    return _jacobian(model, inverse, z, lambda s: lerp(theta0, theta1, s), jnp.asarray(t, dtype=float))
