"""The analyses, each on top of the engine's batched solves: statics (the 3-PUPS front end,
:mod:`~tensejax.analyses.statics`; any structure, :mod:`~tensejax.analyses.tensegrity`), stiffness, allowable
loads, workspaces and stability, vibrations, self-stress, sweeps. ``tensejax.analyses`` itself holds a
structure's allowable forces, workspace maps and modes (:mod:`~tensejax.analyses.structures`).
"""

from .structures import WorkspaceMap, allowable_forces, modes, workspace_map

__all__ = ["WorkspaceMap", "allowable_forces", "modes", "workspace_map"]
