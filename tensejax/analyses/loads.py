"""Allowable external force sets (Sec. 3.3, Fig. 5): the largest tripod force in every direction.

For actuator lengths psi and a direction of the tripod force f_T (Eq. 17), the allowable magnitude is the
largest ||f_T|| reached by raising it from zero while (1) every cable stays taut, (2) every actuator stays
in compression and (3) the equilibrium evolves continuously and stays stable. Condition (3) follows the
chosen criterion: ``"exact"`` (the reduced Hessian stays positive definite) or ``"paper"`` (Newton
converges and the equilibrium does not jump, as in the paper). Every direction is solved in one batched
load continuation (:func:`tensejax.solve`); without gravity its smallest increment is set so that the
continuation itself brackets the limit to ``resolution``; with gravity, where the continuation ramps
gravity together with f_T, the magnitude is bisected at full gravity, one batched solve per round.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..engine import batch
from ..engine.batch import DEFAULT_CHUNK
from ..engine.continuation import Options
from ..engine.solution import Status
from ..models.pups3 import Params, warm_start
from . import subject
from .statics import PUPS3, validate_params

#: why the magnitude could not grow further, per :class:`~tensejax.engine.solution.Status`
REASONS = {
    Status.CABLE_SLACK: "cable_slack",
    Status.ACTUATOR_IN_TENSION: "actuator_in_tension",
    Status.UNSTABLE: "unstable",
    Status.FOLD: "no_convergence",
    Status.MAX_STEPS: "no_convergence",
    Status.MAX_TRIPS: "no_convergence",
    Status.JUMP: "jump",
    Status.CONVERGED: "f_max",  # not limited below the largest magnitude searched
}


#: Largest corrector move in q for a continuation step to count as continuous. The engine's default (0.3)
#: lets a large early increment land past a fold on another branch unnoticed (at rho = [2, 2, 2],
#: v1 = -50 deg, v2 = 15 deg it reported 0.304 K instead of the fold at 0.157 K, breaking the threefold
#: symmetry); 0.05 rejects such steps, which then halve, while genuine motion per step stays far smaller.
MAX_CORRECTION = 0.05


def continuation_options(criterion: str, f_max: float, resolution: float, gravity: bool = False) -> Options:
    """Solver options of :func:`allowable_forces`. Without gravity the smallest load-factor increment
    brackets the limit to ``resolution``: continuation stops with the limit in (t, t + dt) f_max,
    dt < 2 min_increment (see :func:`tensejax.engine.continuation.continuation`)."""
    opts = Options(criterion=criterion, max_correction=MAX_CORRECTION, first_pass_trips=0)
    return opts if gravity else opts._replace(min_increment=resolution / (2.0 * f_max))


class AllowableForces(NamedTuple):
    """The allowable set on a grid of directions (Fig. 5).

    v1 (n1,), v2 (n2,): direction angles (Eq. 17), radians; max_force (..., n1, n2): the largest admissible
    ||f_T|| / K, to within ``resolution`` below the limit (leading axes: the configurations of a batch);
    status (..., n1, n2): the
    :class:`~tensejax.engine.solution.Status` that stopped it (``reason`` gives the strings).
    """

    v1: np.ndarray
    v2: np.ndarray
    max_force: np.ndarray
    status: np.ndarray
    criterion: str
    resolution: float
    f_max: float

    @property
    def reason(self) -> np.ndarray:
        """Limiting condition per direction: cable_slack, actuator_in_tension, unstable, no_convergence,
        jump (or f_max when the search range ``f_max`` was not enough)."""
        names = {int(k): v for k, v in REASONS.items()}
        return np.vectorize(lambda s: names.get(int(s), Status(int(s)).name.lower()), otypes=[object])(self.status)

    @property
    def directions(self) -> np.ndarray:
        return direction(*np.meshgrid(self.v1, self.v2, indexing="ij"))


def direction(v1, v2) -> np.ndarray:
    """Unit direction of f_T (Eq. 17): [cos v1 cos v2, sin v1 cos v2, sin v2], shape (..., 3)."""
    v1, v2 = np.broadcast_arrays(np.asarray(v1, dtype=float), np.asarray(v2, dtype=float))
    return np.stack([np.cos(v1) * np.cos(v2), np.sin(v1) * np.cos(v2), np.sin(v2)], axis=-1)


def default_grid(n_v1: int = 72, n_v2: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """The paper's ranges -pi < v1 <= pi, -pi/2 < v2 <= pi/2, uniform, right ends included:
    ``v1 = -pi + (k + 1) 2 pi / n_v1``. With n_v1 a multiple of 12 the grid contains the actuator
    directions -5pi/6, -pi/6, pi/2 and the mirror image of every point about each of them."""
    if n_v1 < 1 or n_v2 < 1:
        raise ValueError(f"n_v1 and n_v2 must be >= 1, got {n_v1}, {n_v2}")
    return (
        -math.pi + (np.arange(n_v1) + 1) * 2 * math.pi / n_v1,
        -math.pi / 2 + (np.arange(n_v2) + 1) * math.pi / n_v2,
    )


def _angles(values, name: str) -> np.ndarray:
    a = np.atleast_1d(np.asarray(values, dtype=float))
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a non-empty 1-D array of finite angles (radians)")
    return a


def direction_grid(v1, v2, n_v1: int, n_v2: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The angles v1, v2 (given, or :func:`default_grid` of n_v1 x n_v2) and their unit directions
    (Eq. 17), one row per pair, v1 major: shape (v1.size * v2.size, 3)."""
    g1, g2 = default_grid(n_v1, n_v2)
    v1 = g1 if v1 is None else _angles(v1, "v1")
    v2 = g2 if v2 is None else _angles(v2, "v2")
    return v1, v2, direction(*np.meshgrid(v1, v2, indexing="ij")).reshape(-1, 3)


