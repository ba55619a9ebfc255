"""Actuator and Cartesian workspaces of the 3-PUPS (Secs. 4.5 and 4.6), unloaded and loaded.

Unloaded, everything follows from the closed forms: the actuator workspace is S1 > 0 (Eq. 25) inside
the actuator-range cube, and the Cartesian workspace is the z > 0 set where every rho_i(x) of
Eqs. 26-28 lies in [rho_min, rho_max], the intersection of three spherical shells. Its volume is
computed the paper's way (slice areas summed over dz) and, independently, by Monte Carlo.
Loaded (beyond the paper): the points where ``tensejax.inverse`` finds a stable equilibrium with taut
cables, compressed actuators and rho in range.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import jit
from ..engine.solution import Status
from ..models import pups3_closed as closed
from .statics import inverse


class Range(NamedTuple):
    """Actuator operating range rho_min <= rho_i <= rho_max (Sec. 4.5) and cable length L."""

    L: float = 0.5**0.5
    rho_min: float = 1.5
    rho_max: float = 3.0


def validate_range(r: Range) -> Range:
    """Raise ValueError with an actionable sentence for an unusable range."""
    if not all(np.isfinite(v) for v in r):
        raise ValueError(f"L, rho_min and rho_max must be finite, got {tuple(r)}")
    if r.L <= 0:
        raise ValueError(f"L must be positive, got {r.L}")
    if not 0 <= r.rho_min < r.rho_max:
        raise ValueError(f"need 0 <= rho_min < rho_max, got rho_min={r.rho_min}, rho_max={r.rho_max}")
    return r


# --- actuator workspace (Sec. 4.5) ----------------------------------------------------------------


def in_actuator_workspace(rho: jax.Array, r: Range) -> jax.Array:
    """S1 > 0 (Eq. 25) and rho in the range cube; rho (..., 3) -> bool (...)."""
    s1 = jnp.vectorize(closed.S1, signature="(3),()->()")(rho, r.L)
    return (s1 > 0) & jnp.all((rho >= r.rho_min) & (rho <= r.rho_max), axis=-1)


def actuator_grid(r: Range, n: int) -> jax.Array:
    """The n^3 grid of the actuator-range cube, shape (n, n, n, 3), index order (rho1, rho2, rho3)."""
    t = jnp.linspace(r.rho_min, r.rho_max, n)
    return jnp.stack(jnp.meshgrid(t, t, t, indexing="ij"), axis=-1)


def singular_vertices(L: float) -> np.ndarray:
    """The three vertices of the S1 = 0 tube, singular configurations (ii)-(iv) (Sec. 4.4): one rho_i = 0,
    the other two sqrt(2)/2 (1 + sqrt(3)) L. Rows (ii), (iii), (iv)."""
    v = 0.5**0.5 * (1 + 3**0.5) * L
    return v * (1.0 - np.eye(3))


# --- Cartesian workspace (Sec. 4.6) ---------------------------------------------------------------


def shell_centres(L: float) -> jax.Array:
    """Centres a_i - Q_e s'_i of the spheres of Eqs. 26-28 (all in the XY plane), rows i."""
    s = closed.effector_points(L)
    return s - s @ closed.rotation().T


def margin(x: jax.Array, r: Range) -> jax.Array:
    """min_i min(rho_i(x) - rho_min, rho_max - rho_i(x)) with rho_i(x) from Eqs. 26-28: positive exactly
    inside the workspace (for z > 0); x (..., 3) -> (...). Its zero contour is the slice boundary."""
    d = jnp.linalg.norm(x[..., None, :] - shell_centres(r.L), axis=-1)
    return jnp.min(jnp.minimum(d - r.rho_min, r.rho_max - d), axis=-1)


def bounds(r: Range) -> np.ndarray:
    """Box [[xmin, xmax], [ymin, ymax], [0, zmax]] holding the z > 0 workspace: the intersection of the
    boxes of the three outer spheres."""
    c = np.asarray(shell_centres(r.L))
    lo, hi = np.max(c[:, :2] - r.rho_max, axis=0), np.min(c[:, :2] + r.rho_max, axis=0)
    return np.array([[lo[0], hi[0]], [lo[1], hi[1]], [0.0, r.rho_max]])


