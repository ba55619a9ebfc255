"""The Pareto front of usable workspace volume V_h against the smallest stiffness S over it
(:mod:`tensejax.tradeoff`: the objectives and the feasible set), from a batch of weighted Chebyshev problems
(:func:`tensejax.tradeoff.scalarised`), one per weight w in (0, 1) and start: every (weight, start) pair is
one row of one batch, all rows advanced together by projected gradient ascent (projection on the feasible
set by Dykstra's alternating projections, exact for an intersection of half-spaces). Each row's gradient
comes from implicit differentiation of every equilibrium (Eq. 14); the designs found are verified by fresh
solves.
"""

from __future__ import annotations

import itertools
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..analyses import workspace
from ..analyses.statics import solve
from ..engine.batch import jit
from ..models.pups3 import SQRT3, Params
from . import OPTIONS, feasible
from .tradeoff import VARIABLES, Limits, Setup, analyse, constraints, grid_points, scalarised, summary

# Starts spread over L and the spring split (the paper's design itself folds under gravity at 6 of the 15
# grid points of its usable workspace): the paper's springs and L with a shorter range, a compact design with
# longer cables, and soft base springs with short cables over the paper's range.
STARTS = np.array(
    [[1.0, SQRT3 / 3.0, Params().L, 1.25, 2.5], [1.0, SQRT3 / 3.0, 0.9, 1.2, 2.0], [1.35, 0.22, 0.5, 1.5, 3.0]]
)
# The optimiser's solves resolve a fold to 1e-2 of the gravity load (design.OPTIONS: 1e-4, ~220 trips
# instead of ~120): whether the full load is reached is all the objective needs. Verification re-solves
# with design.OPTIONS.
FAST = OPTIONS._replace(min_increment=1e-2)


def _objective(x, weight, setup: Setup, eq):
    """The sum over rows of :func:`scalarised`, and the rows' parts (for ``jax.value_and_grad``)."""
    log_v, log_s, failed, _, _ = summary(x, setup, eq)
    f = scalarised(log_v, log_s, weight, setup)
    return jnp.sum(jnp.where(jnp.isfinite(f), f, 0.0)), (f, log_v, log_s, failed)


@jit(static_argnums=2)
def _gradient(x, weight, setup: Setup, eq):
    (_, parts), grad = jax.value_and_grad(_objective, has_aux=True)(x, weight, setup, eq)
    return parts, grad


def _evaluate(x, weight, setup: Setup):
    """Each row's weighted objective, its parts and its gradient (rows are independent, so the gradient of
    the sum is the gradient of each row's objective): the equilibria with the optimiser's options
    (``FAST``) in the engine's chunked program, then one program for the objective and its gradient."""
    rho, params, _ = grid_points(x, setup)
    return _gradient(x, weight, setup, solve(rho, params, options=FAST))


# --- the front ------------------------------------------------------------------------------------


def ascend(x, weight, steps: int, setup: Setup, limits: Limits, *, step0: float = 0.05, progress=None):
    """Rows x (n, 5) with weights (n,), all advanced together by projected gradient ascent with a step
    length per row: a trial x' = P(x + a g) (P the projection on the feasible set) is accepted when it
    gains at least 1e-4 g . (x' - x) (Armijo along the projected path); a grows by 1.5 after an accepted
    trial and halves after a rejected one. One batched evaluation per step. Returns the final rows, their
    objectives, (log V_h, log S) and gradients, and each row's objective history."""
    x = np.array(x, dtype=float)
    (f, log_v, log_s, _), grad = _evaluate(x, weight, setup)
    f, log_v, log_s, grad = (np.array(a) for a in (f, log_v, log_s, grad))
    a = np.full(len(x), step0)
    history = [f.copy()]
    for _ in range(steps):
        trial = feasible.project(x + a[:, None] * grad, constraints(limits))
        (tf, tv, ts, _), tg = _evaluate(trial, weight, setup)
        tf, tv, ts, tg = (np.asarray(a) for a in (tf, tv, ts, tg))
        gain = np.sum(grad * (trial - x), axis=1)
        keep = np.isfinite(tf) & np.all(np.isfinite(tg), axis=1) & (tf >= f + 1e-4 * gain)
        x[keep], f[keep], log_v[keep], log_s[keep], grad[keep] = trial[keep], tf[keep], tv[keep], ts[keep], tg[keep]
        a = np.where(keep, 1.5 * a, 0.5 * a)
        history.append(f.copy())
        if progress is not None:
            progress(1)
    return x, f, (log_v, log_s), grad, np.array(history)


