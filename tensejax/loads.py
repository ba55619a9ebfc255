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

import numpy as np

from .batch import DEFAULT_CHUNK
from .equilibrium import Options, Status
from .mechanisms.pups3 import Params, warm_start
from .statics import solve, validate_params

#: why the magnitude could not grow further, per :class:`~tensejax.equilibrium.Status`
REASONS = {
    Status.CABLE_SLACK: "cable_slack",
    Status.ACTUATOR_IN_TENSION: "actuator_in_tension",
    Status.UNSTABLE: "unstable",
    Status.FOLD: "no_convergence",
    Status.MAX_STEPS: "no_convergence",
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
    dt < 2 min_increment (see :func:`tensejax.equilibrium.continuation`)."""
    opts = Options(criterion=criterion, max_correction=MAX_CORRECTION)
    return opts if gravity else opts._replace(min_increment=resolution / (2.0 * f_max))


class AllowableForces(NamedTuple):
    """The allowable set on a grid of directions (Fig. 5).

    v1 (n1,), v2 (n2,): direction angles (Eq. 17), radians; max_force (n1, n2): the largest admissible
    ||f_T|| / K, to within ``resolution`` below the limit; status (n1, n2): the
    :class:`~tensejax.equilibrium.Status` that stopped it (``reason`` gives the strings).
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


def _solve_all(rho, params, tripod, opts, chunk, progress):
    """(status, load_factor) of the batched continuation for every row of ``tripod`` (N, 3), in equal
    chunks (one compilation) so that ``progress(k)`` can be called as chunks finish."""
    n = tripod.shape[0]
    size = math.ceil(n / math.ceil(n / chunk))
    padded = np.concatenate([tripod, np.zeros((-n % size, 3))])
    status, t = [], []
    for k in range(0, padded.shape[0], size):
        e = solve(rho, params, tripod=padded[k : k + size], options=opts, chunk=size)
        status.append(np.asarray(e.status))
        t.append(np.asarray(e.load_factor))
        if progress is not None:
            progress(min(size, n - k))
    return np.concatenate(status)[:n], np.concatenate(t)[:n]


def _rounds(f_max: float, resolution: float, gravity: bool) -> int:
    """Batched solves needed: one continuation without gravity, else one at f_max plus bisection."""
    return 1 + (math.ceil(math.log2(f_max / resolution)) if gravity else 0)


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

    v1, v2: 1-D arrays of angles (Eq. 17; default :func:`default_grid` of ``n_v1`` x ``n_v2``).
    criterion: ``"exact"`` or ``"paper"`` for condition (3). f_max: largest ||f_T||/K searched.
    resolution: bracket width on ||f_T||/K; ``max_force`` is the largest magnitude verified admissible,
    the limit lies less than ``resolution`` above it. Gravity (``params.m > 0``) acts in full while f_T
    is bisected. ``progress(k)`` is called after every k directions of every batched round
    (``progress_total`` gives the total).
    """
    params = validate_params(params)
    rho = np.asarray(rho, dtype=float)
    if rho.shape != (3,):
        raise ValueError(f"rho must have 3 actuator lengths, got shape {rho.shape}")
    if criterion not in ("exact", "paper"):
        raise ValueError(f"criterion must be 'exact' or 'paper', got {criterion!r}")
    if not (math.isfinite(f_max) and f_max > 0 and math.isfinite(resolution) and 0 < resolution < f_max):
        raise ValueError(f"need 0 < resolution < f_max, both finite; got resolution={resolution}, f_max={f_max}")
    g1, g2 = default_grid(n_v1, n_v2)
    v1 = g1 if v1 is None else _angles(v1, "v1")
    v2 = g2 if v2 is None else _angles(v2, "v2")
    shape = (v1.size, v2.size)
    d = direction(*np.meshgrid(v1, v2, indexing="ij")).reshape(-1, 3)
    K = float(params.K)
    if not bool(warm_start(rho, params)[1]):
        raise ValueError(f"rho={rho.tolist()} is outside the workspace (no unloaded equilibrium, Eq. 25)")

    gravity = float(params.m) * float(params.g) != 0.0
    opts = continuation_options(criterion, f_max, resolution, gravity)
    if not gravity:
        status, t = _solve_all(rho, params, f_max * K * d, opts, chunk, progress)
        lo = np.where(status == Status.CONVERGED, 1.0, t) * f_max
    else:
        status, _ = _solve_all(rho, params, f_max * K * d, opts, chunk, progress)
        lo, hi = np.zeros(len(d)), np.full(len(d), f_max)
        for _ in range(_rounds(f_max, resolution, gravity) - 1):
            mid = 0.5 * (lo + hi)
            s, _ = _solve_all(rho, params, (mid * K)[:, None] * d, opts, chunk, progress)
            ok = s == Status.CONVERGED
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
            status = np.where(ok, status, s)  # the status at hi: the smallest magnitude seen to fail
        lo = np.where(status == Status.CONVERGED, f_max, lo)
    return AllowableForces(v1, v2, lo.reshape(shape), status.reshape(shape), criterion, resolution, f_max)


def progress_total(n_directions: int, params: Params = Params(), f_max: float = 10.0, resolution: float = 1e-4):
    """How many direction-solves :func:`allowable_forces` reports through ``progress``."""
    return n_directions * _rounds(f_max, resolution, float(params.m) * float(params.g) != 0.0)


__all__ = [
    "MAX_CORRECTION",
    "REASONS",
    "AllowableForces",
    "allowable_forces",
    "continuation_options",
    "default_grid",
    "direction",
    "progress_total",
]
