"""Stability over the workspace (Sec. 4.8) and the behaviour near the singular configurations (Sec. 4.4).

General form: the smallest eigenvalue of the reduced Hessian at each equilibrium (``tensejax.solve``).
The paper's form: the leading minors det H_1..H_6 of the Hessian of U in the minimal coordinates of
the inverted mechanism (Eqs. 41-53) and the signs of N_1..N_11 (Eqs. 54-65).
"""

from __future__ import annotations

from enum import IntEnum

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.kkt import kkt_residual
from ..models import pups3_closed as closed
from ..models.pups3 import MODEL, Params, zero_loads
from .statics import solve
from .workspace import Range, actuator_grid, in_actuator_workspace

EQ65_SIGNS = (-1, 1, -1, -1, 1, 1, -1, -1, 1, -1, 1)
"""Signs of N_1..N_11 the paper reports at rho = [2, 2, 2], L = sqrt(2)/2 (Eq. 65)."""


class Stability(IntEnum):
    """Class of an equilibrium from its smallest reduced-Hessian eigenvalue (in units of K)."""

    STABLE = 0  # eigenvalue > tol: strict local minimum of U on the constraint manifold
    NEUTRAL = 1  # |eigenvalue| <= tol: a singular configuration or a fold
    UNSTABLE = 2  # eigenvalue < -tol
    NO_EQUILIBRIUM = 3  # NaN: outside the workspace or not converged


def classify(min_eig, K=1.0, tol: float = 1e-6) -> np.ndarray:
    """``Stability`` code per point from ``Equilibrium.min_reduced_hessian_eig`` (any shape); the
    tolerance is relative to K, the scale of every Hessian entry."""
    e = np.asarray(min_eig) / K
    code = np.where(e > tol, Stability.STABLE, np.where(e < -tol, Stability.UNSTABLE, Stability.NEUTRAL))
    return np.where(np.isfinite(e), code, Stability.NO_EQUILIBRIUM).astype(int)


def sign_table(rho, L) -> np.ndarray:
    """Signs of N_1..N_11 (Eqs. 54-64) at rho; compare with ``EQ65_SIGNS``."""
    return np.sign(np.asarray(closed.N(jnp.asarray(rho, dtype=float), L))).astype(int)


def minimal_hessian(rho, K, L) -> jax.Array:
    """Hessian of U in qm (Eq. 46) at the closed-form equilibrium, by automatic differentiation."""
    rho = jnp.asarray(rho, dtype=float)
    return jax.hessian(closed.minimal_energy)(closed.minimal_q(rho, L), rho, K, L)


def leading_minors(H) -> jax.Array:
    """det H_I of the upper-left I x I blocks, I = 1..n (Eq. 47)."""
    return jnp.stack([jnp.linalg.det(H[:i, :i]) for i in range(1, H.shape[0] + 1)])


def stability_map(r: Range = Range(), n: int = 16, params=None, chunk: int = 256) -> dict:
    """Smallest reduced-Hessian eigenvalue on the n^3 grid of the actuator-range cube, NaN outside
    S1 > 0 (Sec. 4.5). Unloaded unless ``params`` carries gravity. Returns the grid, the map, its minimum
    and where it occurs, and the per-point ``Stability`` classes."""

    params = Params(L=r.L) if params is None else params
    grid = actuator_grid(r, n)
    e = solve(grid, params, chunk=chunk)  # outside S1 > 0: status OUTSIDE_WORKSPACE, NaN eigenvalue
    inside = np.asarray(in_actuator_workspace(grid, r))
    eig = np.where(inside, np.asarray(e.min_reduced_hessian_eig), np.nan)
    status = np.asarray(e.status)
    k = int(np.nanargmin(eig)) if np.isfinite(eig).any() else None
    return {
        "grid": np.asarray(grid),
        "min_eig": eig,
        "status": status,
        "classes": classify(eig, params.K),
        "minimum": float(eig.ravel()[k]) if k is not None else float("nan"),
        "argmin_rho": np.asarray(grid).reshape(-1, 3)[k] if k is not None else None,
    }