def _circles(z, r: Range):
    """The six circles in which the plane at height z cuts the shells: centres (6, 2), radii (6,) and the
    side the workspace lies on (+1 inside an outer circle, -1 outside an inner one). A sphere that does
    not reach z gives radius 0 (no constraint for an inner one; an empty slice for an outer one)."""
    c = shell_centres(r.L)[:, :2]
    r2 = jnp.concatenate([jnp.full(3, r.rho_max**2), jnp.full(3, r.rho_min**2)]) - z**2
    radius = jnp.where(r2 > 0, jnp.sqrt(jnp.where(r2 > 0, r2, 1.0)), 0.0)
    return jnp.concatenate([c, c]), radius, jnp.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])


def _slice_area(z, r: Range):
    """Exact area of the workspace slice at height z by Green's theorem, A = 1/2 (contour integral of
    x dy - y dx) over the boundary arcs (Sec. 4.6 uses a boundary polygon and the divergence theorem [29]).

    Each circle is cut at its intersections with the five others; an arc between consecutive cuts is on
    the boundary when its midpoint satisfies the other five constraints. An arc [t1, t2] of the circle
    (c, R), traversed with the region on its left (s = +1 outer, -1 inner), contributes
    s/2 (R cx (sin t2 - sin t1) - R cy (cos t2 - cos t1) + R^2 (t2 - t1)). The area of an intersection of
    disks is C^1 in their centres and radii, so autodiff of this gives the exact derivative."""
    c, R, side = _circles(z, r)
    d_vec = c[None, :, :] - c[:, None, :]  # [k, j]: from centre k to centre j
    apart = jnp.sum(d_vec**2, axis=-1) > 0  # False for a circle and its concentric partner
    d_vec = jnp.where(apart[..., None], d_vec, 1.0)  # (safe values where unused: no NaN in any derivative)
    d = jnp.sqrt(jnp.sum(d_vec**2, axis=-1))
    safe_R = jnp.where(R > 0, R, 1.0)
    cos_a = (R[:, None] ** 2 + d**2 - R[None, :] ** 2) / (2 * safe_R[:, None] * d)
    cuts = (jnp.abs(cos_a) < 1) & (R[:, None] > 0) & (R[None, :] > 0) & apart
    alpha = jnp.arccos(jnp.where(cuts, cos_a, 0.0))
    phi = jnp.arctan2(d_vec[..., 1], d_vec[..., 0])
    angles = jnp.where(cuts[..., None], jnp.stack([phi - alpha, phi + alpha], axis=-1), 0.0)
    t = jnp.sort(jnp.concatenate([jnp.zeros((6, 1)), jnp.mod(angles.reshape(6, 12), 2 * jnp.pi)], axis=1), axis=1)
    t1, t2 = t, jnp.concatenate([t[:, 1:], jnp.full((6, 1), 2 * jnp.pi)], axis=1)
    mid = 0.5 * (t1 + t2)
    p = c[:, None, :] + R[:, None, None] * jnp.stack([jnp.cos(mid), jnp.sin(mid)], axis=-1)  # (6, 13, 2)
    dist2 = jnp.sum((p[:, :, None, :] - c[None, None, :, :]) ** 2, axis=-1)  # (6, 13, 6 others)
    dist = jnp.where(dist2 > 0, jnp.sqrt(jnp.where(dist2 > 0, dist2, 1.0)), 0.0)
    holds = (side * (R - dist) > 0) | ((side < 0) & (R == 0))  # an inner sphere below z constrains nothing
    on = jnp.all(holds | jnp.eye(6, dtype=bool)[:, None, :], axis=-1) & (R[:, None] > 0)
    cx, cy, Rk = c[:, 0:1], c[:, 1:2], R[:, None]
    piece = Rk * cx * (jnp.sin(t2) - jnp.sin(t1)) - Rk * cy * (jnp.cos(t2) - jnp.cos(t1)) + Rk**2 * (t2 - t1)
    area = 0.5 * jnp.sum(jnp.where(on, side[:, None] * piece, 0.0))
    return jnp.where(z < r.rho_max, area, 0.0)


