"""One front end for every model: what an analysis needs of a model prepared for it (:class:`Subject`), and
the analyses written once on it: direct and inverse statics (Sec. 3.1, 3.2), tracking, compliance at nodes
(Sec. 3.4). The 3-PUPS (:class:`tensejax.analyses.statics.Pups3`) and every described structure
(:class:`tensejax.analyses.tensegrity.Tensegrity`) are subjects; ``tensejax.solve``, ``tensegrity.solve`` and
the other front-end names are thin wrappers that turn their users' arguments into a subject's.

A subject gives its engine model (shared by every point of a program: a structure's arrays are data) and its
rules: how a user's inputs, parameters and loads become the model's (validated, broadcast, padded to its
size), where each point's continuation starts (the 3-PUPS: its closed form, Sec. 4.1; a structure: the
equilibrium at the anchor of its inputs), and which entries of a padded result are the user's.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import DEFAULT_CHUNK, Point, broadcast_to, map_points
from ..engine.continuation import Options, from_values, map_solves, option_values
from ..engine.equilibrium import detached_unless, solve_direct, solve_inverse
from ..engine.kkt import kkt_matrix
from ..engine.linalg import linear_solve
from ..engine.model import Model
from ..engine.solution import Equilibrium, Status


class Subject:
    """A model prepared for analysis. Subclasses set :attr:`model` and define :meth:`arguments`; the other
    rules default to those of a model without padding whose warm start is exact at any inputs."""

    model: Model
    #: the start rule of :meth:`starts` where an analysis is given none (``rule=...``)
    default_rule = None

    def arguments(self, target, params, loads, inverse: bool = False):
        """``target`` (inputs, or with ``inverse`` output poses; (..., k)), ``params`` and ``loads`` as the
        user gives them, checked (ValueError with a sentence to act on) and broadcast to one batch shape, in
        the model's own form: (target, params, loads, shape)."""
        raise NotImplementedError

    def path(self, path):
        """A path of inputs as the user gives it, as an array (..., T, k)."""
        return jnp.asarray(path, dtype=float)

    def starts(self, u, opts: Options, chunk: int, rule):
        """(u0, q0) per point: the continuation of a point at inputs u starts at the reference equilibrium q0
        at inputs u0. Default: u0 = ``rule`` (the user's start inputs) or u itself, q0 NaN: the model's warm
        start at u0 (:func:`direct_point`)."""
        u0 = u if rule is None else broadcast_to(jnp.asarray(rule, dtype=float), u.shape)
        return u0, np.full(u.shape[:-1] + (self.model.n_q,), np.nan)

    def inverse_starts(self, x):
        """Where the output's continuation starts, per point: default x itself (the model's inverse warm start
        there, a closed form)."""
        return x

    def given_start(self, e: Equilibrium, shape, ok: bool = False):
        """(u0, q0, lam0) of a start given as an equilibrium of this subject, in the model's form, broadcast to
        ``shape`` (:func:`equilibrium_start`: a failed one refused unless ``ok``)."""
        return tuple(broadcast_to(jnp.asarray(a, dtype=float), shape + a.shape[-1:]) for a in equilibrium_start(e, ok))

    def solved(self, u, p, f, shape, opts: Options, chunk: int, rule=..., start=None, devices=None) -> Equilibrium:
        """The direct problem's equilibria, in the model's form, of arguments already made the model's
        (:meth:`arguments`): from ``start`` (an equilibrium under the same params and loads) along the inputs
        alone, else from the start rule (:meth:`starts` with ``rule``; ``...``: :attr:`default_rule`); on
        ``devices`` (default every device). The engine's batched programs, one per model kind and chunk."""
        rule = self.default_rule if rule is ... else rule
        if isinstance(start, Equilibrium):
            point, begin = Point(_from), self.given_start(start, shape)
        else:
            point, begin = Point(direct_point), self.starts(u, opts, chunk, rule)
        args = (u, p, f, *begin)
        return map_solves(point, args, shape, self.chunk(chunk), opts, status_of, devices, shared=(self.model,))

    def responses(self, e: Equilibrium, nodes, p, f, shape, chunk: int = DEFAULT_CHUNK) -> jax.Array:
        """The compliance (..., 3n, 3n) of ``nodes`` (indices into the model's nodes) at equilibria ``e`` in the
        model's form, under ``p``, ``f`` already made the model's (Sec. 3.4): one factorisation of the KKT matrix
        per point, every node and direction at once; NaN where ``e`` did not converge."""
        args = (e.q, e.lam, e.rho, p, f, e.status == Status.CONVERGED)
        index = np.asarray(nodes, dtype=np.int32)
        return map_points(Point(_response), args, shape, self.chunk(chunk), shared=(self.model, index))

    def result(self, e: Equilibrium) -> Equilibrium:
        """The user's entries of an equilibrium in the model's form."""
        return e

    def chunk(self, chunk: int) -> int:
        """The points per chunk of this subject's programs."""
        return chunk


