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

from .batch import jit
from .mechanisms import pups3_closed as closed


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


def _chord(x, z, r: Range):
    """Exact length of the workspace's intersection with the line (x, ., z): the circles of the six
    spheres at height z cut the line at <= 12 ordinates; between consecutive ones membership is constant
    and tested at the midpoint."""
    c = shell_centres(r.L)
    d2 = (x - c[:, 0]) ** 2
    half = jnp.sqrt(jnp.maximum(jnp.stack([r.rho_min**2, r.rho_max**2])[:, None] - z**2 - d2, 0.0))
    y = jnp.sort(jnp.concatenate([(c[:, 1] - half).ravel(), (c[:, 1] + half).ravel()]))
    mid = 0.5 * (y[1:] + y[:-1])
    pts = jnp.stack([jnp.full_like(mid, x), mid, jnp.full_like(mid, z)], axis=-1)
    return jnp.sum(jnp.where(margin(pts, r) > 0, jnp.diff(y), 0.0))


def slice_areas(z: jax.Array, r: Range, nx: int = 4000) -> jax.Array:
    """Area of the workspace slices at heights z (m,): exact in y (``_chord``), midpoint rule with nx
    lines in x. The paper uses the boundary polygon and the divergence theorem (Sec. 4.6, [29])."""
    (x0, x1), _, _ = bounds(r)
    h = (x1 - x0) / nx
    xs = x0 + h * (jnp.arange(nx) + 0.5)
    chords = jit(jax.vmap(jax.vmap(_chord, (0, None, None)), (None, 0, None)), static_argnums=2)
    return h * chords(xs, jnp.asarray(z, dtype=float), r).sum(axis=-1)


def slices(r: Range, dz: float = 0.01, nx: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    """Slice heights z_k = (k + 1/2) dz over (0, rho_max) and their areas."""
    z = dz * (np.arange(int(np.ceil(r.rho_max / dz))) + 0.5)
    return z, np.asarray(slice_areas(z, r, nx))


def volume(r: Range, dz: float = 0.01, nx: int = 4000) -> dict:
    """Volume of the z > 0 Cartesian workspace as the paper computes it: sum_k A(z_k) dz (Sec. 4.6)."""
    z, area = slices(r, dz, nx)
    inside = z[area > 0]
    z_range = [float(inside.min() - dz / 2), float(inside.max() + dz / 2)] if inside.size else [0.0, 0.0]
    return {"volume": float(area.sum() * dz), "z": z, "area": area, "z_range": z_range}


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
    from .solution import Status
    from .statics import inverse

    axes, grid, candidate = _loaded_grid(r, spacing, pad)
    points = grid.reshape(-1, 3)
    todo = points[candidate]
    status = np.full(len(points), int(Status.OUTSIDE_WORKSPACE), dtype=np.int32)
    rho = np.full((len(points), 3), np.nan)
    found_status, found_rho = [], []
    for start in range(0, len(todo), chunk):
        e = inverse(todo[start : start + chunk], params, forces=forces, tripod=tripod, chunk=chunk)
        found_status.append(np.asarray(e.status))
        found_rho.append(np.asarray(e.rho))
        if progress is not None:
            progress(1)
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


def loaded_chunks(r: Range, spacing: float = 0.2, pad: float = 0.3, chunk: int = 256) -> int:
    """Number of solver chunks ``loaded_workspace`` will run (for a progress bar)."""
    return -(-int(_loaded_grid(r, spacing, pad)[2].sum()) // chunk)