def optimise(weights, starts, steps: int, setup: Setup, limits: Limits, *, progress=None):
    """Every (weight, start) pair as one row of one batch: ``steps // 2`` steps of :func:`ascend`; then each
    weight's worst row restarts from the best design any row has reached for that weight (the designs of
    neighbouring weights help each other across folds that block a path), and the rest of the steps.
    Returns the rows (weight index, start index; -1 for a restarted row), final designs, objectives,
    (log V_h, log S), gradients and each row's history."""
    weights = np.asarray(weights, dtype=float)
    starts = feasible.project(np.atleast_2d(starts), constraints(limits))
    rows = list(itertools.product(range(len(weights)), range(len(starts))))
    w = np.array([weights[i] for i, _ in rows])
    x, f, (log_v, log_s), _, first = ascend(
        [starts[j] for _, j in rows], w, steps // 2, setup, limits, progress=progress
    )
    # every design reached, under every weight (its objectives do not depend on the weight: no new solve)
    f_all = np.asarray(scalarised(log_v[:, None], log_s[:, None], weights[None, :], setup))
    f_all = np.where(np.isfinite(f_all), f_all, -np.inf)
    for i in range(len(weights)):
        mine = [r for r, (wi, _) in enumerate(rows) if wi == i]
        worst, donor = min(mine, key=lambda r: f[r]), int(np.argmax(f_all[:, i]))
        if f_all[donor, i] > f[worst] and donor not in mine:
            x[worst], rows[worst] = x[donor], (i, -1)
    x, f, logs, grad, second = ascend(x, w, steps - steps // 2, setup, limits, progress=progress)
    return rows, x, f, logs, grad, np.concatenate([first, second[1:]])


def verify(x, setup: Setup, limits: Limits) -> list[dict]:
    """Re-solve designs x (n, 5) from scratch without differentiation and the full solver options: V_h
    with slices of 0.01, the whole workspace's volume, S (soft) and the hard minimum over the grid points
    above the clearance, failed points, each constraint; and S and the failed points on the refined grid
    of 2 n - 1 points per side (the old points and the midpoints between them), where folds between the
    optimiser's grid points show (an optimum often lies against one)."""
    fine = setup._replace(dz=0.01)
    log_v, log_s, failed, k, w = (np.asarray(a) for a in analyse(jnp.asarray(x), fine))
    refined = fine._replace(grid=2 * setup.grid - 1)
    _, log_s_refined, failed_refined, _, _ = (np.asarray(a) for a in analyse(jnp.asarray(x), refined))
    out = []
    for i, xi in enumerate(x):
        r = workspace.Range(*xi[2:])
        cons = feasible.report(xi, constraints(limits))
        out.append(
            {
                "usable_volume": float(np.exp(log_v[i])),
                "volume": workspace.volume(r)["volume"],
                "min_stiffness": float(np.exp(log_s[i])),
                "min_stiffness_hard": float(k[i][w[i] > 0].min()) if np.any(w[i] > 0) else 0.0,
                "failed_points": int(failed[i]),
                "refined_grid": {
                    "grid": refined.grid,
                    "min_stiffness": float(np.exp(log_s_refined[i])),
                    "failed_points": int(failed_refined[i]),
                },
                "constraints": cons,
                "constraints_satisfied": all(c["satisfied"] for c in cons.values()),
            }
        )
    return out


def non_dominated(points: np.ndarray) -> np.ndarray:
    """Mask of the rows of points (n, 2) that no other row beats in both (maximised) columns."""
    p = np.asarray(points)
    better = np.all(p[None, :, :] >= p[:, None, :], axis=-1) & np.any(p[None, :, :] > p[:, None, :], axis=-1)
    return ~np.any(better, axis=1)


def default_weights(n: int = 12) -> np.ndarray:
    """n weights w of log S spread over [0.05, 0.95]."""
    return np.linspace(0.05, 0.95, n)


def pareto(
    weights=None,
    starts=None,
    *,
    steps: int = 40,
    setup: Setup = Setup(),
    limits: Limits = Limits(),
    progress=None,
) -> dict:
    """The front of usable workspace volume against the smallest stiffness over it (the module docstring):
    every weight from every start in one batch, the best start kept per weight, each kept design verified by
    a fresh solve, its first-order conditions checked, the starts compared (``starts_agree``: objectives
    within 1e-3 and designs within 1e-2), and the non-dominated designs sorted by volume; the dictionary
    behind ``tensejax design --objective pareto --json``."""
    setup = setup._replace(z_top=max(setup.z_top, limits.rho_hi + 1.0))
    weights = default_weights() if weights is None else np.asarray(weights, dtype=float)
    if weights.ndim != 1 or len(weights) < 1 or np.any((weights <= 0) | (weights >= 1)):
        raise ValueError(f"weights must lie strictly between 0 and 1, got {weights}")
    starts = STARTS if starts is None else np.atleast_2d(np.asarray(starts, dtype=float))
    if starts.shape[1:] != (5,) or not np.all(np.isfinite(starts)):
        raise ValueError(f"starts must be finite rows (K, K_base, L, rho_min, rho_max), got shape {starts.shape}")
    t0 = time.perf_counter()
    rows, x, f, (log_v, log_s), grad, history = optimise(weights, starts, steps, setup, limits, progress=progress)
    w_rows = np.array([weights[i] for i, _ in rows])
    # which optima a fold holds: a step of 1e-3 up the gradient (projected) makes a usable point fold
    unit = grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-300)
    probe = feasible.project(x + 1e-3 * unit, constraints(limits))
    folds = np.asarray(_evaluate(probe, w_rows, setup)[0][3]) > 0
    designs = []
    for i, w in enumerate(weights):
        mine = [r for r, (wi, _) in enumerate(rows) if wi == i]
        best = max(mine, key=lambda r: f[r] if np.isfinite(f[r]) else -np.inf)
        agree = all(
            abs(f[r] - f[best]) <= 1e-3 * max(1.0, abs(f[best])) and np.allclose(x[r], x[best], rtol=1e-2, atol=1e-2)
            for r in mine
        )
        volume, stiff = float(np.exp(log_v[best])), float(np.exp(log_s[best]))
        designs.append(
            {
                "weight": float(w),
                "variables": dict(zip(VARIABLES, x[best].tolist(), strict=True)),
                "objectives": {"usable_volume": volume, "min_stiffness": stiff},
                "start": rows[best][1],
                "starts_agree": bool(agree),
                "starts": [{"start": rows[r][1], "objective": float(f[r]), "variables": x[r].tolist()} for r in mine],
                "optimality": feasible.optimality(x[best], grad[best], constraints(limits))
                | {"fold_limit_active": bool(folds[best])},
                "history": history[:, best].tolist(),
            }
        )
    checks = verify(np.array([list(d["variables"].values()) for d in designs]), setup, limits)
    for d, c in zip(designs, checks, strict=True):
        d["verification"] = c
    objs = np.array([[d["verification"]["usable_volume"], d["verification"]["min_stiffness"]] for d in designs])
    keep = non_dominated(objs)
    front = []
    for d, k in sorted(zip(designs, keep, strict=True), key=lambda p: p[0]["verification"]["usable_volume"]):
        same = front and np.allclose(list(front[-1]["variables"].values()), list(d["variables"].values()), atol=1e-6)
        if k and not same:  # weights that reach the same design count once
            front.append(d)
    s_front = [d["verification"]["min_stiffness"] for d in front]
    return {
        "objective": "pareto",
        "question": "Which cable lengths, springs and actuator ranges trade the usable workspace (the Cartesian "
        f"workspace above z = {setup.clearance:g}) against the smallest stiffness over it under gravity (m g = "
        f"{setup.m * setup.g:.3g}), within the spring budget, the stroke rho_max <= {limits.stroke:g} rho_min and "
        f"rho in [{limits.rho_lo:g}, {limits.rho_hi:g}]?",
        "variables": list(VARIABLES),
        "setup": setup._asdict(),
        "limits": limits._asdict(),
        "designs": designs,
        "front": front,
        "non_dominated": len(front),
        "front_monotone": bool(np.all(np.diff(s_front) < 0)),
        "starts_disagree": [d["weight"] for d in designs if not d["starts_agree"]],
        "fold_between_grid_points": [d["weight"] for d in front if d["verification"]["refined_grid"]["failed_points"]],
        "all_verified": all(
            d["verification"]["constraints_satisfied"] and d["verification"]["failed_points"] == 0 for d in front
        ),  # fmt: skip
        "seconds": time.perf_counter() - t0,
    }