# --- checks and results ----------------------------------------------------------------------------


def concrete(a) -> bool:
    return not isinstance(a, jax.core.Tracer)


def solver_options(options: Options | None, **overrides) -> Options:
    """``options`` (default :class:`Options`) with the overrides that are not None; the criterion checked."""
    opts = (options or Options())._replace(**{k: v for k, v in overrides.items() if v is not None})
    if opts.criterion not in ("exact", "paper"):
        raise ValueError(f"criterion must be 'exact' or 'paper', got {opts.criterion!r}")
    return opts


def refuse_traced_throw(throw: bool, *trees) -> None:
    """Under a transformation (jit, grad, vmap) the statuses are only known when the program runs, so
    ``throw=True`` is refused there with a ValueError instead of being silently ignored."""
    if throw and not all(concrete(leaf) for leaf in jax.tree.leaves(trees)):
        raise ValueError(
            "throw=True cannot raise inside jax.jit, grad or vmap (the statuses are only known when the program "
            "runs): use throw=False there and check result.status"
        )


def finish(result: Equilibrium, throw: bool) -> Equilibrium:
    """With ``throw``, raise RuntimeError naming the first failed point (:func:`refuse_traced_throw`
    where the statuses are traced: inputs that are constants of a jitted function)."""
    refuse_traced_throw(throw, result.status)
    if throw:
        bad = np.asarray(result.status) != Status.CONVERGED
        if np.any(bad):
            code = int(np.asarray(result.status).reshape(-1)[np.argmax(bad.reshape(-1))])
            raise RuntimeError(
                f"{np.sum(bad)} point(s) failed; first: {Status(code).name.lower()}: {Status(code).message}"
            )
    return result


def equilibrium_start(e: Equilibrium, ok: bool = False):
    """(inputs, q, lambda) of a start given as an :class:`Equilibrium`; ValueError where a point of it did not
    converge (nothing to follow from it), unless ``ok`` (a failed start then gives failed points)."""
    status = e.status
    if not ok and concrete(status) and not np.all(np.asarray(status) == Status.CONVERGED):
        bad = int(np.asarray(status).reshape(-1)[np.flatnonzero(np.asarray(status).reshape(-1) != Status.CONVERGED)[0]])
        raise ValueError(f"start must be a converged equilibrium; a point of it is {Status(bad).name.lower()}")
    return e.rho, e.q, e.lam


def status_of(e: Equilibrium):
    """The statuses of a batch's results (the second pass of :func:`tensejax.engine.continuation.map_solves`)."""
    return e.status


# --- one point ---------------------------------------------------------------------------------------


def direct_point(model, u, p, f, u0, q0, values):
    """One point of the direct problem (Sec. 3.1) by continuation from the reference equilibrium q0 at inputs u0
    along the straight path of the inputs, parameters and loads; q0 NaN: the model's warm start at u0 (the
    3-PUPS's closed form, Sec. 4.1), where it exists. The per-point function of every direct solve's program."""
    given = jnp.all(jnp.isfinite(q0))
    warm, exists = model.warm_start(u0, p)
    q0 = jnp.where(given, q0, jnp.where(exists, warm, jnp.nan))
    return solve_direct(model, u, p, f, from_values(values), u_start=u0, q_start=q0)


