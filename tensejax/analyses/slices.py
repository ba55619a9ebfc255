"""Analyses over a slice z = const of the Cartesian workspace (beyond the paper): inverse statics at
every pose of an n x n grid (:func:`pose_slice`, shared with :func:`tensejax.vibrations.frequency_map`)
and the allowable set of tripod forces at every pose (:func:`force_map`, the analysis "spanning the
workspace" that the paper's conclusion asks for; Sec. 3.3 at each pose).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import numpy as np

from ..engine.batch import DEFAULT_CHUNK
from ..engine.solution import Status
from ..models.pups3 import Params
from .loads import DOWN, AllowableForces, bracket, direction_grid, in_workspace, progress_total, validate_search
from .statics import inverse, validate_params
from .workspace import Range, slice_grid

POSE_CHUNK = 64  #: poses per inverse-statics call of :func:`pose_slice`


class PoseSlice(NamedTuple):
    """The grid x (n,), y (n,) of the slice z of the Cartesian workspace, index order [iy, ix] (as
    ``numpy.meshgrid``): the inverse-static equilibrium at every pose (``equilibrium``, leading shape
    (n, n)) and ``inside``, a converged stable equilibrium with every rho_i in [rho_min, rho_max] and an
    unloaded equilibrium at that rho (the warm start every later solve needs)."""

    x: np.ndarray
    y: np.ndarray
    z: float
    equilibrium: object
    inside: np.ndarray


def pose_slice(
    z: float,
    n: int,
    params: Params = Params(),
    *,
    forces=None,
    tripod=None,
    rho_min: float = 1.5,
    rho_max: float = 3.0,
    extent: float | None = None,
) -> PoseSlice:
    """Inverse statics (Sec. 3.2, ``tensejax.inverse``, gravity from ``params``, constant node ``forces``
    and ``tripod`` force) at the centres of an n x n grid of cells over x, y in [-extent, extent] at
    height z, ``POSE_CHUNK`` poses per call (one compiled shape whatever n). Default extent: the
    half-width of the square about the Z axis that holds the unloaded slice (Sec. 4.6,
    :func:`~tensejax.workspace.slice_grid`)."""

    if not (math.isfinite(z) and z > 0 and 0 < rho_min < rho_max and n >= 1):
        raise ValueError(f"need z > 0, 0 < rho_min < rho_max and n >= 1, got z={z}, rho=[{rho_min}, {rho_max}], n={n}")
    validate_params(params)
    if extent is None:
        X, Y, m = slice_grid(z, Range(float(params.L), rho_min, rho_max), 201)
        extent = float(max(np.abs(X[m > 0]).max(), np.abs(Y[m > 0]).max())) if np.any(m > 0) else 0.0
    if not extent > 0:
        raise ValueError(f"the slice z={z} misses the workspace (rho in [{rho_min}, {rho_max}], L={params.L})")
    xs = extent * ((2 * np.arange(n) + 1) / n - 1)
    X, Y = np.meshgrid(xs, xs)
    points = np.stack([X, Y, np.full_like(X, z)], axis=-1)
    flat = points.reshape(-1, 3)
    flat = np.concatenate([flat, np.repeat(flat[-1:], -len(flat) % POSE_CHUNK, axis=0)])
    parts = [
        inverse(flat[k : k + POSE_CHUNK], params, forces=forces, tripod=tripod) for k in range(0, len(flat), POSE_CHUNK)
    ]
    e = jax.tree.map(lambda *a: np.concatenate(a)[: n * n].reshape((n, n) + a[0].shape[1:]), *parts)
    rho = np.asarray(e.rho)
    ok = (np.asarray(e.status) == Status.CONVERGED) & np.all((rho >= rho_min) & (rho <= rho_max), axis=-1)
    ok &= in_workspace(np.where(ok[..., None], rho, 2.0).reshape(-1, 3), params).reshape(ok.shape)
    return PoseSlice(xs, xs, float(z), e, ok)


class ForceMap(NamedTuple):
    """Allowable loads over the slice z of the Cartesian workspace (beyond the paper), index [iy, ix].

    rho (n, n, 3): the inverse-static actuator lengths of each pose; inside (n, n); forces: the full
    :class:`AllowableForces` per pose (max_force (n, n, n1, n2), NaN outside); payload (n, n): the
    largest ||f_T||/K straight down (-Z), with payload_status; weakest (n, n): the smallest max_force
    over the direction grid, at weakest_direction (n, n, 2) = (v1, v2). NaN outside the workspace.
    """

    x: np.ndarray
    y: np.ndarray
    z: float
    rho: np.ndarray
    inside: np.ndarray
    forces: AllowableForces
    payload: np.ndarray
    payload_status: np.ndarray
    weakest: np.ndarray
    weakest_direction: np.ndarray


def force_map(
    z: float,
    n: int = 21,
    params: Params = Params(),
    *,
    v1=None,
    v2=None,
    n_v1: int = 12,
    n_v2: int = 6,
    criterion: str = "exact",
    f_max: float = 10.0,
    resolution: float = 1e-4,
    rho_min: float = 1.5,
    rho_max: float = 3.0,
    extent: float | None = None,
    chunk: int = DEFAULT_CHUNK,
    progress: Callable[[int], None] | None = None,
) -> ForceMap:
    """The allowable set of tripod forces (Sec. 3.3) at every pose of a Cartesian slice (the paper's
    conclusion asks for it: "the set of allowable forces is configuration dependent"): the poses by
    :func:`pose_slice`, then one batched :func:`bracket` over every pose times every direction of the
    (v1, v2) grid plus straight down, exactly as :func:`allowable_forces` at each pose's rho."""
    validate_search(criterion, f_max, resolution)
    v1, v2, d = direction_grid(v1, v2, n_v1, n_v2)
    poses = pose_slice(z, n, params, rho_min=rho_min, rho_max=rho_max, extent=extent)
    shape = poses.inside.shape
    rho = np.where(poses.inside[..., None], np.asarray(poses.equilibrium.rho), np.nan)
    inner = rho[poses.inside]
    k, m = len(inner), len(d)
    rows = (
        np.concatenate([np.repeat(inner, m, axis=0), inner]),
        np.concatenate([np.tile(d, (k, 1)), np.tile(DOWN, (k, 1))]),
    )
    found, why = bracket(*rows, params, criterion, f_max, resolution, chunk, progress) if k else (np.zeros(0),) * 2
    full = np.full(shape + (m,), np.nan)
    status = np.full(shape + (m,), int(Status.OUTSIDE_WORKSPACE))
    full[poses.inside], status[poses.inside] = found[: k * m].reshape(k, m), why[: k * m].reshape(k, m)
    payload, payload_status = np.full(shape, np.nan), np.full(shape, int(Status.OUTSIDE_WORKSPACE))
    payload[poses.inside], payload_status[poses.inside] = found[k * m :], why[k * m :]
    grid = shape + (len(v1), len(v2))
    forces = AllowableForces(v1, v2, full.reshape(grid), status.reshape(grid), criterion, resolution, f_max)
    at = np.argmin(np.where(np.isnan(full), np.inf, full), axis=-1)
    weakest = np.where(poses.inside, np.take_along_axis(full, at[..., None], -1)[..., 0], np.nan)
    i1, i2 = np.unravel_index(at, (len(v1), len(v2)))
    angles = np.where(poses.inside[..., None], np.stack([v1[i1], v2[i2]], axis=-1), np.nan)
    return ForceMap(poses.x, poses.y, poses.z, rho, poses.inside, forces, payload, payload_status, weakest, angles)


def map_progress_total(n: int, n_directions: int, params: Params = Params(), f_max: float = 10.0, resolution=1e-4):
    """An upper bound of the rows :func:`force_map` reports through ``progress`` (every pose inside)."""
    return progress_total(n * n * (n_directions + 1), params, f_max, resolution)