def admitted(status, criterion: str) -> np.ndarray:
    """Statuses with a saddle counted as reached (CONVERGED) under the paper's criterion, whose
    condition (3) asks only that Newton converge without a jump (Sec. 3.3); the engine reports such a
    point as SADDLE so that its status never claims stability."""
    status = np.asarray(status)
    return np.where(status == Status.SADDLE, Status.CONVERGED, status) if criterion == "paper" else status


def _solve_all(who, target, params, loads, opts, chunk, progress):
    """(status, load_factor) of the batched continuation for rows ``target`` (N, k) under ``loads`` (leaves with
    leading axis N), in calls of 4 ``batch.RUNNERS`` chunks of ``chunk`` rows (run ``batch.RUNNERS`` at a time),
    so that ``progress(k)`` can be called as they finish."""
    n, step = len(target), 4 * chunk * batch.RUNNERS
    status, t = [], []
    for k in range(0, n, step):
        rows = jax.tree.map(lambda a, k=k: a[k : k + step], loads)
        e = subject.solve(who, target[k : k + step], params, rows, opts, chunk=chunk)
        status.append(admitted(e.status, opts.criterion))
        t.append(np.asarray(e.load_factor))
        if progress is not None:
            progress(min(step, n - k))
    return np.concatenate(status), np.concatenate(t)


def _rounds(f_max: float, resolution: float, one_pass: bool) -> int:
    """Batched solves needed: one continuation, or one at f_max plus bisection."""
    return 1 + (0 if one_pass else math.ceil(math.log2(f_max / resolution)))


def _gravity(params: Params) -> bool:
    return float(params.m) * float(params.g) != 0.0


def limits(who, target, params, loads_of, d, criterion: str, f_max: float, resolution: float, *, one_pass: bool,
           chunk: int = DEFAULT_CHUNK, progress=None):  # fmt: skip
    """The bracketing of the allowable forces (Sec. 3.3) for independent rows of any
    :class:`~tensejax.analyses.subject.Subject` ``who``: inputs ``target`` (N, k) and unit directions ``d`` (N, 3)
    of the force searched, ``loads_of(m, d)`` the rows' loads (leaves with leading axis N) with that force of
    magnitude m (N,) along d on top of the others. Returns (max_force (N,), status (N,)): the largest magnitude
    verified admissible (the limit less than ``resolution`` above it) and the status that stopped it.

    ``one_pass``: the subject's reference problem carries every other load (a structure's is its described
    problem; the 3-PUPS's has no gravity, so it holds without), and one continuation from it to ``f_max`` brackets
    the limit: it stops in (t, t + dt) f_max with dt < 2 min_increment. Else the magnitude is bisected with every
    other load in full, one batched solve per round.

    The rows are solved in the order of the directions' elevation (the z component of ``d``) and the results
    put back in place: a chunk runs as long as its slowest lane, and the continuation's cost follows the
    elevation (the 3-PUPS at rho = (2, 2, 2): folds below, ~60 Newton iterations, slack cables above, ~30), so
    chunks of like rows finish together (the Fig. 5 set: 24 % fewer iterations summed over the chunks' slowest
    lanes than in the grid's order). Each row is computed alone, so the order changes no result."""
    order = np.argsort(np.asarray(d)[:, 2], kind="stable")
    target, d = np.asarray(target)[order], np.asarray(d)[order]
    opts = continuation_options(criterion, f_max, resolution, gravity=not one_pass)
    status, t = _solve_all(who, target, params, loads_of(np.full(len(d), f_max), d), opts, chunk, progress)
    if one_pass:
        found = np.where(status == Status.CONVERGED, 1.0, t) * f_max
    else:
        lo, hi = np.zeros(len(d)), np.full(len(d), f_max)
        for _ in range(_rounds(f_max, resolution, one_pass) - 1):
            mid = 0.5 * (lo + hi)
            s, _ = _solve_all(who, target, params, loads_of(mid, d), opts, chunk, progress)
            ok = s == Status.CONVERGED
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
            status = np.where(ok, status, s)  # the status at hi: the smallest magnitude seen to fail
        found = np.where(status == Status.CONVERGED, f_max, lo)
    back = np.empty_like(order)
    back[order] = np.arange(len(order))
    return found[back], status[back]