def _from(model, u, p, f, u0, q0, lam0, values):
    """One point from a given equilibrium (q0, lam0) at inputs u0 under the same params and loads."""
    return solve_direct(model, u, p, f, from_values(values), u0, q0, lam0)


def _inverse(model, x, p, f, x0, values):
    """One point of the inverse problem (Sec. 3.2, Eq. 16), the output followed from x0 (x itself: the model's
    closed-form inverse there)."""
    return solve_inverse(model, x, p, f, from_values(values), x_start=x0)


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


# --- statics -----------------------------------------------------------------------------------------


def solve(subject: Subject, target, params, loads, opts: Options, *, chunk: int = DEFAULT_CHUNK, rule=...,
          start=None, throw: bool = False) -> Equilibrium:  # fmt: skip
    """The equilibria at inputs ``target`` (..., k) under ``params`` and ``loads``, each point by continuation
    from the subject's start (``rule``, :meth:`Subject.starts`) or from ``start``; a status per point; with
    ``throw``, RuntimeError naming the first failed point. Differentiable (forward and reverse) in the inputs,
    the parameters and the loads, by the implicit function theorem at each equilibrium."""
    refuse_traced_throw(throw, target, params, loads)  # before tracing the solver
    u, p, f, shape = subject.arguments(target, params, loads)
    return finish(subject.result(subject.solved(u, p, f, shape, opts, chunk, rule, start)), throw)


def inverse(subject: Subject, x, params, loads, opts: Options, *, chunk: int = DEFAULT_CHUNK,
            throw: bool = False) -> Equilibrium:  # fmt: skip
    """Inverse statics (Sec. 3.2, Eq. 16): the inputs and equilibria that put the output at ``x`` (..., 3)."""
    refuse_traced_throw(throw, x, params, loads)
    x, p, f, shape = subject.arguments(x, params, loads, inverse=True)
    args = (x, p, f, subject.inverse_starts(x))
    e = map_solves(Point(_inverse), args, shape, subject.chunk(chunk), opts, status_of, shared=(subject.model,))
    return finish(subject.result(e), throw)


def path_steps(n: int) -> int:
    """The steps a path of n steps is padded to (powers of two from 16): the scan's length is a static shape,
    so that paths of nearby lengths share one compiled program."""
    return max(16, 1 << max(n - 1, 0).bit_length())


def padded_path(path, batch: int):
    """A path (..., T, k) (``batch`` leading axes) with its last point repeated up to :func:`path_steps` (T)
    points: each repeat is a step of length zero from an equilibrium, which converges at once."""
    xp = np if concrete(path) else jnp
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


def track(subject: Subject, path, params, loads, opts: Options, *, start: Equilibrium | None = None) -> Equilibrium:
    """Equilibria along a path of inputs (..., T, k), step by step: each point by continuation from the last (the
    loads staying on; one Newton solve where the step is small), the first by :func:`solve` or from ``start`` (an
    equilibrium under the same params and loads). One compiled program follows the whole path (a scan; leading
    axes: several paths, params and loads one per path). Where a point fails (a fold, a slack cable, a loss of
    stability) it keeps its status and the equilibrium where continuation stopped, and every later point of its
    path that status with ``load_factor`` 0: the path is not followed past it. The same equilibria as separate
    solves along a path on one branch; differentiable like :func:`solve`."""
    path = subject.path(path)
    if path.ndim < 2 or path.shape[-2] == 0:
        raise ValueError(f"path must have shape (..., T, {path.shape[-1]}) with T >= 1, got {path.shape}")
    _, p, f, base = subject.arguments(path[..., 0, :], params, loads)
    path = broadcast_to(path, base + path.shape[-2:])
    first = None
    if start is None:
        first = subject.result(subject.solved(path[..., 0, :], p, f, base, opts, DEFAULT_CHUNK))
        start, path = first, path[..., 1:, :]
        if not path.shape[-2]:  # a path of one point: the solve
            return jax.tree.map(lambda a: jnp.expand_dims(a, len(base)), first)
    u0, q0, lam0 = subject.given_start(start, base, ok=first is not None)
    # a path is a whole scan: one path a lane and a program call (the runners take several at once), so that
    # one program serves any number of paths and a chunk of copies never repeats a path
    args = (padded_path(path, len(base)), p, f, u0, q0, lam0, option_values(opts, base))
    rest = map_points(Point(track_path), args, base, 1, shared=(subject.model,))
    rest = subject.result(cut_path(rest, len(base), path.shape[-2]))
    return finish(rest if first is None else followed(first, rest), False)