def slice_areas(z: jax.Array, r: Range) -> jax.Array:
    """Exact areas of the workspace slices at heights z (m,) (``_slice_area``); traceable and
    differentiable in z and in every field of ``r``."""
    return _slice_areas(jnp.asarray(z, dtype=float), Range(*(jnp.asarray(v, dtype=float) for v in r)))


@jit
def _slice_areas(z, r: Range):
    return jax.vmap(_slice_area, (0, None))(z, r)


def slice_heights(dz: float, z_from: float, z_to: float) -> np.ndarray:
    """Slice mid-heights z_k = z_from + (k + 1/2) dz covering (z_from, z_to)."""
    return z_from + dz * (np.arange(max(0, int(np.ceil((z_to - z_from) / dz)))) + 0.5)


def slices(r: Range, dz: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Slice heights z_k = (k + 1/2) dz over (0, rho_max) and their areas."""
    z = slice_heights(dz, 0.0, r.rho_max)
    return z, np.asarray(slice_areas(z, r))


def volume(r: Range, dz: float = 0.01) -> dict:
    """Volume of the z > 0 Cartesian workspace as the paper computes it: sum_k A(z_k) dz (Sec. 4.6), the
    areas exact (``_slice_area``), the sum the midpoint rule in z."""
    z, area = slices(r, dz)
    inside = z[area > 0]
    z_range = [float(inside.min() - dz / 2), float(inside.max() + dz / 2)] if inside.size else [0.0, 0.0]
    return {"volume": float(area.sum() * dz), "z": z, "area": area, "z_range": z_range}


def volume_above(r: Range, z_from: float = 0.0, *, dz: float = 0.01, z_to: float | None = None) -> jax.Array:
    """The slice sum of :func:`volume` over the slices above ``z_from`` (the usable workspace above a
    clearance) as a JAX scalar, differentiable in every field of ``r``: the slice heights are fixed and
    each area is exact and C^1 in L, rho_min and rho_max, so autodiff gives the exact gradient of this sum,
    the quantity central differences of :func:`volume` approximate. ``z_to`` (static) bounds the slices:
    default ``r.rho_max``, which must then be concrete; under a transformation pass an upper bound."""
    if z_to is None:
        if isinstance(r.rho_max, jax.core.Tracer):
            raise ValueError("volume_above: pass z_to (an upper bound of rho_max) when rho_max is traced")
        z_to = float(r.rho_max)
    return dz * jnp.sum(slice_areas(slice_heights(dz, float(z_from), float(z_to)), r))


def volume_gradient(r: Range, dz: float = 0.01) -> dict:
    """d(volume)/d(L, rho_min, rho_max) of :func:`volume`, by forward-mode autodiff of the same sum."""
    z_to = float(r.rho_max) + 4 * dz  # room for a perturbed rho_max's slices; those above rho_max are empty
    grad = jax.jacfwd(lambda p: volume_above(Range(*p), dz=dz, z_to=z_to))(jnp.asarray(r, dtype=float))
    return dict(zip(Range._fields, np.asarray(grad).tolist(), strict=True))


def volume_monte_carlo(r: Range, n: int = 4_000_000, seed: int = 0, chunk: int = 1_000_000) -> dict:
    """Independent volume: uniform samples in ``bounds`` (Monte Carlo), with its standard error
    V_box sqrt(p (1 - p) / n), p the fraction of samples inside."""
    box = bounds(r)
    lo, hi = jnp.asarray(box[:, 0]), jnp.asarray(box[:, 1])
    count = jit(lambda key: jnp.sum(margin(lo + (hi - lo) * jax.random.uniform(key, (chunk, 3)), r) > 0))
    keys = jax.random.split(jax.random.PRNGKey(seed), -(-n // chunk))
    inside = sum(int(count(k)) for k in keys)
    total = len(keys) * chunk
    p = inside / total
    v_box = float(np.prod(box[:, 1] - box[:, 0]))
    return {"volume": v_box * p, "stderr": v_box * float(np.sqrt(p * (1 - p) / total)), "samples": total}


def slice_grid(z: float, r: Range, n: int = 301) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, Y, margin) on an n x n grid of the slice at height z, for contour plots of its boundary."""
    box = bounds(r)
    X, Y = np.meshgrid(np.linspace(*box[0], n), np.linspace(*box[1], n))
    pts = jnp.stack([X, Y, np.full_like(X, z)], axis=-1)
    return X, Y, np.asarray(margin(pts, r))


def figure_slices(r: Range, z_range, count: int = 5) -> list:
    """``count`` evenly spaced slices strictly inside ``z_range`` as (z, X, Y, margin), for Fig. 9."""
    heights = np.linspace(z_range[0], z_range[1], count + 2)[1:-1]
    return [(z, *slice_grid(z, r)) for z in heights]


# --- loaded Cartesian workspace (beyond the paper) -------------------------------------------------


def loaded_workspace(
    r: Range,
    params,
    *,
    forces=None,
    tripod=None,
    spacing: float = 0.2,
    pad: float = 0.3,
    chunk: int = 256,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Cartesian points where a stable equilibrium with taut cables and compressed actuators exists under
    gravity (``params.m``, ``params.g``) and constant loads, with every rho_i in range.

    A cubic grid of the given spacing (cell centres, z > 0) covers ``bounds``; points whose unloaded
    rho(x) is more than ``pad`` outside the range are not solved (the loads move rho by less). Each
    remaining point goes through ``tensejax.inverse`` (load continuation from the closed form; status per
    point). Returns the points, statuses, rho, the inside mask, the volume (count * spacing^3) and the
    unloaded count on the same grid for a like-for-like comparison.
    """

    axes, grid, candidate = _loaded_grid(r, spacing, pad)
    points = grid.reshape(-1, 3)
    todo = points[candidate]
    status = np.full(len(points), int(Status.OUTSIDE_WORKSPACE), dtype=np.int32)
    rho = np.full((len(points), 3), np.nan)
    found_status, found_rho = [], []
    block = PROGRESS_CHUNKS * chunk  # many chunks per call: its points that fold run again together
    for start in range(0, len(todo), block):
        e = inverse(todo[start : start + block], params, forces=forces, tripod=tripod, chunk=chunk)
        found_status.append(np.asarray(e.status))
        found_rho.append(np.asarray(e.rho))
        if progress is not None:
            progress(-(-len(e.status) // chunk))
    if len(todo):
        status[candidate], rho[candidate] = np.concatenate(found_status), np.concatenate(found_rho)
    in_range = np.all((rho >= r.rho_min) & (rho <= r.rho_max), axis=-1)
    inside = (status == int(Status.CONVERGED)) & in_range
    unloaded = np.asarray(margin(jnp.asarray(points), r)) > 0
    cell = spacing**3
    shape = grid.shape[:-1]
    return {
        "points": grid,
        "status": status.reshape(shape),
        "rho": rho.reshape(shape + (3,)),
        "inside": inside.reshape(shape),
        "unloaded_inside": unloaded.reshape(shape),
        "volume": float(inside.sum() * cell),
        "unloaded_volume_same_grid": float(unloaded.sum() * cell),
        "z": axes[2],
        "area": inside.reshape(shape).sum(axis=(0, 1)) * spacing**2,
        "spacing": spacing,
        "solved": int(len(todo)),
        "chunks": -(-len(todo) // chunk),
    }


def _loaded_grid(r: Range, spacing: float, pad: float):
    """Cell-centre axes and grid (..., 3) over ``bounds``, and which points are solved."""
    axes = [lo + spacing * (np.arange(max(1, int(np.floor((hi - lo) / spacing)))) + 0.5) for lo, hi in bounds(r)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    return axes, grid, np.asarray(margin(jnp.asarray(grid.reshape(-1, 3)), r)) > -pad


PROGRESS_CHUNKS = 16
"""Chunks per call of :func:`loaded_workspace` (its progress bar counts chunks): the points of a call that
reach the first pass's trip cap run again in chunks of their own (:func:`tensejax.engine.continuation.map_solves`),
so calls of one chunk each would run a nearly empty second chunk each."""


def loaded_chunks(r: Range, spacing: float = 0.2, pad: float = 0.3, chunk: int = 256) -> int:
    """Number of solver chunks ``loaded_workspace`` will run (for a progress bar)."""
    return -(-int(_loaded_grid(r, spacing, pad)[2].sum()) // chunk)
