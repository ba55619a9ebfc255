"""Stiffness at the nodes (Sec. 3.4): exact compliance by linearising the KKT system (Eq. 14).

At an equilibrium z = (q, lambda) of F(z; theta) = 0, a force f on the loaded nodes c(q) enters the
Lagrangian (Eq. 13) as ``-f^T c``, so dF/df = -[G^T; 0] with G = dc/dq and

    dc/df = G J^{-1} [G^T; 0]        (J = dF/dz, the KKT matrix),

one factorisation of J for the 9 load components. The compliance block C_ii of node i is symmetric
positive semi-definite and the stiffness along a unit direction d, normalised as in Eq. 18, is
``1 / (K d^T C_ii d)``. :func:`fd_stiffness` reproduces the paper's finite-difference method
(Eq. 18, two extra loaded solves per node and axis) for comparison only.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..engine.batch import DEFAULT_CHUNK, broadcast_leaves, jit
from ..engine.continuation import Options
from ..engine.linalg import jacobi_eigh
from ..engine.solution import Equilibrium, Status
from ..models import pups3
from ..models import pups3_closed as closed
from ..models.pups3 import Params
from . import statics, subject
from .subject import Compliance, blocks
from .subject import node_response as node_response  # the model-agnostic core, public here (docs/stiffness.md)

#: the 3-PUPS's effector nodes C1, C2, C3 among its nodes (:data:`tensejax.models.pups3.NODES`): the nodes whose
#: compliance Sec. 3.4 asks for
C_NODES = tuple(pups3.NODES.index(f"C{i}") for i in (1, 2, 3))


def compliance_at(
    equilibrium: Equilibrium, params: Params = Params(), *, forces=None, tripod=None, chunk: int = DEFAULT_CHUNK
) -> Compliance:
    """Compliance at equilibria already solved (by ``tensejax.solve`` or ``tensejax.inverse``) under
    the same params and loads; points whose status is not CONVERGED get NaN."""
    rho, p, f, shape = statics.PUPS3.arguments(equilibrium.rho, params, (forces, tripod))
    full = statics.PUPS3.responses(equilibrium, C_NODES, p, f, shape, chunk)
    return Compliance(full=full, blocks=blocks(full), equilibrium=equilibrium, status=equilibrium.status)


def compliance(
    rho, params: Params = Params(), *, forces=None, tripod=None, options: Options | None = None
) -> Compliance:
    """Exact compliance of the 3-PUPS at the equilibria for actuator lengths ``rho`` (..., 3), under
    gravity and the given loads (forces (..., 3, 3) on C1..C3, tripod (..., 3)).

    Linearisation of the KKT system (Eq. 14) at each equilibrium (:func:`tensejax.analyses.subject.compliance`):
    one factorisation of J per point, 9 right-hand sides. Differentiable w.r.t. rho, every Params leaf and the
    loads (through the implicit equilibrium and through J).
    """
    opts = subject.solver_options(options)
    return subject.compliance(statics.PUPS3, C_NODES, rho, params, (forces, tripod), opts)


# --- stiffness from compliance --------------------------------------------------------------------


def direction_stiffness(blocks, directions, K) -> jax.Array:
    """Normalised stiffness 1 / (K d^T C d) (Eq. 18) of compliance blocks (..., 3, 3) along unit
    directions (..., 3); blocks, directions and K broadcast against each other (batch shapes)."""
    quad = jnp.einsum("...i,...ij,...j->...", directions, blocks, directions)
    return 1.0 / (jnp.asarray(K) * quad)


def axis_stiffness(comp: Compliance, K) -> jax.Array:
    """(..., 3 nodes, 3 axes): K_{Ci,x}, K_{Ci,y}, K_{Ci,z} = 1 / (K C_ii[a, a]) (Eq. 18)."""
    diag = jnp.diagonal(comp.blocks, axis1=-2, axis2=-1)
    return 1.0 / (jnp.asarray(K)[..., None, None] * diag)


class Principal(NamedTuple):
    """Principal stiffnesses of each node's compliance block (Sec. 3.4, Fig. 7).

    stiffness: (..., 3 nodes, 3) normalised stiffness along [e_max, e_int, e_min] (largest first).
    directions: (..., 3 nodes, 3, 3) rows e_max, e_int, e_min: eigenvectors of C_ii, each oriented
        with a non-negative component along the actuator axis A_iC_i.
    actuator_angle: (..., 3 nodes) angle in degrees between the line e_max and the actuator axis.
    """

    stiffness: jax.Array
    directions: jax.Array
    actuator_angle: jax.Array


@jit
def _eigh_blocks(blocks):
    """Eigenvalues (ascending) and eigenvectors of each 3 x 3 block (n, 3, 3) by Jacobi rotations, not a
    batched LAPACK syevd; one program per number of blocks (an eager vmap compiled the rotations' loop at
    every call)."""
    return jax.vmap(lambda b: jacobi_eigh(b, vectors=True))(blocks)


def principal(comp: Compliance, K) -> Principal:
    """Principal stiffnesses and directions from the eigen-decomposition of each C_ii: the direction
    of least compliance is the stiffest (e_max), the most compliant the softest (e_min)."""
    w, v = _eigh_blocks(comp.blocks.reshape((-1, 3, 3)))  # ascending compliance: descending stiffness
    w, v = w.reshape(comp.blocks.shape[:-1]), v.reshape(comp.blocks.shape)
    directions = jnp.swapaxes(v, -1, -2)
    nodes = comp.equilibrium.nodes
    axis = nodes["C"] - nodes["A"]
    axis = axis / jnp.linalg.norm(axis, axis=-1, keepdims=True)
    sign = jnp.where(jnp.einsum("...kj,...j->...k", directions, axis) < 0, -1.0, 1.0)
    directions = directions * sign[..., None]
    cos = jnp.clip(jnp.einsum("...j,...j->...", directions[..., 0, :], axis), -1.0, 1.0)
    K = jnp.asarray(K).reshape(jnp.shape(K) + (1, 1))
    return Principal(stiffness=1.0 / (K * w), directions=directions, actuator_angle=jnp.degrees(jnp.arccos(cos)))


# --- the paper's finite-difference method (comparison only) ---------------------------------------


def fd_stiffness(
    rho, params: Params = Params(), *, forces=None, tripod=None, df=None, options: Options | None = None
) -> Compliance:
    """The paper's method (Sec. 3.4, steps 1-4), for comparison only: the equilibrium at rho, then
    for every node C_i and axis two solves with +-df on that node and axis (df = K/1000 by default).

    Returns a :class:`Compliance` whose ``full`` is the central difference (c(+df) - c(-df)) / (2 df),
    so that ``axis_stiffness`` of it is exactly Eq. 18, K_{Ci,a} = 2 df / (K Delta c_{i,a}). All
    19 solves of every point go into one ``tensejax.solve`` call; given loads are the base load
    that +-df is added to (the paper uses none). Status: CONVERGED only if all 19 converged.
    """
    rho, params, loads, shape = statics.broadcast_points(rho, "rho", params, forces, tripod)
    df = params.K / 1000.0 if df is None else jnp.broadcast_to(jnp.asarray(df, dtype=float), shape)
    unit = jnp.eye(9).reshape(9, 3, 3)
    delta = jnp.concatenate([jnp.zeros((1, 3, 3)), unit, -unit]) * df[..., None, None, None]
    cases = shape + (19,)
    eq = statics.solve(
        jnp.broadcast_to(rho[..., None, :], cases + (3,)),
        broadcast_leaves(jax.tree.map(lambda a: a[..., None], params), cases, 0),
        forces=loads.forces[..., None, :, :] + delta,
        tripod=jnp.broadcast_to(loads.tripod[..., None, :], cases + (3,)),
        options=options,
    )
    c = eq.nodes["C"].reshape(shape + (19, 9))
    full = jnp.swapaxes(c[..., 1:10, :] - c[..., 10:, :], -1, -2) / (2.0 * df[..., None, None])
    failed = eq.status != Status.CONVERGED
    status = jnp.where(jnp.any(failed, axis=-1), jnp.max(eq.status, axis=-1), Status.CONVERGED).astype(jnp.int32)
    base = jax.tree.map(lambda a: a[len(shape) * (slice(None),) + (0,)], eq)
    return Compliance(full=full, blocks=blocks(full), equilibrium=base, status=status)


# --- all directions at one configuration (Fig. 7) -------------------------------------------------


class Sphere(NamedTuple):
    """Stiffness of one node in every direction: the radial surface r(d) = k(d) d of Fig. 7.

    directions: (n, 2n, 3) unit vectors on a polar (rows) x azimuth (columns) grid, poles included.
    stiffness: (n, 2n) normalised stiffness k(d) = 1 / (K d^T C_ii d).
    node: index i (1-based); center: (3,) position of C_i; actuator: (3,) unit axis A_iC_i;
    principal: the :class:`Principal` of that node (leading axis dropped); compliance: the full result.
    """

    directions: jax.Array
    stiffness: jax.Array
    node: int
    center: jax.Array
    actuator: jax.Array
    principal: Principal
    compliance: Compliance


def sphere_directions(n: int) -> jax.Array:
    """(n, 2n, 3) unit vectors: polar angle in [0, pi] (n rows), azimuth in [0, 2 pi] (2n columns)."""
    polar = jnp.linspace(0.0, jnp.pi, n)[:, None]
    azimuth = jnp.linspace(0.0, 2.0 * jnp.pi, 2 * n)[None, :]
    return jnp.stack(
        [jnp.sin(polar) * jnp.cos(azimuth), jnp.sin(polar) * jnp.sin(azimuth), jnp.cos(polar) + 0 * azimuth], axis=-1
    )


def sphere_stiffness(rho, node: int = 1, n: int = 48, params: Params = Params(), *, forces=None, tripod=None) -> Sphere:
    """k(d) over the sphere at node ``node`` (1..3) of the configuration ``rho`` (3,) (Fig. 7):
    one compliance evaluation, every direction by a quadratic form."""
    _check_node(node)
    comp = compliance(jnp.asarray(rho, dtype=float), params, forces=forces, tripod=tripod)
    d = sphere_directions(n)
    i = node - 1
    k = direction_stiffness(comp.blocks[i], d, params.K)
    a, c = comp.equilibrium.nodes["A"][i], comp.equilibrium.nodes["C"][i]
    pr = jax.tree.map(lambda x: x[i], principal(comp, params.K))
    return Sphere(d, k, node, c, (c - a) / jnp.linalg.norm(c - a), pr, comp)


def _check_node(node) -> None:
    if node not in (1, 2, 3):
        raise ValueError(f"node must be 1, 2 or 3, got {node!r}")


# --- stiffness maps on Cartesian slices (Fig. 6) --------------------------------------------------


class StiffnessMap(NamedTuple):
    """Axis stiffness of one node over a grid of effector positions at fixed z (Fig. 6).

    x: (nx,), y: (ny,) grid lines; arrays below are indexed [iy, ix].
    stiffness: (ny, nx, 3) K_{Ci,x}, K_{Ci,y}, K_{Ci,z} normalised by K (NaN where masked).
    blocks: (ny, nx, 3, 3) the compliance block C_ii (central differences for "fd").
    rho: (ny, nx, 3) actuator lengths from the inverse static problem.
    inside: (ny, nx) bool: converged stable equilibrium with every rho_i in [rho_min, rho_max].
    status: (ny, nx) int: the solver's Status (CONVERGED also where rho is out of range).
    """

    x: np.ndarray
    y: np.ndarray
    z: float
    node: int
    method: str
    stiffness: np.ndarray
    blocks: np.ndarray
    rho: np.ndarray
    inside: np.ndarray
    status: np.ndarray


MAP_CHUNK = 512  # points between two progress reports


def stiffness_map(
    z: float = 2.0,
    n: int = 101,
    rho_min: float = 1.5,
    rho_max: float = 3.0,
    node: int = 1,
    params: Params = Params(),
    *,
    forces=None,
    tripod=None,
    extent: float | None = None,
    method: str = "exact",
    df=None,
    progress=None,
) -> StiffnessMap:
    """Stiffness of node C_node over the slice z of the Cartesian workspace (Fig. 6).

    An n x n grid over x, y in [-extent, extent] (default sqrt(rho_max^2 - z^2), which encloses the
    slice); at each point the inverse static problem (Sec. 3.2, with gravity and loads) gives rho
    and the equilibrium, then the exact compliance (``method="exact"``) or the paper's finite
    differences (``"fd"``, Eq. 18). Points outside [rho_min, rho_max]^3 or without a stable
    equilibrium are masked. ``progress(k)`` is called after each chunk of k points.
    """
    _check_node(node)
    if method not in ("exact", "fd"):
        raise ValueError(f"method must be 'exact' or 'fd', got {method!r}")
    if not (z > 0 and 0 < rho_min < rho_max and n >= 2):
        raise ValueError(f"need z > 0, 0 < rho_min < rho_max and n >= 2, got z={z}, rho=[{rho_min}, {rho_max}], n={n}")
    if extent is None:
        extent = float(np.sqrt(max(rho_max**2 - z**2, 0.0)))
    if not extent > 0:
        raise ValueError(f"the slice z={z} lies above the actuator range (rho_max={rho_max})")
    statics.validate_params(params)
    xs = np.linspace(-extent, extent, n)
    X, Y = np.meshgrid(xs, xs)
    points = np.stack([X, Y, np.full_like(X, z)], axis=-1).reshape(-1, 3)
    parts = []
    for start in range(0, len(points), MAP_CHUNK):
        chunk = points[start : start + MAP_CHUNK]
        parts.append([np.asarray(a) for a in _map_chunk(chunk, node, params, forces, tripod, method, df)])
        if progress is not None:
            progress(len(chunk))
    stiff, blocks, rho, status = (np.concatenate(p).reshape((n, n) + p[0].shape[1:]) for p in zip(*parts, strict=True))
    inside = (status == Status.CONVERGED) & np.all((rho >= rho_min) & (rho <= rho_max), axis=-1)
    stiff = np.where(inside[..., None], stiff, np.nan)
    blocks = np.where(inside[..., None, None], blocks, np.nan)
    return StiffnessMap(xs, xs, float(z), node, method, stiff, blocks, rho, inside, status)


def _map_chunk(points, node, params, forces, tripod, method, df):
    """(stiffness (k, 3), block (k, 3, 3), rho (k, 3), status (k,)) of node C_node at effector points."""
    eq = statics.inverse(points, params, forces=forces, tripod=tripod)
    i = node - 1
    if method == "exact":
        comp = compliance_at(eq, params, forces=forces, tripod=tripod)
        return axis_stiffness(comp, params.K)[:, i], comp.blocks[:, i], eq.rho, eq.status
    fd = fd_stiffness(eq.rho, params, forces=forces, tripod=tripod, df=df)  # NaN rho: INVALID_INPUT
    status = jnp.where(eq.status == Status.CONVERGED, fd.status, eq.status)
    return axis_stiffness(fd, params.K)[:, i], fd.blocks[:, i], eq.rho, status


def map_summary(smap: StiffnessMap) -> dict:
    """Points inside the slice and, per axis, the largest and smallest stiffness and where they are."""
    out = {"z": smap.z, "node": smap.node, "method": smap.method, "points": int(smap.inside.size)}
    out["points_inside"] = int(smap.inside.sum())
    for a, name in enumerate("xyz"):
        k = smap.stiffness[..., a]
        if out["points_inside"] == 0:
            continue
        hi, lo = np.unravel_index(np.nanargmax(k), k.shape), np.unravel_index(np.nanargmin(k), k.shape)
        out[f"K_C{smap.node}{name}"] = {
            "max": float(k[hi]),
            "at_max": [float(smap.x[hi[1]]), float(smap.y[hi[0]])],
            "min": float(k[lo]),
            "at_min": [float(smap.x[lo[1]]), float(smap.y[lo[0]])],
        }
    return out


def vertical_actuator_xy(node: int, L) -> jax.Array:
    """Effector (x, y) at which A_iC_i is parallel to Z in the unloaded mechanism (Sec. 4.1:
    C_i = x + Q_e s'_i, A_i = s'_i), where the z-stiffness of C_i is infinite (Sec. 3.4)."""
    s = closed.effector_points(L)[node - 1]
    return (s - closed.rotation() @ s)[:2]
