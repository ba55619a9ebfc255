"""A linear feasible set A x <= b of design variables: Euclidean projection on it, the value of each
constraint, and the first-order (KKT) check of a constrained maximum."""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np


class Polytope(NamedTuple):
    """{x : A x <= b}, one named row per constraint."""

    names: tuple[str, ...]
    A: np.ndarray
    b: np.ndarray


def polytope(rows: dict) -> Polytope:
    """From {name: (a, b)} for the constraints a . x <= b."""
    return Polytope(
        tuple(rows), np.array([a for a, _ in rows.values()], float), np.array([b for _, b in rows.values()])
    )


def project(x: np.ndarray, p: Polytope, iterations: int = 500) -> np.ndarray:
    """Euclidean projection of each row of x (..., n) on p: Dykstra's algorithm over its half-spaces, which
    converges to the projection on their intersection."""
    x = np.array(x, dtype=float)
    increments = np.zeros((len(p.b),) + x.shape)
    for _ in range(iterations):
        for i, (a, bi) in enumerate(zip(p.A, p.b, strict=True)):
            y = x + increments[i]
            x = y - np.maximum(y @ a - bi, 0.0)[..., None] * a / (a @ a)
            increments[i] = y - x
    return x


def report(x: np.ndarray, p: Polytope, tol: float = 1e-9) -> dict:
    """Each constraint at x (n,): its value a . x, its bound and whether it holds (to ``tol``)."""
    return {
        n: {"value": float(a @ x), "bound": float(b), "satisfied": bool(a @ x <= b + tol)}
        for n, a, b in zip(p.names, p.A, p.b, strict=True)
    }


def optimality(x: np.ndarray, grad: np.ndarray, p: Polytope, tol: float = 1e-6) -> dict:
    """First-order conditions of max f s.t. x in p, at x with gradient ``grad``: the active constraints
    (within ``tol``) and the projected gradient, grad minus its best non-negative combination of the
    active normals (KKT: zero at an optimum), as a norm relative to |grad|, with the multipliers."""
    active = [i for i in range(len(p.b)) if p.A[i] @ x >= p.b[i] - tol * max(1.0, abs(p.b[i]))]
    best = (np.linalg.norm(grad), [], np.zeros(0))
    for r in range(1, len(active) + 1):
        for subset in itertools.combinations(active, r):
            N = p.A[list(subset)].T
            mu = np.linalg.lstsq(N, grad, rcond=None)[0]
            if np.all(mu >= 0) and np.linalg.norm(grad - N @ mu) < best[0]:
                best = (np.linalg.norm(grad - N @ mu), list(subset), mu)
    return {
        "active_constraints": [p.names[i] for i in active],
        "projected_gradient": float(best[0] / max(np.linalg.norm(grad), 1e-300)),
        "multipliers": {p.names[i]: float(m) for i, m in zip(best[1], best[2], strict=True)},
    }
