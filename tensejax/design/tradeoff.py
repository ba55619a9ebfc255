"""Workspace against stiffness: the cable length L, the springs and the actuator range designed together.

The usable workspace is the Cartesian workspace (Sec. 4.6) above a clearance height h. Its volume V_h is
the slice sum over the slices above h (``workspace.volume_above``: exact slice areas, so its gradient in
L, rho_min and rho_max is exact). Its weakest point is measured by S, the smallest stiffness over it under
gravity: a soft minimum (``objectives.soft_min``, temperature tau on log stiffness) of the absolute stiffness
of C1..C3 along X, Y, Z (Eq. 18 times K, exact compliance of ``tensejax.stiffness``) over an n^3 grid of
the actuator range, rho = rho_min + (rho_max - rho_min) t with t in [0, 1]^3. Each grid point is weighted
by a smooth step of its clearance z(rho) - h (Eqs. 22-24; zero outside S1 > 0, Eq. 25), so that points
enter the minimum smoothly as the range moves and S is differentiable in every variable (implicit
differentiation of every equilibrium, Eq. 14). The clearance is needed: the stiffness vanishes on the
singular boundary z = 0 (S1 = 0, Sec. 4.4), so the smallest stiffness over the whole workspace is 0 for
every design.

Variables x = (K, K_base, L, rho_min, rho_max) with a linear feasible set A x <= b (:func:`constraints`).
The Pareto front of (V_h, S), from the weighted Chebyshev problems of :func:`scalarised`:
:mod:`tensejax.front`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..analyses import stiffness, workspace
from ..analyses.statics import differentiable, solve
from ..engine.batch import jit
from ..engine.continuation import Options
from ..engine.solution import Status
from ..models import pups3_closed as closed
from ..models.pups3 import SQRT3, Params
from . import OPTIONS, feasible
from .objectives import soft_min

VARIABLES = ("K", "K_base", "L", "rho_min", "rho_max")
PAPER = np.array([1.0, SQRT3 / 3.0, Params().L, 1.5, 3.0])  # the paper's springs, cable length and range
# A point of the usable workspace whose equilibrium fails (it folds under gravity: the stiffness has gone
# to zero on the way) counts with this stiffness: leaving it out would reward a design for failing there.
FAILED = 1e-6


class Limits(NamedTuple):
    """The feasible set: spring budget 3 (K + K_base) <= budget (the paper's springs spend 3 (1 + sqrt(3)/3)),
    each spring family >= k_min, L_min <= L <= L_max, actuators between rho_lo and rho_hi (the paper's
    longest is 3), stroke rho_max <= stroke rho_min (the paper's 3 / 1.5) and a range at least ``width``."""

    budget: float = 3.0 * (1.0 + SQRT3 / 3.0)
    k_min: float = 0.05
    L_min: float = 0.5
    L_max: float = 1.0
    rho_lo: float = 0.5
    rho_hi: float = 3.0
    stroke: float = 2.0
    width: float = 0.1


class Setup(NamedTuple):
    """How the objectives are evaluated: clearance h, grid points per side of the actuator range, soft-min
    temperature, width of the clearance weight's smooth step, slice spacing, gravity (m g = 0.02 K at the
    paper's K), the reference point (V_ref, S_ref) of the Chebyshev scalarisation (below every design
    of interest), and the height up to which the slices are summed (above every design's workspace:
    :func:`pareto` raises it to the limits' rho_hi + 1 where needed)."""

    clearance: float = 1.0
    grid: int = 3
    tau: float = 0.1
    width: float = 0.1
    dz: float = 0.02
    m: float = 0.02 / 9.81
    g: float = 9.81
    volume_ref: float = 0.1
    stiffness_ref: float = 0.05
    z_top: float = 4.0


def constraints(limits: Limits) -> feasible.Polytope:
    """The feasible set A x <= b over x = (K, K_base, L, rho_min, rho_max)."""
    return feasible.polytope(
        {
            "total_spring_stiffness": ([3, 3, 0, 0, 0], limits.budget),
            "K_min": ([-1, 0, 0, 0, 0], -limits.k_min),
            "K_base_min": ([0, -1, 0, 0, 0], -limits.k_min),
            "L_min": ([0, 0, -1, 0, 0], -limits.L_min),
            "L_max": ([0, 0, 1, 0, 0], limits.L_max),
            "rho_lo": ([0, 0, 0, -1, 0], -limits.rho_lo),
            "rho_hi": ([0, 0, 0, 0, 1], limits.rho_hi),
            "stroke": ([0, 0, 0, -limits.stroke, 1], 0.0),
            "range_width": ([0, 0, 0, 1, -1], -limits.width),
        }
    )


# --- the two objectives ---------------------------------------------------------------------------


def range_grid(x, n: int) -> jax.Array:
    """The n^3 actuator inputs rho_min + (rho_max - rho_min) t of a design x (..., 5), shape (..., n^3, 3)."""
    t = jnp.linspace(0.0, 1.0, n)
    unit = jnp.stack(jnp.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)
    return x[..., 3, None, None] + (x[..., 4, None, None] - x[..., 3, None, None]) * unit


def clearance_weight(rho, L, setup: Setup) -> jax.Array:
    """Smooth step 3 s^2 - 2 s^3 of s = (z(rho) - h) / width clipped to [0, 1], z from the closed form
    (Eqs. 22-24); 0 outside the actuator workspace S1 > 0. rho (..., 3), L (...) -> (...)."""
    s1 = jnp.vectorize(closed.S1, signature="(3),()->()")(rho, L)
    z = jnp.sqrt(3 * (2 - SQRT3) * jnp.where(s1 > 0, s1, 1.0)) / (3 * L)
    s = jnp.clip((z - setup.clearance) / setup.width, 0.0, 1.0)
    return jnp.where(s1 > 0, s * s * (3 - 2 * s), 0.0)


def _params(x, setup: Setup) -> Params:
    K = x[..., 0, None]
    return Params(K=K, L=x[..., 2, None], m=setup.m, g=setup.g, base_ratio=x[..., 1, None] / K)


@jit(static_argnums=1)
def grid_points(x, setup: Setup):
    """The inputs that :func:`analyse` solves for designs x (..., 5), (..., n^3, 3): the range grid, with
    the range's centre in place of the points below the clearance (they do not count, and near S1 = 0
    continuation takes hundreds of trips: a batch runs as long as its slowest point); their
    parameters, and the grid's clearance weights (..., n^3)."""
    rho = range_grid(x, setup.grid)
    clear = clearance_weight(rho, jnp.broadcast_to(x[..., 2, None], rho.shape[:-1]), setup)
    centre = jnp.broadcast_to(0.5 * (x[..., 3, None, None] + x[..., 4, None, None]), rho.shape)
    return jnp.where(clear[..., None] > 0, rho, centre), _params(x, setup), clear


def summary(x, setup: Setup, eq):
    """:func:`analyse`'s results from the equilibria ``eq`` solved at :func:`grid_points` of x:
    differentiable in x through each equilibrium by the implicit function theorem
    (:func:`tensejax.analyses.statics.differentiable`), so that a gradient program holds no continuation."""
    z_to = float(np.ceil(setup.z_top / setup.dz) * setup.dz)
    vol = lambda v: workspace.volume_above(workspace.Range(v[2], v[3], v[4]), setup.clearance, dz=setup.dz, z_to=z_to)
    volume = jnp.vectorize(vol, signature="(5)->()")(x)
    rho, params, clear = grid_points(x, setup)
    eq = differentiable(eq, rho, params)
    ok = eq.status == Status.CONVERGED
    k = jnp.where(ok[..., None, None], stiffness.axis_stiffness(stiffness.compliance_at(eq, params), 1.0), FAILED)
    weights = jnp.broadcast_to(clear[..., None, None], k.shape)
    soft = jnp.vectorize(lambda v, c: soft_min(v, c, setup.tau), signature="(p,a,b),(p,a,b)->()")
    log_s = jnp.where(jnp.sum(clear, axis=-1) > 0, soft(jnp.log(k), weights), -jnp.inf)
    failed = jnp.sum(~ok & (clear > 0), axis=-1)
    return jnp.log(volume), log_s, failed, k, clear


_summary = jit(summary, static_argnums=1)


def analyse(x, setup: Setup, options: Options = OPTIONS):
    """(log V_h, log S, failed points, stiffness (..., n^3, 3, 3), weights (..., n^3)) of designs x (..., 5).
    A failed equilibrium above the clearance counts with the stiffness ``FAILED`` (and is counted); a
    design without a point above the clearance has log S = -inf. The equilibria are solved in the
    engine's chunked program (for concrete x: one compilation for any number of designs and grid)."""
    rho, params, _ = grid_points(x, setup)
    return _summary(x, setup, solve(rho, params, options=options))


def scalarised(log_v, log_s, weight, setup: Setup):
    """The weighted Chebyshev objective of one row, a smooth minimum (temperature ``setup.tau``) of
    (1 - w) (log V_h - log V_ref) and w (log S - log S_ref): its maximiser is the front's point on the ray
    of direction (w, 1 - w) from the reference point, convex part of the front or not (a weighted sum
    finds only the convex hull)."""
    a = (1 - weight) * (log_v - np.log(setup.volume_ref))
    b = weight * (log_s - np.log(setup.stiffness_ref))
    return -setup.tau * jnp.logaddexp(-a / setup.tau, -b / setup.tau)
