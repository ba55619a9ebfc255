"""Analyses of a prepared structure (:mod:`tensejax.tensegrity`) beyond one equilibrium: the allowable set
of forces at a node (Sec. 3.3, Eq. 17), the workspace over a grid of inputs, the small vibrations about
its equilibria. Each is one batch of the structure's solves (:func:`tensejax.tensegrity.solve`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ..engine.batch import DEFAULT_CHUNK, Point, map_points
from ..engine.linalg import eigh
from ..engine.model import Model
from ..engine.solution import Status
from ..models import arrays, nodal
from . import large, loads, tensegrity, vibrations
from .described import inputs_of
from .tensegrity import Tensegrity


def allowable_forces(
    t: Tensegrity,
    node: str,
    inputs=None,
    *,
    v1=None,
    v2=None,
    n_v1: int = 24,
    n_v2: int = 12,
    criterion: str = "exact",
    f_max: float = 10.0,
    resolution: float = 1e-3,
    chunk: int = DEFAULT_CHUNK,
) -> loads.AllowableForces:
    """The allowable set of forces at ``node`` (Sec. 3.3, for any structure) at one configuration:
    for each direction (v1, v2) of Eq. 17, the largest magnitude (in force units, up to ``f_max``)
    with an admissible, continuously evolving stable equilibrium, on top of the described loads
    and gravity. One batched continuation of the force from 0 to f_max per direction; it stops in
    (t, t + dt) f_max with dt < 2 min_increment, so the limit is bracketed to ``resolution``."""
    tensegrity.require_reference(t)
    loads.validate_search(criterion, f_max, resolution)
    k = t.structure.node(node)
    if arrays.unbalanced(t.layout, np.eye(3)[:, None, :] * (np.arange(len(t.structure.node_names)) == k)[:, None], 0.0,
                        np.zeros(3)):  # fmt: skip
        raise ValueError(
            f"structure {t.structure.name!r} may translate rigidly (its supports allow it): a force at one node is "
            "not self-balanced, so it has no allowable set of forces; support it"
        )
    v1, v2, d = loads.direction_grid(v1, v2, n_v1, n_v2)
    u = np.broadcast_to(np.asarray(inputs_of(t, inputs)), (len(d), len(t.inputs)))
    base = np.asarray(t.loads)

    def at_node(m, d):
        f = np.broadcast_to(base, (len(m),) + base.shape).copy()
        f[:, k] += m[:, None] * d
        return f

    found, status = loads.limits(t, u, None, at_node, d, criterion, f_max, resolution, one_pass=True, chunk=chunk)
    shape = (len(v1), len(v2))
    return loads.AllowableForces(v1, v2, found.reshape(shape), status.reshape(shape), criterion, resolution, f_max)


class WorkspaceMap(NamedTuple):
    """Equilibria over a grid of inputs: ``axes`` name -> grid values of each varied input (the others
    stay as described); every field of ``equilibrium`` has the grid's shape (one axis per varied
    input, in the order given); ``inside`` where the status is CONVERGED (a stable, admissible
    equilibrium): the workspace."""

    axes: dict
    equilibrium: tensegrity.StructureEquilibrium
    inside: np.ndarray


def workspace_map(t: Tensegrity, axes: dict, *, params=None, loads=None, criterion: str | None = None) -> WorkspaceMap:
    """Batched solves over the grid spanned by ``axes`` (input name -> 1-D values): the workspace of
    the structure under its parameters and loads, with the effector point and a status per point."""
    values = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in axes.items()}
    if not values or any(v.ndim != 1 or v.size == 0 for v in values.values()):
        raise ValueError("axes must map input names to non-empty 1-D arrays of values")
    grids = np.meshgrid(*values.values(), indexing="ij")
    e = tensegrity.solve(t, dict(zip(values, grids, strict=True)), params=params, loads=loads, criterion=criterion)
    return WorkspaceMap(values, e, np.asarray(e.status) == Status.CONVERGED)


def _mass(model, q, u, p, rods):
    """The nodal model's mass matrix: node masses and, with ``rods``, members as uniform thin rods."""
    return nodal.mass_matrix(model.data, u, p, rods)


def _free_modes(model, centre, combos, rows, q, lam, u, p, f, rods):
    """:func:`_modes` of a structure that may move rigidly: its r rigid motions at the equilibrium (``combos`` of
    the rigid fields about ``centre``, :func:`tensejax.models.arrays.rigid_motions`) first, omega^2 = 0 and unit
    modal mass, then the elastic modes, M-orthogonal to them: the gauge constraints (placed by ``rows`` (C, r))
    are replaced by M-orthogonality to the rigid motions, so that the elastic frequencies are those of the free
    structure."""
    d = model.data
    M = nodal.mass_matrix(d, u, p, rods)
    S = d.T.T @ (arrays.rigid_fields(nodal.positions(d, q), centre) @ combos)  # (n_q, r) the rigid motions in q
    ortho = (M @ S).T
    ortho = ortho / jnp.linalg.norm(ortho, axis=1, keepdims=True)
    linear = d.linear * (1.0 - jnp.sum(rows, axis=1))[:, None] + rows @ ortho
    mass = lambda q, u, p: M  # noqa: E731  (constant: the coordinates are linear in q)
    w2, shapes = vibrations.natural_modes(Model(model.kind, d._replace(linear=linear)), mass, q, lam, u, p, f)
    g, Q = eigh(S.T @ M @ S)
    rigid = (S @ Q / jnp.sqrt(g)).T
    return jnp.concatenate([jnp.zeros(len(g)), w2]), jnp.concatenate([rigid, shapes])


