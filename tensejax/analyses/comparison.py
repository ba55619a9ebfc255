"""Structures side by side: the same analyses (exact stiffness at a node, the allowable set of forces at
another, small vibrations, the workspace over an input grid) on several described structures, for
instance the 3-PUPS and the 3-PUPS reinforced by Knight's diagonal cables (the paper's Sec. 5).

:func:`analyse` runs them on one prepared structure at its described inputs; :func:`workspace_change`
compares two workspace maps on the same grid point by point.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..engine.solution import Status
from . import structures as analyses
from . import tensegrity, vibrations
from .loads import AllowableForces


class Analyses(NamedTuple):
    """What :func:`analyse` computes for one structure.

    principal_stiffness (3,): stiffness of ``node`` along the principal directions of its compliance
    block (Sec. 3.4), descending; allowable: the allowable set at ``load_node`` (Sec. 3.3); modes:
    the small vibrations about the equilibrium at the described inputs; workspace: the equilibria
    over the input grid (``inside`` where stable and admissible)."""

    principal_stiffness: np.ndarray
    allowable: AllowableForces
    modes: vibrations.Modes
    workspace: analyses.WorkspaceMap


def analyse(
    t: tensegrity.Tensegrity,
    *,
    node: str,
    load_node: str,
    axes: dict,
    rod_masses: dict | None = None,
    n_v1: int = 12,
    n_v2: int = 6,
    f_max: float = 5.0,
    resolution: float = 1e-3,
) -> Analyses:
    """Stiffness at ``node`` and the allowable set at ``load_node`` (``n_v1`` x ``n_v2`` directions up to
    ``f_max``, to ``resolution``) at the described inputs, the vibrations there with members as uniform
    rods of ``rod_masses`` (member name -> mass) on top of the node masses, and the workspace map over
    ``axes`` (input name -> grid values, as :func:`tensejax.analyses.workspace_map`)."""
    c = np.asarray(tensegrity.compliance(t, node).blocks[0])
    if not np.all(np.isfinite(c)):
        raise ValueError("the structure has no stable equilibrium at its described inputs")
    return Analyses(
        np.sort(1.0 / np.linalg.eigvalsh(c))[::-1],
        analyses.allowable_forces(t, load_node, n_v1=n_v1, n_v2=n_v2, f_max=f_max, resolution=resolution),
        analyses.modes(t, rod_masses=rod_masses),
        analyses.workspace_map(t, axes),
    )


class WorkspaceChange(NamedTuple):
    """Grid points of two workspace maps on one grid: ``kept`` inside both, ``lost`` inside the first
    only, ``gained`` inside the second only; ``lost_status`` counts the second map's statuses
    (names) at the lost points: why they left."""

    kept: np.ndarray
    lost: np.ndarray
    gained: np.ndarray
    lost_status: dict


def workspace_change(before: analyses.WorkspaceMap, after: analyses.WorkspaceMap) -> WorkspaceChange:
    """Compare two workspace maps computed over the same axes (:func:`tensejax.analyses.workspace_map`)."""
    same = before.axes.keys() == after.axes.keys() and all(
        np.array_equal(before.axes[k], after.axes[k]) for k in before.axes
    )
    if not same:
        raise ValueError("the two workspace maps are not over the same grid")
    a, b = np.asarray(before.inside), np.asarray(after.inside)
    why = np.asarray(after.equilibrium.status)[a & ~b]
    return WorkspaceChange(a & b, a & ~b, b & ~a, {Status(int(s)).name: int(np.sum(why == s)) for s in np.unique(why)})
