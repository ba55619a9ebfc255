"""The interface between a mechanism and the engine: pure functions and the data they read, nothing else.

A :class:`Model` is a :class:`Kind` (the functions and the sizes, static: what a compiled program is traced
from) and its ``data`` (a pytree of arrays: what the program reads at run time). The 3-PUPS has no data; a
structure described in a file is all data (:func:`tensejax.models.nodal.model`), so that one compiled
program serves every structure of a size. A second mechanism needs a new file under ``models/`` that
builds one :class:`Model`, and a :class:`~tensejax.analyses.subject.Subject` for the front end (docs/engine.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax


class Description(NamedTuple):
    """What :attr:`Model.describe` reads off an equilibrium: the nodes (any pytree of positions), the
    tension of every cable and bar constraint (positive in tension), every spring's length, and the length
    and force (tension positive) of every member in the model's member order."""

    nodes: Any
    cable_tension: Any
    spring_length: Any
    member_length: Any
    member_force: Any


@dataclass(frozen=True)
class Kind:
    """The static part of a model: its functions, each taking the model's ``data`` first, and its sizes.
    Equal kinds trace to the same programs; ``name`` stands for the functions in the text of cache keys
    (:mod:`tensejax.engine.cache`), so each module names its kinds apart.

    energy(data, q, u, params, loads) -> scalar: potential energy minus the work of the loads.
    constraints(data, q, u, params) -> (n_constraints,): length constraints (cables, bars), zero when satisfied.
    output(data, q, u, params) -> (n_out,): the effector pose.
    warm_start(data, u, params) -> (q0, ok): an equilibrium of the reference problem, exact, and whether it
        exists for these inputs.
    inverse_warm_start(data, x, params) -> (u0, ok): inputs that place the reference problem's output at x.
    reference(data, params, loads) -> (params0, loads0): the problem that ``warm_start`` solves exactly;
        load continuation goes linearly from it to the requested one.
    describe(data, q, lam, u, params, actuator_force) -> :class:`Description`: nodes, cable tensions, spring
        lengths, member lengths and forces at an equilibrium (``actuator_force``: dEta/du there).
    admissible(data, lam, actuator_force) -> Status code: whether the multipliers (cable and bar forces) and
        the actuator forces dEta/du are admissible, CONVERGED if so; e.g. taut cables (lambda > 0) and
        compressed actuators (dEta/du > 0) for the 3-PUPS.
    padded(data) -> (n_q,) float or None: 1 for the coordinates that only pad the model to its size (their
        energy is q^2 / 2 and no load acts on them), read by the eigenvalue tests; None for a model without.
    nodes(data, q, u) -> (N, 3): every node's position, the points whose compliance an analysis asks for.
    """

    name: str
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
    padded: Callable | None = None
    nodes: Callable | None = None

    def __repr__(self) -> str:
        return f"Kind({self.name}, n_q={self.n_q}, n_constraints={self.n_constraints})"


@jax.tree_util.register_pytree_node_class
class Model:
    """A :class:`Kind` with its ``data``: a pytree whose leaves are the data's arrays, so that a program
    taking a model as an argument reads them at run time and serves every model of the same kind. Its
    methods are the kind's functions with the data bound."""

    def __init__(self, kind: Kind, data: Any = ()):
        self.kind, self.data = kind, data

    def tree_flatten(self):
        return (self.data,), self.kind

    @classmethod
    def tree_unflatten(cls, kind, children):
        return cls(kind, children[0])

    @property
    def n_q(self) -> int:
        return self.kind.n_q

    @property
    def n_constraints(self) -> int:
        return self.kind.n_constraints

    def energy(self, q, u, params, loads):
        return self.kind.energy(self.data, q, u, params, loads)

    def constraints(self, q, u, params):
        return self.kind.constraints(self.data, q, u, params)

    def output(self, q, u, params):
        return self.kind.output(self.data, q, u, params)

    def warm_start(self, u, params):
        return self.kind.warm_start(self.data, u, params)

    def inverse_warm_start(self, x, params):
        return self.kind.inverse_warm_start(self.data, x, params)

    def reference(self, params, loads):
        return self.kind.reference(self.data, params, loads)

    def describe(self, q, lam, u, params, actuator_force) -> Description:
        return self.kind.describe(self.data, q, lam, u, params, actuator_force)

    def admissible(self, lam, actuator_force):
        return self.kind.admissible(self.data, lam, actuator_force)

    def nodes(self, q, u):
        return self.kind.nodes(self.data, q, u)

    def padded(self):
        return None if self.kind.padded is None else self.kind.padded(self.data)


@dataclass(frozen=True)
class dataless:
    """A function of a model without data in the signature of :class:`Kind`: the data argument dropped."""

    fn: Callable

    def __call__(self, data, *args):
        return self.fn(*args)