def modes(
    t: Tensegrity,
    inputs=None,
    *,
    params=None,
    loads=None,
    rod_masses=None,
    criterion: str | None = None,
    count: int | None = None,
) -> vibrations.Modes:
    """Small vibrations of a structure about its equilibria at ``inputs`` (as :func:`solve`): natural
    frequencies and mode shapes (in q) from Z^T H Z v = omega^2 Z^T M Z v on the tangent space of the
    bars and cables (:func:`tensejax.vibrations.natural_modes`), M from the node masses and, with
    ``rod_masses`` (member name -> mass), members as uniform thin rods. M must be positive definite on
    the tangent space (every moving node carries mass or is carried by a massive rod): elsewhere the
    frequencies are NaN and the status INVALID_INPUT. A structure that may move rigidly
    (:func:`tensejax.models.arrays.rigid_motions`; six motions when free-standing) has those first, with
    omega = 0 and ``rigid`` true; its elastic modes are those of the free structure (M-orthogonal to them).
    ``count``: the lowest ``count`` modes only (default: all; on the sparse solver, :mod:`tensejax.analyses.large`,
    :data:`SPARSE_MODES`, by Lanczos, for a structure held by its supports)."""
    if count is not None and not (isinstance(count, (int, np.integer)) and count >= 1):
        raise ValueError(f"count must be a whole number >= 1, got {count!r}")
    if isinstance(t, large.Large):
        return _large_modes(t, inputs, params, loads, rod_masses, criterion, count or SPARSE_MODES)
    rods = np.zeros(t.bucket.members)
    rods[: len(t.structure.members)] = _rod_masses(t, rod_masses)
    eq = tensegrity.solve(t, inputs, params=params, loads=loads, criterion=criterion)
    e = eq.equilibrium
    _, p, f, shape = t.arguments(e.rho, params, loads)
    lay = t.layout
    padded = e._replace(q=lay.pad_q(e.q), lam=lay.pad_lam(e.lam))
    rods = np.broadcast_to(rods, shape + rods.shape)
    r = len(lay.gauge)
    if r:
        rows = np.zeros((t.bucket.constraints, r))
        rows[np.arange(lay.pinned, lay.first), np.arange(r)] = 1.0
        shared = (t.model, t.structure.positions.mean(axis=0), lay.combos, rows)
        args = (padded.q, padded.lam, e.rho, p, f, rods)
        w2, shapes = map_points(Point(_free_modes), args, shape, t.chunk(DEFAULT_CHUNK), shared=shared)
    else:
        w2, shapes = vibrations.frequencies(t, _mass, padded, p, f, rods, shape)
    k = lay.n_q - len(lay.constraints)  # the structure's own modes come first (its rigid motions before them)
    k = min(k, count or k)
    w2, shapes = w2[..., :k], shapes[..., :k, lay.coordinates]
    rigid = np.arange(k) < r
    return vibrations.modes_result(e, w2, shapes, jnp.all(jnp.isfinite(w2), axis=-1), rigid)


#: the modes the sparse solver computes when ``count`` is not given
SPARSE_MODES = 6


def _rod_masses(t, rod_masses) -> np.ndarray:
    rods = np.zeros(len(t.structure.members))
    for name, m in (rod_masses or {}).items():
        if not (np.isfinite(m) and m >= 0):
            raise ValueError(f"rod mass of member {name!r} must be a finite mass >= 0, got {m}")
        rods[t.structure.member(name)] = m
    return rods


def _large_modes(t, inputs, params, loads, rod_masses, criterion, count):
    if len(t.layout.gauge):
        tensegrity.dense_only(t, "modes of a structure free to move rigidly")
    rods = _rod_masses(t, rod_masses)
    e = tensegrity.solve(t, inputs, params=params, loads=loads, criterion=criterion)
    _, p, f, _ = t.arguments(e.rho, params, loads)
    w2, shapes, massive = large.modes(t, e, p, f, rods, count)
    w2, shapes, massive = jnp.asarray(w2), jnp.asarray(shapes), jnp.asarray(massive)
    return vibrations.modes_result(e, w2, shapes, massive, np.zeros(w2.shape[-1], bool))
