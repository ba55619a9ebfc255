"""What a solve returns: the per-point :class:`Status` codes and the :class:`Equilibrium` fields."""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import jax


class Status(IntEnum):
    """Per-point outcome of a solve; ``Status(code).message`` explains it."""

    CONVERGED = 0
    MAX_STEPS = 1
    NONFINITE = 2
    OUTSIDE_WORKSPACE = 3
    UNSTABLE = 4
    CABLE_SLACK = 5
    ACTUATOR_IN_TENSION = 6
    FOLD = 7
    JUMP = 8
    INVALID_INPUT = 9
    SADDLE = 10
    MAX_TRIPS = 11
    UNBALANCED = 12

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.CONVERGED: "converged under the full loads to a stable equilibrium (reduced Hessian positive definite) "
    "with every cable taut and every actuator or compression-only bar compressed",
    Status.MAX_STEPS: "Newton's method did not converge from the warm start",
    Status.NONFINITE: "the iteration produced a non-finite value",
    Status.OUTSIDE_WORKSPACE: "no reference equilibrium exists for these inputs (outside the workspace)",
    Status.UNSTABLE: "the equilibrium is not stable (reduced Hessian not positive definite); load_factor says how "
    "much of the load was reached",
    Status.CABLE_SLACK: "a cable went slack (non-positive tension)",
    Status.ACTUATOR_IN_TENSION: "an actuator or a compression-only bar went into tension",
    Status.FOLD: "load continuation could not proceed: the branch folds (no nearby equilibrium)",
    Status.JUMP: "load continuation could not proceed: the equilibrium jumps to another branch",
    Status.INVALID_INPUT: "non-finite inputs, parameters or loads",
    Status.SADDLE: "an equilibrium under the full loads, accepted by the paper's criterion, but not a minimum: "
    "the reduced Hessian is not positive definite",
    Status.MAX_TRIPS: "continuation ran out of Options.max_trips before reaching the full loads",
    Status.UNBALANCED: "the loads are not self-balanced at the equilibrium: a structure free to move rigidly is "
    "held there only by its gauge (its mean displacement and rotation), which carries their moment",
}


class Equilibrium(NamedTuple):
    """An equilibrium (or the last one reached) with everything a user reads off it, for any model: the
    3-PUPS (:func:`tensejax.solve`) and any structure (:func:`tensejax.tensegrity.solve`).

    Every field keeps the leading batch shape of the inputs. ``x`` is the output (the effector point; also
    ``output``), ``rho`` holds the inputs (the actuator lengths; solved for by the inverse problem; also
    ``inputs``), ``nodes`` the node positions (the 3-PUPS: a dict of A and C; a structure: (..., N, 3)),
    ``actuator_force`` is dEta/du (compression when positive), ``member_length`` and ``member_force`` every
    member's length and force, tension positive, in the model's member order (the 3-PUPS:
    :data:`tensejax.models.pups3.MEMBERS`; a structure: its description's), ``load_factor`` the fraction of
    the loads reached by continuation (1 when converged).
    """

    x: jax.Array
    q: jax.Array
    lam: jax.Array
    rho: jax.Array
    nodes: dict
    cable_tension: jax.Array
    actuator_force: jax.Array
    spring_length: jax.Array
    member_length: jax.Array
    member_force: jax.Array
    residual: jax.Array
    iterations: jax.Array
    min_reduced_hessian_eig: jax.Array
    stable: jax.Array
    status: jax.Array
    load_factor: jax.Array

    @property
    def output(self) -> jax.Array:
        """The output x (the name structures use)."""
        return self.x

    @property
    def inputs(self) -> jax.Array:
        """The inputs rho (the name structures use)."""
        return self.rho

    @property
    def equilibrium(self) -> Equilibrium:
        """The equilibrium itself (where structures kept the engine's result)."""
        return self