# --- compliance (Sec. 3.4) ---------------------------------------------------------------------------


class Compliance(NamedTuple):
    """Node-force response at an equilibrium; every field keeps the batch shape.

    full: (..., 3n, 3n) dc/df with c the n nodes' positions stacked, f the forces on them (Eq. 13; the 3-PUPS:
    C1, C2, C3, 9 x 9).
    blocks: (..., n, 3, 3) the 3x3 compliance block C_ii of each node i.
    equilibrium: the :class:`~tensejax.Equilibrium` it was linearised at.
    status: (...,) the equilibrium's status; compliance is NaN unless it is ``Status.CONVERGED``.
    """

    full: jax.Array
    blocks: jax.Array
    equilibrium: Equilibrium
    status: jax.Array


def node_response(model: Model, node_map, q, lam, u, params, loads) -> jax.Array:
    """dc/df = G J^-1 [G^T; 0] at one equilibrium (q, lam) of ``model`` under (u, params, loads) (Sec. 3.4).

    ``node_map(q, u) -> (n_c,)`` gives the loaded node coordinates c whose conjugate forces f enter
    the energy as ``-f^T c``. Differentiable in every argument (through J and G), forward and reverse
    (:func:`~tensejax.engine.linalg.linear_solve`, no LAPACK call: batchable and shardable).
    """
    _, J = kkt_matrix(model, False, jnp.concatenate([q, lam]), (u, params, loads))
    G = jax.jacfwd(node_map)(q, u)
    rhs = jnp.concatenate([G.T, jnp.zeros((model.n_constraints, G.shape[0]))])
    return G @ linear_solve(J, rhs)[: model.n_q]


def blocks(full):
    """The 3 x 3 diagonal blocks (..., n, 3, 3) of a compliance (..., 3n, 3n)."""
    n = full.shape[-1] // 3
    return jnp.stack([full[..., 3 * i : 3 * i + 3, 3 * i : 3 * i + 3] for i in range(n)], axis=-3)


def _response(model, nodes, q, lam, u, p, f, ok):
    """The compliance of the model's ``nodes`` (indices into :meth:`~tensejax.engine.model.Model.nodes`) at one
    equilibrium; NaN (and no derivative) unless ``ok``."""
    node_map = lambda q, u: model.nodes(q, u)[nodes].reshape(-1)  # noqa: E731
    return jnp.where(ok, node_response(model, node_map, q, lam, u, *detached_unless(ok, (p, f))), jnp.nan)


def compliance(subject: Subject, nodes, target, params, loads, opts: Options, *, chunk: int = DEFAULT_CHUNK,
               rule=...) -> Compliance:  # fmt: skip
    """Exact compliance at ``nodes`` of the equilibria at ``target`` (as :func:`solve`): G J^-1 [G^T; 0] with J
    the KKT matrix and G = dc/dq (Sec. 3.4): the subject's solve program, then one small program for the
    response (none of the continuation). Stiffness along a unit direction d at node i is 1 / (d^T C_ii d)."""
    u, p, f, shape = subject.arguments(target, params, loads)
    e = subject.solved(u, p, f, shape, opts, chunk, rule)
    full = subject.responses(e, nodes, p, f, shape, chunk)
    return Compliance(full, blocks(full), subject.result(e), e.status)
