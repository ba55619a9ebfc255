"""Direct and inverse static problems of the 3-PUPS (Sec. 3.1, 3.2), batched and differentiable.

The 3-PUPS is the :class:`~tensejax.analyses.subject.Subject` :data:`PUPS3`; ``solve``, ``inverse`` and ``track``
(``tensejax.solve`` ...) turn the paper's arguments (actuator lengths, :class:`Params`, forces on C1..C3 and at
the tripod apex) into its own and run the one front end (:mod:`tensejax.analyses.subject`): any leading batch
shape, what can be validated validated before tracing, an :class:`~tensejax.engine.solution.Equilibrium` with a
status per point.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import DEFAULT_CHUNK, Point, broadcast_leaves, broadcast_to, map_points
from ..engine.continuation import Options
from ..engine.equilibrium import detached_unless, implicit
from ..engine.kkt import kkt_matrix, reduced_hessian_min_eig
from ..engine.solution import Equilibrium, Status
from ..models.pups3 import MODEL, Loads, Params
from . import subject
from .subject import Subject, concrete, solver_options


def as_float(a):
    """``a`` as a float array: numpy where concrete (no device transfer, no dispatch: the batch goes to the
    devices once, in :func:`~tensejax.engine.batch.map_points`), jax.numpy where traced."""
    return np.asarray(a, dtype=float) if concrete(a) else jnp.asarray(a, dtype=float)


def validate_params(params: Params) -> Params:
    """Check parameter values a user can get wrong; raise ValueError with a sentence to act on."""
    if not isinstance(params, Params):
        raise ValueError(f"params must be tensejax.Params, got {type(params).__name__}")
    rules = {"K": "> 0", "L": "> 0", "Lp": "> 0", "m": ">= 0", "g": "finite", "base_ratio": "> 0"}
    for name, rule in rules.items():
        value = getattr(params, name)
        if not concrete(value):
            continue
        v = np.asarray(value, dtype=float)
        ok = np.isfinite(v) & {"> 0": v > 0, ">= 0": v >= 0, "finite": True}[rule]
        if not np.all(ok):
            raise ValueError(f"parameter {name} must be finite and {rule}, got {value}")
    return params


def _loads(forces, tripod) -> Loads:
    forces = np.zeros((3, 3)) if forces is None else as_float(forces)
    tripod = np.zeros(3) if tripod is None else as_float(tripod)
    if forces.shape[-2:] != (3, 3):
        raise ValueError(f"forces must have shape (..., 3, 3) (node i, component), got {forces.shape}")
    if tripod.shape[-1:] != (3,):
        raise ValueError(f"tripod must have shape (..., 3), got {tripod.shape}")
    return Loads(forces, tripod)


def broadcast_points(points, name, params, forces, tripod):
    """Points (..., 3) (actuator lengths or poses, called ``name`` in errors), params and loads checked and
    broadcast to one batch shape, returned with it."""
    points = as_float(points)
    if points.ndim == 0 or points.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {points.shape}")
    params = validate_params(params)
    params = Params(*(as_float(v) for v in params))
    loads = _loads(forces, tripod)
    shape = jnp.broadcast_shapes(
        points.shape[:-1], loads.forces.shape[:-2], loads.tripod.shape[:-1], *(jnp.shape(v) for v in params)
    )
    points = broadcast_to(points, shape + (3,))
    params = broadcast_leaves(params, shape, 0)
    loads = broadcast_leaves(loads, shape, Loads(2, 1))
    return points, params, loads, shape


class Pups3(Subject):
    """The 3-PUPS as a :class:`~tensejax.analyses.subject.Subject`: no data (its parameters are every call's),
    loads ``(forces, tripod)`` (Eq. 13, Sec. 3.3), each point started from the closed form (Sec. 4.1) at its own
    actuator lengths or at the user's start, the inverse problem from Eqs. 26-28."""

    model = MODEL

    def arguments(self, target, params, loads, inverse: bool = False):
        return broadcast_points(target, "x" if inverse else "rho", params, *loads)

    def path(self, path):
        path = as_float(path)
        if path.ndim < 2 or path.shape[-1] != 3 or path.shape[-2] == 0:
            raise ValueError(f"path must have shape (..., T, 3) with T >= 1, got {path.shape}")
        return path


PUPS3 = Pups3()


def solve(
    rho,
    params: Params = Params(),
    *,
    forces=None,
    tripod=None,
    start=None,
    criterion: str | None = None,
    tol: float | None = None,
    options: Options | None = None,
    chunk: int = DEFAULT_CHUNK,
    throw: bool = False,
) -> Equilibrium:
    """Direct static problem (Sec. 3.1): the equilibrium for actuator lengths ``rho`` (..., 3).

    forces: (..., 3, 3) forces on C1..C3 (Eq. 13); tripod: (..., 3) force at the tripod apex
    (Sec. 3.3); gravity from ``params.m`` and ``params.g``. Warm start: the closed form of Sec. 4.1,
    or with ``start`` (3,) the paper's actuator-path continuation from that configuration. Loads are
    then ramped by adaptive continuation; ``criterion`` ("exact" or "paper") decides whether loss of
    stability stops it. ``start`` may also be an :class:`Equilibrium` reached under the same params and
    loads (a previous solve, one point or one per point): each point then follows the actuators from it, the
    loads staying on (tracking; :func:`track` follows a whole path in one program). Differentiable (forward
    and reverse) in rho, every Params leaf and the loads (:func:`tensejax.analyses.subject.solve`).
    """
    opts = solver_options(options, criterion=criterion, tol=tol)
    given = start if isinstance(start, Equilibrium) else None
    rule = None if given is not None else start
    return subject.solve(PUPS3, rho, params, (forces, tripod), opts, chunk=chunk, rule=rule, start=given, throw=throw)


def track(
    path,
    params: Params = Params(),
    *,
    forces=None,
    tripod=None,
    start: Equilibrium | None = None,
    criterion: str | None = None,
    tol: float | None = None,
    options: Options | None = None,
) -> Equilibrium:
    """Equilibria along a path of actuator lengths ``path`` (..., T, 3), step by step: each point by continuation
    from the last (the loads staying on; one Newton solve where the step is small), the first by :func:`solve`
    (from the closed form, Sec. 4.1) or from ``start`` (an :class:`Equilibrium` under the same params and loads).
    One compiled program follows the whole path (a scan; leading axes: several paths in one batch). Where a point
    fails (a fold, a slack cable, a loss of stability), it keeps its status and the equilibrium where continuation
    stopped, and every later point of its path that status with ``load_factor`` 0: the path is not followed past
    it (:func:`tensejax.analyses.subject.track`). The same equilibria as separate solves along a path on one
    branch; differentiable like :func:`solve`."""
    opts = solver_options(options, criterion=criterion, tol=tol)
    return subject.track(PUPS3, path, params, (forces, tripod), opts, start=start)


def inverse(
    x,
    params: Params = Params(),
    *,
    forces=None,
    tripod=None,
    criterion: str | None = None,
    tol: float | None = None,
    options: Options | None = None,
    chunk: int = DEFAULT_CHUNK,
    throw: bool = False,
) -> Equilibrium:
    """Inverse static problem (Sec. 3.2): actuator lengths ``rho`` and equilibrium that put the
    effector at ``x`` (..., 3) under the given loads (Eqs. 14 and 16), warm-started by Eqs. 26-28."""
    opts = solver_options(options, criterion=criterion, tol=tol)
    return subject.inverse(PUPS3, x, params, (forces, tripod), opts, chunk=chunk, throw=throw)


def _reattach(inverse, point, params, loads, q, lam, u, eig, ok):
    theta = detached_unless(ok, (point, params, loads))  # a failed point carries no derivative
    z = jnp.concatenate([q, lam] + ([u] if inverse else []))
    z = detached_unless(ok, implicit(MODEL, inverse, jax.lax.stop_gradient(z), theta))  # and none out of it
    n, m = MODEL.n_q, MODEL.n_constraints
    q, lam, u = z[:n], z[n : n + m], z[n + m :] if inverse else point
    _, J = kkt_matrix(MODEL, False, z[: n + m], (u, *theta[1:]))  # the margin again, from the root
    return q, lam, u, jnp.where(ok, reduced_hessian_min_eig(J[:n, :n], J[n:, :n]), eig)


def differentiable(equilibrium: Equilibrium, points, params: Params = Params(), *, forces=None, tripod=None,
                   inverse: bool = False) -> Equilibrium:  # fmt: skip
    """Equilibria already solved (by :func:`solve`, or :func:`inverse` with ``inverse=True``, e.g. in the
    engine's compiled chunks outside a transformation) at ``points`` (their rho, or poses x) under
    ``params`` and loads, with ``q``, ``lam`` and ``rho`` differentiable again in points, params and loads:
    the implicit function theorem at each equilibrium (Eq. 14; Eq. 16 for the inverse problem), one
    linearisation per point under ``grad`` or ``jvp`` and none of the continuation; and
    ``min_reduced_hessian_eig`` from the root's KKT matrix (a program that does not use it drops it). The
    other fields carry no derivative; points whose status is not CONVERGED carry none at all."""
    points, params, loads, shape = broadcast_points(points, "points", params, forces, tripod)
    e, ok = equilibrium, equilibrium.status == Status.CONVERGED
    args = (points, params, loads, e.q, e.lam, e.rho, e.min_reduced_hessian_eig, ok)
    q, lam, rho, eig = map_points(Point(_reattach, (inverse,)), args, shape)
    return e._replace(q=q, lam=lam, rho=rho, min_reduced_hessian_eig=eig)
