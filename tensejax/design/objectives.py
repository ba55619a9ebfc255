"""What the design objectives read off the equilibria that hold the effector at a batch of poses
(:class:`PoseAnalysis`: exact stiffness, Eq. 18 times K; stability margin, Sec. 4.8), and the objectives,
pure functions of it: a smooth minimum of the stiffness, a target stiffness, the stability margin under a
load. :func:`pose_analysis` computes the analysis from a design's equilibria (solved by
:func:`tensejax.design.analyse`); :mod:`tensejax.tradeoff` uses the smooth minimum too.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..analyses import stiffness
from ..analyses.statics import differentiable
from ..engine.solution import Status


def pose_grid(n: int = 8, half_width: float = 0.3, z: float = 2.0) -> jax.Array:
    """An n x n grid of effector poses on the square |x|, |y| <= half_width at height z, shape (n, n, 3)."""
    g = jnp.linspace(-half_width, half_width, n)
    X, Y = jnp.meshgrid(g, g, indexing="ij")
    return jnp.stack([X, Y, jnp.full_like(X, z)], axis=-1)


class PoseAnalysis(NamedTuple):
    """What the objectives read off the equilibria holding the effector at a batch of poses.

    stiffness: (N, 3 nodes, 3 axes) absolute stiffness 1 / (d^T C_ii d) along X, Y, Z (Eq. 18 times K).
    margin: (N,) smallest reduced-Hessian eigenvalue (stability margin, Sec. 4.8 in general form).
    converged: (N,) whether the equilibrium has status CONVERGED; failed points carry stiffness 1 and
    margin 0 and have zero gradient.
    """

    stiffness: jax.Array
    margin: jax.Array
    converged: jax.Array


def pose_analysis(design, poses, tripod, eq, *, g: float = 9.81) -> PoseAnalysis:
    """The :class:`PoseAnalysis` of the inverse equilibria ``eq`` solved at ``poses`` (N, 3) for ``design``
    (a :class:`tensejax.design.Design`) under gravity and the tripod forces (N, 3): the exact compliance
    there (an inverse solution is the direct equilibrium for the actuator lengths it finds) and the
    stability margin, differentiable in the design through each equilibrium
    (:func:`tensejax.analyses.statics.differentiable`: a gradient program holds none of the continuation)."""
    params = design.params(g)
    eq = differentiable(eq, poses, params, tripod=tripod, inverse=True)
    converged = eq.status == Status.CONVERGED
    k = stiffness.axis_stiffness(stiffness.compliance_at(eq, params, tripod=tripod), 1.0)
    return PoseAnalysis(
        stiffness=jnp.where(converged[..., None, None], k, 1.0),
        margin=jnp.where(converged, eq.min_reduced_hessian_eig, 0.0),
        converged=converged,
    )


def soft_min(values, weights, tau: float):
    """Smooth minimum -tau log(sum w exp(-v / tau) / sum w) of ``values`` with 0/1 ``weights``
    (log-sum-exp, shifted by the hard minimum for stability); tends to the minimum as tau -> 0."""
    v = jnp.where(weights > 0, values, jnp.inf)
    vmin = jax.lax.stop_gradient(jnp.min(v))
    e = jnp.where(weights > 0, jnp.exp(-(jnp.where(weights > 0, values, vmin) - vmin) / tau), 0.0)
    return vmin - tau * jnp.log(jnp.sum(e) / jnp.sum(weights))


def smooth_min_stiffness(a: PoseAnalysis, tau: float = 0.1):
    """Soft-min (temperature tau on log stiffness) over poses, nodes and X, Y, Z axes of the absolute
    stiffness, returned as a stiffness (units of K); failed poses are left out."""
    w = jnp.broadcast_to(a.converged[..., None, None], a.stiffness.shape).astype(float)
    return jnp.exp(soft_min(jnp.log(a.stiffness), w, tau))


def target_error(a: PoseAnalysis, target, node: int = 0):
    """sum over X, Y, Z of log(k_axis / k_target)^2 for node C_{node+1} at the (first) pose."""
    err = jnp.sum(jnp.log(a.stiffness[0, node] / jnp.asarray(target)) ** 2)
    return jnp.where(a.converged[0], err, jnp.inf)


def load_margin(a: PoseAnalysis):
    """Stability margin at the (first) pose under its load: positive means the load is sustained; the
    larger, the more load can be added before the mechanism loses stability."""
    return jnp.where(a.converged[0], a.margin[0], -jnp.inf)
