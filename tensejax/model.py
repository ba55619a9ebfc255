"""The interface between a mechanism and the engine: pure functions, nothing else.

A second mechanism needs a new file under ``mechanisms/`` that builds one :class:`Model`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple


class Model(NamedTuple):
    """A tensegrity mechanism as pure functions of ``q`` (generalised coordinates), ``u`` (actuator
    inputs), ``params`` and ``loads`` (pytrees).

    energy(q, u, params, loads) -> scalar: potential energy minus the work of the loads.
    constraints(q, u, params) -> (n_constraints,): cable constraints, zero when satisfied; a cable is
        taut when its multiplier is positive.
    output(q, u, params) -> (n_out,): the effector pose.
    warm_start(u, params) -> (q0, ok): an equilibrium of the reference problem, exact, and whether it
        exists for these inputs.
    inverse_warm_start(x, params) -> (u0, ok): inputs that place the reference problem's output at x.
    reference(params, loads) -> (params0, loads0): the problem that ``warm_start`` solves exactly;
        load continuation goes linearly from it to the requested one.
    describe(q, lam, u, params) -> dict: named quantities at an equilibrium (nodes, cable_tension,
        spring_length).
    """

    n_q: int
    n_constraints: int
    n_inputs: int
    energy: Callable
    constraints: Callable
    output: Callable
    warm_start: Callable
    inverse_warm_start: Callable
    reference: Callable
    describe: Callable
