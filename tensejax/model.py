"""The interface between a mechanism and the engine: pure functions, nothing else.

A second mechanism needs a new file under ``mechanisms/`` that builds one :class:`Model`; a structure
described in a file builds one with :func:`tensejax.mechanisms.nodal.model`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple


class Description(NamedTuple):
    """What :attr:`Model.describe` reads off an equilibrium: the nodes (any pytree of positions), the
    tension of every cable and bar constraint (positive in tension) and every spring's length."""

    nodes: Any
    cable_tension: Any
    spring_length: Any


@dataclass(frozen=True, eq=False)
class Model:
    """A tensegrity mechanism as pure functions of ``q`` (generalised coordinates), ``u`` (the inputs:
    actuator lengths), ``params`` and ``loads`` (pytrees). Hashable by identity, so that it can be a
    static argument of ``jax.jit``; its fields are functions and sizes, never arrays.

    energy(q, u, params, loads) -> scalar: potential energy minus the work of the loads.
    constraints(q, u, params) -> (n_constraints,): length constraints (cables, bars), zero when satisfied.
    output(q, u, params) -> (n_out,): the effector pose.
    warm_start(u, params) -> (q0, ok): an equilibrium of the reference problem, exact, and whether it
        exists for these inputs.
    inverse_warm_start(x, params) -> (u0, ok): inputs that place the reference problem's output at x.
    reference(params, loads) -> (params0, loads0): the problem that ``warm_start`` solves exactly;
        load continuation goes linearly from it to the requested one.
    describe(q, lam, u, params) -> :class:`Description`: nodes, cable tensions and spring lengths at an
        equilibrium.
    admissible(lam, actuator_force) -> Status code: whether the multipliers (cable and bar forces) and
        the actuator forces dEta/du are admissible, CONVERGED if so; e.g. taut cables (lambda > 0) and
        compressed actuators (dEta/du > 0) for the 3-PUPS.
    """

    n_q: int
    n_constraints: int
    energy: Callable
    constraints: Callable
    output: Callable
    warm_start: Callable
    inverse_warm_start: Callable
    reference: Callable
    describe: Callable
    admissible: Callable
