"""Gradient-based design of the 3-PUPS: spring stiffnesses, cable length and mass, by implicit differentiation.
The design layer: its objectives (:mod:`~tensejax.design.objectives`), feasible sets
(:mod:`~tensejax.design.feasible`) and the Pareto front of workspace against stiffness
(:mod:`~tensejax.design.tradeoff`, :mod:`~tensejax.design.front`) are its submodules.

The design variables form a pytree (:class:`Design`). Every objective is a pure function of it that runs
the batched, differentiable engine (``tensejax.inverse`` for a pose, then the exact compliance of
``tensejax.stiffness``), so ``jax.grad`` of an objective is the implicit-function-theorem gradient of the
equilibria (Eq. 14) it depends on; no finite differences.

Physics that decides which problems are meaningful: with zero-free-length springs (Eq. 12) and neither
gravity nor loads, the equilibrium does not depend on K and the stiffness normalised by K (Eq. 18) is a
constant of the geometry. Absolute stiffness scales with the springs, so "stiffer" needs a budget, and
the spring constants matter otherwise only through m g / K, external loads and the ratio of the base and
transversal springs (Sec. 2 chooses sqrt(3)/3 so that base springs and cables have equal lengths).

Points of a batch whose equilibrium fails (status != CONVERGED) are masked out of objective and gradient
(``jnp.where`` on the status; the engine's failed points contribute zero, never NaN, to a gradient) and
counted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..analyses.statics import inverse
from ..engine.batch import jit
from ..engine.continuation import Options
from ..models.pups3 import SQRT3, Params
from ..models.pups3_closed import HOME
from .objectives import PoseAnalysis, load_margin, pose_analysis, pose_grid, smooth_min_stiffness, target_error

OPTIONS = Options(tol=1e-12)  # tight: central differences of the objectives check the gradients to 1e-6


class Design(NamedTuple):
    """Design variables (a pytree; every leaf differentiable).

    K: transversal spring stiffness. K_base: base spring stiffness (the paper: sqrt(3) K / 3).
    L: cable length. m: mass of each actuator sleeve and core.
    """

    K: jax.Array = 1.0
    K_base: jax.Array = SQRT3 / 3.0
    L: jax.Array = Params().L
    m: jax.Array = 0.02 / 9.81

    def params(self, g: float = 9.81) -> Params:
        return Params(K=self.K, L=self.L, m=self.m, g=g, base_ratio=self.K_base / self.K)


PAPER = Design()


class Bounds(NamedTuple):
    """Feasible set: total spring stiffness 3 (K + K_base) <= budget (the paper's design spends
    3 (1 + sqrt(3)/3)), each spring family >= k_min, and L_min <= L <= L_max."""

    budget: float = 3.0 * (1.0 + SQRT3 / 3.0)
    k_min: float = 0.05
    L_min: float = 0.5
    L_max: float = 1.0


def project(design: Design, bounds: Bounds) -> Design:
    """Euclidean projection of (K, K_base) onto {K, K_base >= k_min, 3 (K + K_base) <= budget} and
    clipping of L to [L_min, L_max]; m is left as it is."""
    cap = bounds.budget / 3.0
    K = jnp.maximum(design.K, bounds.k_min)
    Kb = jnp.maximum(design.K_base, bounds.k_min)
    excess = jnp.maximum(K + Kb - cap, 0.0) / 2.0
    K, Kb = K - excess, Kb - excess
    K, Kb = jnp.where(Kb < bounds.k_min, cap - bounds.k_min, K), jnp.maximum(Kb, bounds.k_min)
    K, Kb = jnp.maximum(K, bounds.k_min), jnp.where(K < bounds.k_min, cap - bounds.k_min, Kb)
    return design._replace(K=K, K_base=Kb, L=jnp.clip(design.L, bounds.L_min, bounds.L_max))


def constraint_report(design: Design, bounds: Bounds) -> dict:
    """Each constraint with its value, bound and whether it holds (to 1e-9 relative)."""
    tol = 1e-9
    total = 3.0 * (float(design.K) + float(design.K_base))
    rows = {
        "total_spring_stiffness": (total, "<=", bounds.budget, total <= bounds.budget * (1 + tol)),
        "K": (float(design.K), ">=", bounds.k_min, float(design.K) >= bounds.k_min * (1 - tol)),
        "K_base": (float(design.K_base), ">=", bounds.k_min, float(design.K_base) >= bounds.k_min * (1 - tol)),
        "L_min": (float(design.L), ">=", bounds.L_min, float(design.L) >= bounds.L_min * (1 - tol)),
        "L_max": (float(design.L), "<=", bounds.L_max, float(design.L) <= bounds.L_max * (1 + tol)),
    }
    return {k: {"value": v, "sense": s, "bound": b, "satisfied": bool(ok)} for k, (v, s, b, ok) in rows.items()}


# --- building blocks ------------------------------------------------------------------------------


_summary = jit(pose_analysis)


def analyse(design: Design, poses, tripod, *, g: float = 9.81, options: Options = OPTIONS) -> PoseAnalysis:
    """Equilibria holding the effector at ``poses`` (N, 3) under gravity and the tripod forces (N, 3): the
    inverse problem (Sec. 3.2), then :func:`tensejax.objectives.pose_analysis`."""
    return pose_analysis(design, poses, tripod, inverse(poses, design.params(g), tripod=tripod, options=options), g=g)


# --- problems -------------------------------------------------------------------------------------


class Problem(NamedTuple):
    """A design problem: the question, the poses and loads it looks at, the objective (a function of
    their :class:`PoseAnalysis`), its sense, the free variables, the feasible set and the optimiser."""

    name: str
    question: str
    sense: str  # "max" or "min"
    poses: jax.Array  # (N, 3)
    tripod: jax.Array  # (N, 3)
    objective: Callable  # PoseAnalysis -> scalar
    optimiser: str  # "adam" or "lbfgs"
    learning_rate: float = 0.05
    free: tuple[str, ...] = ("K", "K_base", "L")
    initial: Design = PAPER
    bounds: Bounds = Bounds()


OBJECTIVES = ("stiffness", "target", "load")


def problem(name: str = "stiffness", *, grid: int = 8, target=(0.5, 0.5, 2.4), load: float = 0.4) -> Problem:
    """One of :data:`OBJECTIVES`. ``grid``: poses per side for ``stiffness``; ``target``: node C1 stiffness
    along X, Y, Z for ``target``; ``load``: downward tripod force for ``load`` (units of the paper's K)."""
    home = jnp.asarray([HOME])
    if name == "stiffness":
        poses = pose_grid(grid).reshape(-1, 3)
        question = (
            "How should a fixed budget of spring stiffness be split between base and transversal springs, and how "
            f"long should the cables be, so that the least stiff node and axis over a {grid}x{grid} grid of poses "
            "(|x|, |y| <= 0.3 at z = 2) is as stiff as possible under gravity (m g = 0.02)?"
        )
        return Problem(name, question, "max", poses, jnp.zeros_like(poses), smooth_min_stiffness, "adam")
    if name == "target":
        if len(target) != 3 or not all(np.isfinite(target)) or min(target) <= 0:
            raise ValueError(f"target must be three positive stiffnesses (X, Y, Z), got {target}")
        question = (
            f"Which spring constants and cable length give node C1 the stiffness {tuple(float(t) for t in target)} "
            "along X, Y, Z at the home pose under gravity (a compliant mechanism tuned for contact)?"
        )
        return Problem(name, question, "min", home, jnp.zeros((1, 3)), lambda a: target_error(a, target), "lbfgs")
    if name == "load":
        if not np.isfinite(load) or load < 0:
            raise ValueError(f"load must be a finite force >= 0, got {load}")
        question = (
            "How should the spring budget and the cable length be chosen so that the mechanism holding the home "
            f"pose under a downward tripod load of {load} keeps the largest stability margin (smallest reduced-"
            "Hessian eigenvalue), i.e. can take the most extra load before it collapses?"
        )
        return Problem(name, question, "max", home, jnp.asarray([[0.0, 0.0, -load]]), load_margin, "adam", 0.02)
    raise ValueError(f"unknown objective {name!r}; choose one of {', '.join(OBJECTIVES)}")


# --- evaluation, gradient check, optimisation, verification -----------------------------------------


def _solved(design, poses, tripod):  # in the engine's chunked program, whatever the number of poses
    return inverse(poses, design.params(9.81), tripod=tripod, options=OPTIONS)


def _linearise(design, poses, tripod):
    """The analysis and its pullback (a pytree, returned from jit): one program per pose-batch shape, shared
    by every objective, on the equilibria of :func:`_solved`."""
    return _pullback(design, poses, tripod, _solved(design, poses, tripod))


@jit
def _pullback(design, poses, tripod, eq):
    def f(d):
        a = pose_analysis(d, poses, tripod, eq)
        return (a.stiffness, a.margin), a.converged

    out, pullback, converged = jax.vjp(f, design, has_aux=True)
    return out, pullback, converged


@jit
def _pull(pullback, cotangent):
    return pullback(cotangent)[0]


def _as_design(design: Design) -> Design:
    return Design(*(jnp.asarray(v, dtype=float) for v in design))


def evaluate(problem: Problem, design: Design):
    """(objective, failed points, gradient as a Design) by implicit differentiation of every equilibrium:
    the objective couples the poses (a soft-min), so its cotangent goes back through one pullback of all
    of them (the engine is batched and shardable with its derivatives: no chunking here)."""
    (k, margin), pullback, converged = _linearise(_as_design(design), problem.poses, problem.tripod)
    obj = lambda k, m: problem.objective(PoseAnalysis(k, m, converged))  # noqa: E731
    value, cotangent = jax.value_and_grad(obj, argnums=(0, 1))(k, margin)
    return value, jnp.sum(~converged), _pull(pullback, cotangent)


def analysis(problem: Problem, design: Design) -> PoseAnalysis:
    """The :class:`PoseAnalysis` of ``problem``'s poses at ``design``, solved without differentiation."""
    d = _as_design(design)
    return _summary(d, problem.poses, problem.tripod, _solved(d, problem.poses, problem.tripod))


def gradient_check(problem: Problem, design: Design, rel_step: float = 1e-4) -> dict:
    """Implicit gradient against central finite differences of the objective, one free variable at a time
    (step ``rel_step * max(|v|, 1)``; the solves are converged to 1e-12 so the difference quotient is good
    to ~1e-8): returns both gradients and the relative error |g - g_fd| / |g_fd|."""
    _, _, grad = evaluate(problem, design)
    fd = {}
    for k in problem.free:
        v = float(getattr(design, k))
        h = rel_step * max(abs(v), 1.0)
        plus = float(evaluate(problem, design._replace(**{k: v + h}))[0])
        minus = float(evaluate(problem, design._replace(**{k: v - h}))[0])
        fd[k] = (plus - minus) / (2 * h)
    g = np.array([float(getattr(grad, k)) for k in problem.free])
    gfd = np.array([fd[k] for k in problem.free])
    return {
        "implicit": dict(zip(problem.free, g.tolist(), strict=True)),
        "finite_difference": fd,
        "rel_error": float(np.linalg.norm(g - gfd) / np.linalg.norm(gfd)),
    }


def _free(problem: Problem, design: Design) -> dict:
    return {k: jnp.asarray(getattr(design, k), dtype=float) for k in problem.free}


def optimise(problem: Problem, steps: int, *, progress=None) -> dict:
    """``steps`` iterations from the projected initial design: Adam followed by projection onto the
    feasible set, or L-BFGS (``optax.scale_by_lbfgs``) with a backtracking (Armijo) line search on the
    projected path. A step whose objective or gradient is not finite is rejected (the design
    stays) and counted. Returns the history and the best design reached (Adam need not end on its best)."""
    sign = -1.0 if problem.sense == "max" else 1.0
    design = project(problem.initial, problem.bounds)

    def at(design):
        value, failed, grad = evaluate(problem, design)
        g = {k: sign * getattr(grad, k) for k in problem.free}
        finite = bool(jnp.isfinite(value)) and all(bool(jnp.isfinite(v)) for v in g.values())
        return sign * float(value), int(failed), g, finite

    opt = optax.scale_by_lbfgs() if problem.optimiser == "lbfgs" else optax.adam(problem.learning_rate)
    free = _free(problem, design)
    state = opt.init(free)
    loss, failed, grad, finite = at(design)
    history, rejected = [], 0
    t0 = time.perf_counter()

    def record(step):
        history.append(
            {
                "step": step,
                "objective": sign * loss,
                "failed_points": failed,
                "design": {k: float(getattr(design, k)) for k in problem.free},
                "seconds": time.perf_counter() - t0,
            }
        )

    record(0)
    for step in range(1, steps + 1):
        updates, state = opt.update(grad, state, _free(problem, design))
        if problem.optimiser == "lbfgs":
            slope = sum(float(grad[k] * updates[k]) for k in problem.free)
            for t in 0.5 ** np.arange(12):
                trial = _move(problem, design, updates, -t)
                tl, tf, tg, tok = at(trial)
                if tok and tl <= loss - 1e-4 * t * slope:
                    break
            else:
                tok = False  # no step length gave sufficient decrease: reject the step, keep the design
        else:
            trial = _move(problem, design, updates, 1.0)
            tl, tf, tg, tok = at(trial)
        if tok:
            design, loss, failed, grad = trial, tl, tf, tg
        else:
            rejected += 1
        record(step)
        if progress is not None:
            progress.update(1)
    best = min(history, key=lambda h: sign * h["objective"])
    return {"history": history, "rejected_steps": rejected, "final": design._replace(**best["design"])}


def _move(problem: Problem, design: Design, updates: dict, t: float) -> Design:
    """The projection onto the feasible set of design + t * updates."""
    moved = {k: getattr(design, k) + t * updates[k] for k in problem.free}
    return project(design._replace(**moved), problem.bounds)


def verify(problem: Problem, design: Design) -> dict:
    """Re-solve at ``design`` from scratch, without differentiation: objective, failed points, constraints."""
    a = analysis(problem, design)
    failed = int(jnp.sum(~a.converged))
    constraints = constraint_report(design, problem.bounds)
    return {
        "objective": float(problem.objective(a)),
        "failed_points": failed,
        "all_converged": failed == 0,
        "min_stiffness": float(jnp.min(jnp.where(a.converged[:, None, None], a.stiffness, jnp.inf))),
        "min_margin": float(jnp.min(jnp.where(a.converged, a.margin, jnp.inf))),
        "constraints": constraints,
        "constraints_satisfied": all(c["satisfied"] for c in constraints.values()),
    }


def design_dict(design: Design) -> dict:
    return {k: float(v) for k, v in design._asdict().items()} | {"base_ratio": float(design.K_base / design.K)}


def run(problem: Problem, steps: int, *, check: bool = True, progress=None) -> dict:
    """Check the gradient at the initial design against central differences, optimise, verify the optimum
    by a fresh solve; the dictionary behind ``tensejax design --json``."""
    initial = project(problem.initial, problem.bounds)
    check_result = gradient_check(problem, initial) if check else None
    result = optimise(problem, steps, progress=progress)
    final = result["final"]
    verified = verify(problem, final)
    return {
        "objective": problem.name,
        "question": problem.question,
        "sense": problem.sense,
        "objective_initial": result["history"][0]["objective"],
        "objective_final": verified["objective"],
        "design": {"initial": design_dict(initial), "final": design_dict(final)},
        "free": list(problem.free),
        "optimiser": problem.optimiser,
        "gradient_check_rel_error": None if check_result is None else check_result["rel_error"],
        "gradient_check": check_result,
        "verification": verified,
        "rejected_steps": result["rejected_steps"],
        "history": result["history"],
    }
