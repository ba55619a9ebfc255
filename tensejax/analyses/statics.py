"""Direct and inverse static problems of the 3-PUPS (Sec. 3.1, 3.2), batched and differentiable.

``solve`` and ``inverse`` accept any leading batch shape, validate what can be validated before
tracing, and return an :class:`~tensejax.engine.solution.Equilibrium` with a status per point.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import DEFAULT_CHUNK, Point, broadcast_leaves, broadcast_to, map_points
from ..engine.continuation import Options, from_values, map_solves, option_values
from ..engine.equilibrium import detached_unless, implicit, solve_direct, solve_inverse
from ..engine.kkt import kkt_matrix, reduced_hessian_min_eig
from ..engine.solution import Equilibrium, Status
from ..models.pups3 import MODEL, Loads, Params


def _concrete(a) -> bool:
    return not isinstance(a, jax.core.Tracer)


def as_float(a):
    """``a`` as a float array: numpy where concrete (no device transfer, no dispatch: the batch goes to the
    devices once, in :func:`~tensejax.engine.batch.map_points`), jax.numpy where traced."""
    return np.asarray(a, dtype=float) if _concrete(a) else jnp.asarray(a, dtype=float)


def validate_params(params: Params) -> Params:
    """Check parameter values a user can get wrong; raise ValueError with a sentence to act on."""
    if not isinstance(params, Params):
        raise ValueError(f"params must be tensejax.Params, got {type(params).__name__}")
    rules = {"K": "> 0", "L": "> 0", "Lp": "> 0", "m": ">= 0", "g": "finite", "base_ratio": "> 0"}
    for name, rule in rules.items():
        value = getattr(params, name)
        if not _concrete(value):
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


def solver_options(options: Options | None, **overrides) -> Options:
    """``options`` (default :class:`Options`) with the overrides that are not None; the criterion checked."""
    opts = (options or Options())._replace(**{k: v for k, v in overrides.items() if v is not None})
    if opts.criterion not in ("exact", "paper"):
        raise ValueError(f"criterion must be 'exact' or 'paper', got {opts.criterion!r}")
    return opts


def _refuse_traced_throw(throw: bool, *trees) -> None:
    """Under a transformation (jit, grad, vmap) the statuses are only known when the program runs, so
    ``throw=True`` is refused there with a ValueError instead of being silently ignored."""
    if throw and not all(_concrete(leaf) for leaf in jax.tree.leaves(trees)):
        raise ValueError(
            "throw=True cannot raise inside jax.jit, grad or vmap (the statuses are only known when the program "
            "runs): use throw=False there and check result.status"
        )


def finish(result: Equilibrium, throw: bool) -> Equilibrium:
    """With ``throw``, raise RuntimeError naming the first failed point (:func:`_refuse_traced_throw`
    where the statuses are traced: inputs that are constants of a jitted function)."""
    _refuse_traced_throw(throw, result.status)
    if throw:
        bad = np.asarray(result.status) != Status.CONVERGED
        if np.any(bad):
            code = int(np.asarray(result.status).reshape(-1)[np.argmax(bad.reshape(-1))])
            raise RuntimeError(
                f"{np.sum(bad)} point(s) failed; first: {Status(code).name.lower()}: {Status(code).message}"
            )
    return result


def direct_point(rho, params, loads, start, values):
    """The per-point function of :func:`solve`'s chunk program (also a sweep's: :mod:`tensejax.sweep`)."""
    # start = rho (no start given) is a path of length zero: the same solve as without u_start, in one program
    return solve_direct(MODEL, rho, params, loads, from_values(values), start)


def direct_from(rho, params, loads, u0, q0, lam0, values):
    """One point from a given equilibrium (q0, lam0) at inputs u0 under the same params and loads (:func:`solve`
    with ``start=`` an :class:`Equilibrium`)."""
    return solve_direct(MODEL, rho, params, loads, from_values(values), u0, q0, lam0)


def _inverse(x, params, loads, values):
    return solve_inverse(MODEL, x, params, loads, from_values(values))


def status_of(e: Equilibrium):
    """The statuses of a batch's results (the second pass of :func:`tensejax.engine.continuation.map_solves`)."""
    return e.status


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
    and reverse) in rho, every Params leaf and the loads.
    """
    _refuse_traced_throw(throw, rho, params, forces, tripod, start)  # before tracing the solver
    rho, params, loads, shape = broadcast_points(rho, "rho", params, forces, tripod)
    opts = solver_options(options, criterion=criterion, tol=tol)
    if isinstance(start, Equilibrium):
        u0, q0, lam0 = (
            broadcast_to(jnp.asarray(a, dtype=float), shape + a.shape[-1:]) for a in equilibrium_start(start)
        )
        args = (rho, params, loads, u0, q0, lam0)
        return finish(map_solves(Point(direct_from), args, shape, chunk, opts, status_of), throw)
    start = broadcast_to(jnp.asarray(rho if start is None else start, dtype=float), rho.shape)
    result = map_solves(Point(direct_point), (rho, params, loads, start), shape, chunk, opts, status_of)
    return finish(result, throw)


def equilibrium_start(e: Equilibrium, ok: bool = False):
    """(inputs, q, lambda) of a start given as an :class:`Equilibrium`; ValueError where a point of it did not
    converge (nothing to follow from it), unless ``ok`` (a failed start then gives failed points)."""
    status = e.status
    if not ok and _concrete(status) and not np.all(np.asarray(status) == Status.CONVERGED):
        bad = int(np.asarray(status).reshape(-1)[np.flatnonzero(np.asarray(status).reshape(-1) != Status.CONVERGED)[0]])
        raise ValueError(f"start must be a converged equilibrium; a point of it is {Status(bad).name.lower()}")
    return e.rho, e.q, e.lam


def track_point(path, params, loads, u0, q0, lam0, values):
    """Equilibria along one path (T, 3) of actuator lengths, each from the last, the first from the equilibrium
    (q0, lam0) at u0 (:func:`track_path`)."""
    return track_path(MODEL, path, params, loads, u0, q0, lam0, values)


def track_path(model, path, params, loads, u0, q0, lam0, values):
    """Equilibria along one path (T, n_inputs) of ``model``'s inputs, each by :func:`solve_direct` from the last
    (the loads staying on), the first from the equilibrium (q0, lam0) at u0 under the same params and loads. From
    the first point whose status is not CONVERGED on, every later point keeps that point's result and status with
    load factor 0: the path is not followed past a fold, a slack cable or a loss of stability."""
    opts = from_values(values)

    def step(carry, u):
        u_prev, q_prev, lam_prev, last, failed = carry
        e = solve_direct(model, u, params, loads, opts, u_prev, q_prev, lam_prev)
        e = jax.tree.map(lambda new, old: jnp.where(failed, old, new), e, last)
        e = e._replace(load_factor=jnp.where(failed, 0.0, e.load_factor))
        return (e.rho, e.q, e.lam, e, failed | (e.status != Status.CONVERGED)), e

    blank = jax.eval_shape(lambda: solve_direct(model, path[0], params, loads, opts, u0, q0, lam0))
    init = (u0, q0, lam0, jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), blank), jnp.asarray(False))
    return jax.lax.scan(step, init, path)[1]


def path_steps(n: int) -> int:
    """The steps a path of n steps is padded to (powers of two from 16): the scan's length is a static shape,
    so that paths of nearby lengths share one compiled program."""
    return max(16, 1 << max(n - 1, 0).bit_length())


def padded_path(path, batch: int):
    """A path (..., T, k) (``batch`` leading axes) with its last point repeated up to :func:`path_steps` (T)
    points: each repeat is a step of length zero from an equilibrium, which converges at once."""
    xp = jnp if isinstance(path, jax.core.Tracer) else np
    extra = path_steps(path.shape[batch]) - path.shape[batch]
    last = xp.take(path, xp.array([path.shape[batch] - 1]), axis=batch)
    return xp.concatenate([path, xp.repeat(last, extra, axis=batch)], axis=batch)


def cut_path(e: Equilibrium, batch: int, steps: int) -> Equilibrium:
    """The first ``steps`` points of a tracked result (the time axis after ``batch`` leading axes)."""
    index = (slice(None),) * batch + (slice(0, steps),)
    if any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves(e)):
        return jax.tree.map(lambda a: a[index], e)
    return jax.tree.map(lambda a: jax.device_put(np.asarray(a)[index]), e)


def followed(first: Equilibrium, rest: Equilibrium) -> Equilibrium:
    """A path's first point (...) and the points tracked from it (..., T - 1) as one result (..., T): where the
    first failed, every later point is marked as :func:`track_path` marks the points after a failure."""
    bad = first.status != Status.CONVERGED

    def join(a, b):
        b = jnp.where(bad.reshape(bad.shape + (1,) * (b.ndim - bad.ndim)), jnp.expand_dims(a, bad.ndim), b)
        return jnp.concatenate([jnp.expand_dims(a, bad.ndim), b], axis=bad.ndim)

    out = jax.tree.map(join, first, rest)
    lf = out.load_factor
    return out._replace(load_factor=jnp.where(bad[..., None] & (jnp.arange(lf.shape[-1]) > 0), 0.0, lf))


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
    it. The same equilibria as separate solves along a path on one branch; differentiable like :func:`solve`."""
    path = jnp.asarray(path, dtype=float)
    if path.ndim < 2 or path.shape[-1] != 3 or path.shape[-2] == 0:
        raise ValueError(f"path must have shape (..., T, 3) with T >= 1, got {path.shape}")
    _, params, loads, shape = broadcast_points(path[..., 0, :], "path", params, forces, tripod)
    opts = solver_options(options, criterion=criterion, tol=tol)
    path = broadcast_to(path, shape + path.shape[-2:])
    first = None
    if start is None:
        first = solve(path[..., 0, :], params, forces=forces, tripod=tripod, options=opts)
        start, path = first, path[..., 1:, :]
    u0, q0, lam0 = (
        broadcast_to(jnp.asarray(a, dtype=float), shape + a.shape[-1:])
        for a in equilibrium_start(start, ok=first is not None)
    )
    if not path.shape[-2]:  # a path of one point: the solve
        return jax.tree.map(lambda a: jnp.expand_dims(a, len(shape)), first)
    # a path is a whole scan: one path a lane and a program call (the runners take several at once), so that
    # one program serves any number of paths and a chunk of copies never repeats a path
    args = (padded_path(path, len(shape)), params, loads, u0, q0, lam0, option_values(opts, shape))
    rest = cut_path(map_points(Point(track_point), args, shape, 1), len(shape), path.shape[-2])
    return finish(rest if first is None else followed(first, rest), False)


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
    _refuse_traced_throw(throw, x, params, forces, tripod)  # before tracing the solver
    x, params, loads, shape = broadcast_points(x, "x", params, forces, tripod)
    opts = solver_options(options, criterion=criterion, tol=tol)
    return finish(map_solves(Point(_inverse), (x, params, loads), shape, chunk, opts, status_of), throw)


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