def singularity_approach(rho_path, params=None) -> dict:
    """Along actuator inputs rho_path (m, 3) approaching a singular configuration: S1 (Eq. 25), det A and
    det B (Eqs. 35-36), the norm and smallest singular value of J_D (Eq. 30), and at the equilibrium the
    smallest singular value of the 12 x 12 KKT matrix and the smallest reduced-Hessian eigenvalue."""

    params = Params() if params is None else params
    rho = jnp.asarray(rho_path, dtype=float)
    L = params.L
    e = solve(rho, params)
    z = jnp.concatenate([e.q, e.lam], axis=-1)
    kkt = jax.vmap(lambda z, u: jax.jacfwd(kkt_residual, argnums=2)(MODEL, False, z, (u, params, zero_loads())))
    J = kkt(z, rho)
    jd = np.asarray(jax.vmap(closed.jacobian_direct, (0, None))(rho, L))  # norms by numpy: no batched LAPACK in jax
    J = np.asarray(J)
    return {
        "rho": np.asarray(rho),
        "S1": np.asarray(jax.vmap(closed.S1, (0, None))(rho, L)),
        "det_A": np.asarray(jax.vmap(closed.det_A, (0, None))(rho, L)),
        "det_B": np.asarray(jax.vmap(closed.det_B, (0, None))(rho, L)),
        "z": np.asarray(e.x[:, 2]),
        "JD_norm": np.linalg.norm(jd, ord=2, axis=(1, 2)),
        "JD_sigma_min": np.linalg.svd(jd, compute_uv=False)[:, -1],
        "kkt_sigma_min": np.linalg.svd(J, compute_uv=False)[:, -1],
        "min_eig": np.asarray(e.min_reduced_hessian_eig),
        "status": np.asarray(e.status),
    }


def _s1_resolved(rho, L) -> tuple[float, bool]:
    """S1 (Eq. 25) at rho and whether float64 resolves its sign: |S1| must exceed the rounding error
    of its terms, which cancel (exactly, along rho1 = rho2 = rho3, in the quartic ones)."""
    r2, L2 = np.asarray(rho, dtype=float) ** 2, float(L) ** 2
    terms = (2 + closed.SQRT3) * L2 * r2.sum() + (r2**2).sum() + r2[0] * r2[1] + r2[0] * r2[2] + r2[1] * r2[2]
    s1 = float(closed.S1(jnp.asarray(rho, dtype=float), L))
    return s1, abs(s1) > 64 * np.finfo(float).eps * (terms + (7 + 4 * closed.SQRT3) * L2**2)


def boundary_path(rho_inside, direction, L, m: int = 8, closest: float = 1e-6) -> np.ndarray:
    """m inputs on the ray rho_inside + s * direction approaching its first S1 = 0 crossing, at
    fractions 1 - 10^-k of the way (k = 1 .. up to ``closest``): a path towards singularity (i).

    ValueError when rho_inside is not inside (S1 > 0), or when no crossing is found while S1 is
    still resolved in float64 (along (1, 1, 1) S1 grows like rho^2 and never crosses: far out its
    rounding error, not S1, would decide the sign)."""
    rho_inside, direction = np.asarray(rho_inside, dtype=float), np.asarray(direction, dtype=float)
    f = lambda s: float(closed.S1(jnp.asarray(rho_inside + s * direction), L))  # noqa: E731
    s1, resolved = _s1_resolved(rho_inside, L)
    if not (s1 > 0 and resolved):
        raise ValueError(f"rho_inside={rho_inside.tolist()} is not inside the workspace (S1 = {s1:.3g} is not > 0)")
    lo, hi = 0.0, 1.0
    while True:
        s1, resolved = _s1_resolved(rho_inside + hi * direction, L)
        if not resolved:
            raise ValueError(
                f"no S1 = 0 crossing along direction {direction.tolist()} where float64 resolves S1 "
                f"(searched to s = {hi:.3g})"
            )
        if s1 <= 0:
            break
        hi *= 2.0
    for _ in range(200):  # bisection to the crossing
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    frac = 1.0 - np.logspace(-1, np.log10(closest), m)
    return np.asarray(rho_inside) + np.outer(frac * lo, direction)