def bracket(rho, d, params: Params, criterion: str, f_max: float, resolution: float, chunk: int, progress=None):
    """:func:`limits` of the 3-PUPS's tripod force (magnitudes in units of K) for rows of actuator lengths ``rho``
    (N, 3) and unit directions ``d`` (N, 3), inside the workspace (:func:`in_workspace`): one continuation without
    gravity, bisection at full gravity."""
    K = float(params.K)
    tripod = lambda m, d: (None, (m * K)[:, None] * d)  # noqa: E731
    return limits(PUPS3, rho, params, tripod, d, criterion, f_max, resolution, one_pass=not _gravity(params),
                  chunk=chunk, progress=progress)  # fmt: skip


def in_workspace(rho, params: Params) -> np.ndarray:
    """Whether each row of ``rho`` (N, 3) has an unloaded equilibrium (rho_i > 0, S1 > 0, Eq. 25)."""
    return np.asarray(jax.vmap(warm_start, (0, None))(jnp.asarray(rho, dtype=float), params)[1])


def validate_search(criterion: str, f_max: float, resolution: float) -> None:
    """Raise ValueError for an unknown criterion or an unusable search range."""
    if criterion not in ("exact", "paper"):
        raise ValueError(f"criterion must be 'exact' or 'paper', got {criterion!r}")
    if not (math.isfinite(f_max) and f_max > 0 and math.isfinite(resolution) and 0 < resolution < f_max):
        raise ValueError(f"need 0 < resolution < f_max, both finite; got resolution={resolution}, f_max={f_max}")


def allowable_forces(
    rho=(2.0, 2.0, 2.0),
    params: Params = Params(),
    *,
    v1=None,
    v2=None,
    n_v1: int = 72,
    n_v2: int = 36,
    criterion: str = "exact",
    f_max: float = 10.0,
    resolution: float = 1e-4,
    chunk: int = DEFAULT_CHUNK,
    progress: Callable[[int], None] | None = None,
) -> AllowableForces:
    """The allowable set of tripod forces (Sec. 3.3) at actuator lengths ``rho`` on a grid of directions.

    rho: (3,), or (..., 3) for many configurations in one batch (every configuration times every
    direction is one row of the same batched solves); ``max_force`` and ``status`` then have shape
    (..., n1, n2). One configuration outside the workspace raises ValueError; in a batch such a
    configuration gets NaN and Status.OUTSIDE_WORKSPACE without disturbing the others.
    v1, v2: 1-D arrays of angles (Eq. 17; default :func:`default_grid` of ``n_v1`` x ``n_v2``).
    criterion: ``"exact"`` or ``"paper"`` for condition (3). f_max: largest ||f_T||/K searched.
    resolution: bracket width on ||f_T||/K; ``max_force`` is the largest magnitude verified admissible,
    the limit lies less than ``resolution`` above it. Gravity (``params.m > 0``) acts in full while f_T
    is bisected. ``progress(k)`` is called after every k rows of every batched round
    (``progress_total`` gives the total).
    """
    params = validate_params(params)
    rho = np.asarray(rho, dtype=float)
    if rho.ndim == 0 or rho.shape[-1] != 3:
        raise ValueError(f"rho must have 3 actuator lengths (shape (..., 3)), got shape {rho.shape}")
    validate_search(criterion, f_max, resolution)
    v1, v2, d = direction_grid(v1, v2, n_v1, n_v2)
    shape = rho.shape[:-1] + (v1.size, v2.size)
    configs = rho.reshape(-1, 3)
    inside = in_workspace(configs, params)
    if rho.ndim == 1 and not inside[0]:
        raise ValueError(f"rho={rho.tolist()} is outside the workspace (no unloaded equilibrium, Eq. 25)")
    inner = configs[inside]
    rows = np.repeat(inner, len(d), axis=0), np.tile(d, (len(inner), 1))
    lo = np.full((len(configs), len(d)), np.nan)
    status = np.full((len(configs), len(d)), int(Status.OUTSIDE_WORKSPACE))
    if len(inner):
        found, why = bracket(*rows, params, criterion, f_max, resolution, chunk, progress)
        lo[inside], status[inside] = found.reshape(-1, len(d)), why.reshape(-1, len(d))
    return AllowableForces(v1, v2, lo.reshape(shape), status.reshape(shape), criterion, resolution, f_max)


DOWN = np.array([0.0, 0.0, -1.0])  #: straight down: the direction of a payload's weight


def progress_total(n_directions: int, params: Params = Params(), f_max: float = 10.0, resolution: float = 1e-4):
    """How many direction-solves :func:`allowable_forces` reports through ``progress``."""
    return n_directions * _rounds(f_max, resolution, not _gravity(params))


__all__ = [
    "DOWN",
    "MAX_CORRECTION",
    "REASONS",
    "AllowableForces",
    "allowable_forces",
    "bracket",
    "in_workspace",
    "limits",
    "validate_search",
    "continuation_options",
    "default_grid",
    "direction",
    "progress_total",
]
