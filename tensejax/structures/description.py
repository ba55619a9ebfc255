"""A tensegrity structure as a user describes it: nodes, supports, members, masses, loads, inputs.

The description is JSON (:func:`load`, :func:`from_dict`) or Python (:class:`Builder`, same
vocabulary). Everything is validated here, before any tracing: a :class:`ValueError` names the
offending entry. Node positions are the user's drawing, an initial guess and not an equilibrium; a
``line`` (``plane``) support keeps its node on the line (plane) through the drawn position with that
direction (normal). Any numeric field of a member (``length``, ``stiffness``, ``rest_length``) or a
node mass may be the name of an entry of ``inputs``; actuators are bars whose length is an input.

Members as engineers give them: a bar or cable with an axial stiffness ``EA`` is elastic (a spring of
stiffness ``EA / rest_length``; a cable is then tension-only), its ``rest_length`` given or following from
its ``prestress``, the force (tension positive) at the drawn length ``l``: ``rest_length = EA l / (EA +
prestress)``. A spring may give ``prestress`` instead of ``rest_length`` too: ``rest_length = l - prestress /
stiffness``. Units are the user's, consistent (no unit is assumed): lengths, forces, EA a force.

Supports and an output are optional. A structure whose supports leave it rigid-body motions (a free-standing
one has six) is held by as many linear conditions on its nodal displacements (:func:`rigid_motions`), which
carry no force when the loads are self-balanced; loads that are not are refused.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MEMBER_TYPES = ("bar", "cable", "spring")
SUPPORTS = ("free", "fixed", "line", "plane")
_KEYS = {"name", "nodes", "supports", "members", "masses", "gravity", "loads", "inputs", "output"}
_MEMBER_KEYS = {
    "bar": {"name", "type", "nodes", "length", "compression_only", "EA", "rest_length", "prestress"},
    "cable": {"name", "type", "nodes", "length", "EA", "rest_length", "prestress"},
    "spring": {"name", "type", "nodes", "stiffness", "rest_length", "tension_only", "prestress"},
}


@dataclass(frozen=True)
class Member:
    """One member: ``i``, ``j`` node indices; ``length`` (rigid bar, cable), ``stiffness`` and
    ``rest_length`` (spring, elastic bar or cable) are numbers or input names. A rigid cable must stay taut;
    a ``compression_only`` bar must stay compressed (an actuator that can only push); a ``tension_only``
    spring (and an elastic cable) carries no force below its rest length. ``EA`` and ``prestress`` are kept
    as given (None: not given); an elastic member's ``stiffness`` and ``rest_length`` follow from them
    (module docstring)."""

    name: str
    type: str
    i: int
    j: int
    length: float | str | None = None
    stiffness: float | str | None = None
    rest_length: float | str | None = None
    tension_only: bool = False
    compression_only: bool = False
    EA: float | None = None
    prestress: float | None = None

    @property
    def elastic(self) -> bool:
        """Whether the member is a spring of the model (a spring, or a bar or cable with ``EA``); the others are
        length constraints."""
        return self.type == "spring" or self.EA is not None


@dataclass(frozen=True, eq=False)
class Structure:
    """A validated description. ``positions`` (N, 3) is the drawing; ``supports[k]`` is
    ``(kind, direction)`` with kind in :data:`SUPPORTS` and a unit direction (line) or normal (plane);
    ``masses`` (N,) numbers or input names; ``loads`` (N, 3); ``output`` node indices whose mean is the
    effector point (none: no effector, and the mean of every node stands for it); ``inputs`` name -> value, in
    file order."""

    name: str
    node_names: tuple[str, ...]
    positions: np.ndarray
    supports: tuple[tuple[str, np.ndarray | None], ...]
    members: tuple[Member, ...]
    masses: tuple[float | str, ...]
    gravity: np.ndarray
    loads: np.ndarray
    inputs: dict = field(default_factory=dict)
    output: tuple[int, ...] = ()

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(self.inputs)

    def node(self, name: str) -> int:
        """Index of the node called ``name`` (ValueError naming it if unknown)."""
        try:
            return self.node_names.index(name)
        except ValueError:
            raise ValueError(f"unknown node {name!r} (nodes: {', '.join(self.node_names)})") from None

    def load_array(self, loads=None) -> np.ndarray:
        """Node loads (N, 3) from None (the described ones), a dict node name -> [fx, fy, fz] (the others zero) or
        an array."""
        if loads is None:
            return np.asarray(self.loads, dtype=float)
        if isinstance(loads, dict):
            f = np.zeros_like(np.asarray(self.loads, dtype=float))
            for name, v in loads.items():
                f[self.node(name)] = np.asarray(v, dtype=float)
            return f
        return np.asarray(loads, dtype=float)

    def weights(self) -> np.ndarray:
        """The nodes' weights (N, 3): masses (input-driven ones at their described value) times gravity."""
        mass = np.array([self.inputs[m] if isinstance(m, str) else m for m in self.masses], dtype=float)
        return mass[:, None] * np.asarray(self.gravity, dtype=float)

    def member(self, name: str) -> int:
        names = [m.name for m in self.members]
        if name not in names:
            raise ValueError(f"unknown member {name!r}")
        return names.index(name)

    def to_dict(self) -> dict:
        """The JSON description of this structure (:func:`from_dict` reads it back)."""
        supports = {}
        for name, (kind, d) in zip(self.node_names, self.supports, strict=True):
            if kind == "fixed":
                supports[name] = "fixed"
            elif kind != "free":
                supports[name] = {kind: d.tolist()}
        members = []
        for m in self.members:
            d = {"name": m.name, "type": m.type, "nodes": [self.node_names[m.i], self.node_names[m.j]]}
            given = {"prestress": m.prestress} if m.prestress is not None else {"rest_length": m.rest_length}
            if m.type == "spring":
                d.update(stiffness=m.stiffness, **given, tension_only=m.tension_only)
            elif m.EA is not None:
                d.update(EA=m.EA, **given)
                if m.compression_only:
                    d["compression_only"] = True
            else:
                d["length"] = m.length
                if m.compression_only:
                    d["compression_only"] = True
            members.append(d)
        return {
            "name": self.name,
            "nodes": {n: p.tolist() for n, p in zip(self.node_names, self.positions, strict=True)},
            "supports": supports,
            "members": members,
            "masses": {n: m for n, m in zip(self.node_names, self.masses, strict=True) if m != 0.0},
            "gravity": self.gravity.tolist(),
            "loads": {n: f.tolist() for n, f in zip(self.node_names, self.loads, strict=True) if np.any(f != 0)},
            "inputs": dict(self.inputs),
            "output": [self.node_names[k] for k in self.output],
        }


def _number(value, where: str, inputs: dict, *, rule: str = "", allow_input: bool = True):
    """A finite number satisfying ``rule`` ("> 0", ">= 0" or ""), or the name of a given input."""
    if isinstance(value, str):
        if not allow_input:
            raise ValueError(f"{where}: expected a number, got {value!r}")
        if value not in inputs:
            raise ValueError(f"{where}: input {value!r} is referenced but not given in 'inputs'")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{where}: must be finite, got {value}")
    if rule == "> 0" and value <= 0:
        raise ValueError(f"{where}: must be positive, got {value}")
    if rule == ">= 0" and value < 0:
        raise ValueError(f"{where}: must not be negative, got {value}")
    return value


def _vector(value, where: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"{where}: expected [x, y, z], got {value!r}")
    return np.array([_number(v, where, {}, allow_input=False) for v in value])


def _unit(value, where: str) -> np.ndarray:
    d = _vector(value, where)
    norm = np.linalg.norm(d)
    if norm == 0:
        raise ValueError(f"{where}: the direction must not be zero")
    return d / norm


def _object(d, key: str) -> dict:
    value = d.get(key, {})
    if not isinstance(value, dict):
        raise ValueError(f"'{key}' must be an object (name: value), got {type(value).__name__}")
    return value


def _member(m: dict, name: str, kind: str, i: int, j: int, drawn: float, inputs: dict) -> Member:
    """The :class:`Member` of entry ``m`` (validated; ``drawn`` the distance of its nodes in the drawing)."""
    where = f"member {name!r}"
    number = lambda key, rule, **kw: _number(m[key], f"{where} {key}", inputs, rule=rule, **kw)  # noqa: E731
    if "rest_length" in m and "prestress" in m:
        raise ValueError(f"{where}: give 'rest_length' or 'prestress', not both")
    prestress = number("prestress", "", allow_input=False) if "prestress" in m else None
    if kind == "spring":
        if "stiffness" not in m:
            raise ValueError(f"{where}: a spring needs a 'stiffness'")
        k = number("stiffness", "> 0", allow_input=prestress is None)
        rest = number("rest_length", ">= 0") if "rest_length" in m else 0.0
        if prestress is not None:
            rest = drawn - prestress / k
            if rest < 0:
                raise ValueError(f"{where}: prestress {prestress} stretches it beyond its drawn length {drawn:g}")
        return Member(name, kind, i, j, stiffness=k, rest_length=rest, tension_only=m.get("tension_only", False),
                      prestress=prestress)  # fmt: skip
    only = {"compression_only": m.get("compression_only", False)}
    if "EA" not in m:
        for key in ("rest_length", "prestress"):
            if key in m:
                raise ValueError(f"{where}: '{key}' needs an axial stiffness 'EA' (a rigid {kind} has a 'length')")
        length = m.get("length", drawn)
        return Member(name, kind, i, j, length=_number(length, f"{where} length", inputs, rule="> 0"), **only)
    if "length" in m:
        raise ValueError(f"{where}: an elastic {kind} (with 'EA') takes 'rest_length' or 'prestress', not 'length'")
    EA = number("EA", "> 0", allow_input=False)
    rest = number("rest_length", "> 0", allow_input=False) if "rest_length" in m else drawn
    if prestress is not None:
        if EA + prestress <= 0:
            raise ValueError(f"{where}: prestress {prestress} would need a rest length <= 0 (EA = {EA})")
        rest = EA * drawn / (EA + prestress)
    return Member(name, kind, i, j, stiffness=EA / rest, rest_length=rest, tension_only=kind == "cable",
                  EA=EA, prestress=prestress, **only)  # fmt: skip


def from_dict(d: dict) -> Structure:
    """Validate a description (the JSON object of the structures guide) and return a :class:`Structure`."""
    if not isinstance(d, dict):
        raise ValueError("a structure description must be a JSON object")
    unknown = set(d) - _KEYS
    if unknown:
        raise ValueError(f"unknown key {sorted(unknown)[0]!r} (keys: {', '.join(sorted(_KEYS))})")
    inputs = _object(d, "inputs")
    for k, v in inputs.items():
        _number(v, f"inputs.{k}", {}, allow_input=False)
    inputs = {k: float(v) for k, v in inputs.items()}
    nodes = _object(d, "nodes")
    if not nodes:
        raise ValueError("'nodes' is empty: a structure needs nodes")
    names = tuple(nodes)
    positions = np.stack([_vector(p, f"nodes.{n}") for n, p in nodes.items()])
    index = {n: k for k, n in enumerate(names)}

    def node(name, where):
        if not isinstance(name, str) or name not in index:
            raise ValueError(f"{where}: unknown node {name!r}")
        return index[name]

    supports = [("free", None)] * len(names)
    for n, s in _object(d, "supports").items():
        k = node(n, f"supports.{n}")
        if s in ("fixed", "free"):
            supports[k] = (s, None)
        elif isinstance(s, dict) and len(s) == 1 and next(iter(s)) in ("line", "plane"):
            kind, direction = next(iter(s.items()))
            supports[k] = (kind, _unit(direction, f"supports.{n}.{kind}"))
        else:
            raise ValueError(
                f'supports.{n}: unknown support {s!r} ("fixed", {{"line": [dx, dy, dz]}}, {{"plane": [nx, ny, nz]}})'
            )

    members_in = d.get("members", [])
    if not isinstance(members_in, list) or not members_in:
        raise ValueError("'members' must be a non-empty list")
    members, seen = [], set()
    for pos, m in enumerate(members_in):
        if not isinstance(m, dict):
            raise ValueError(f"members[{pos}]: expected an object, got {m!r}")
        name = str(m.get("name", pos))
        where = f"member {name!r}"
        if name in seen:
            raise ValueError(f"{where}: duplicate member name")
        seen.add(name)
        kind = m.get("type")
        if kind not in MEMBER_TYPES:
            raise ValueError(f"{where}: unknown member type {kind!r} (one of {', '.join(MEMBER_TYPES)})")
        extra = set(m) - _MEMBER_KEYS[kind]
        if extra:
            raise ValueError(f"{where}: unknown key {sorted(extra)[0]!r} for a {kind}")
        ends = m.get("nodes")
        if not isinstance(ends, (list, tuple)) or len(ends) != 2:
            raise ValueError(f"{where}: 'nodes' must be two node names")
        i, j = node(ends[0], where), node(ends[1], where)
        if i == j:
            raise ValueError(f"{where}: joins node {ends[0]!r} to itself")
        for flag in ("tension_only", "compression_only"):
            if not isinstance(m.get(flag, False), bool):
                raise ValueError(f"{where}: '{flag}' must be true or false")
        drawn = float(np.linalg.norm(positions[j] - positions[i]))
        members.append(_member(m, name, kind, i, j, drawn, inputs))
    for k, v in inputs.items():
        if v <= 0 and any(k in (m.length, m.stiffness) for m in members):
            raise ValueError(f"inputs.{k}: a length or stiffness must be positive, got {v}")

    masses = [0.0] * len(names)
    for n, v in _object(d, "masses").items():
        masses[node(n, f"masses.{n}")] = _number(v, f"masses.{n}", inputs, rule=">= 0")
    loads = np.zeros((len(names), 3))
    for n, f in _object(d, "loads").items():
        loads[node(n, f"loads.{n}")] = _vector(f, f"loads.{n}")
    gravity = _vector(d.get("gravity", [0.0, 0.0, -9.81]), "gravity")
    out = d.get("output", [])
    if not isinstance(out, list):
        raise ValueError("'output' must be a list of node names (the effector point is their mean)")
    output = tuple(node(n, "output") for n in out)
    return Structure(
        name=str(d.get("name", "structure")),
        node_names=names,
        positions=positions,
        supports=tuple(supports),
        members=tuple(members),
        masses=tuple(masses),
        gravity=gravity,
        loads=loads,
        inputs=inputs,
        output=output,
    )


EXAMPLES = Path(__file__).parent / "examples"


def examples() -> list[str]:
    """Names of the shipped example descriptions (``tensejax/structures/examples/*.json``)."""
    return sorted(p.stem for p in EXAMPLES.glob("*.json"))


def example_path(name: str) -> Path:
    """The file of a shipped example (:func:`examples` lists them)."""
    path = EXAMPLES / f"{name}.json"
    if not path.is_file():
        raise ValueError(f"unknown example {name!r} (examples: {', '.join(examples())})")
    return path


def load(path) -> Structure:
    """Read and validate a JSON description file, or a shipped example by name (:func:`examples`)."""
    if isinstance(path, str) and not path.endswith(".json") and path in examples():
        path = example_path(path)
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ValueError(f"cannot read structure file {str(path)!r}: {err.strerror}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path.name}: not valid JSON ({err.msg} at line {err.lineno})") from None
    return from_dict(d)


class Builder:
    """Build a description in Python with the file's vocabulary::

    b = Builder("x")
    b.node("A", [0, 0, 0], support="fixed").node("B", [1, 0, 0], support={"line": [1, 0, 0]})
    b.bar("A", "B", length="rho")
    s = b.input("rho", 1.0).output("B").build()
    """

    def __init__(self, name: str = "structure"):
        self.d = {"name": name, "nodes": {}, "supports": {}, "members": [], "masses": {}, "loads": {}, "inputs": {}}

    def node(self, name: str, position, *, support=None, mass=None, load=None) -> Builder:
        self.d["nodes"][name] = [float(v) for v in position]
        if support is not None:
            self.d["supports"][name] = support
        if mass is not None:
            self.d["masses"][name] = mass
        if load is not None:
            self.d["loads"][name] = [float(v) for v in load]
        return self

    def _member(self, kind: str, a: str, b: str, name, **fields) -> Builder:
        m = {"type": kind, "nodes": [a, b], **{k: v for k, v in fields.items() if v is not None}}
        if name is not None:
            m["name"] = name
        self.d["members"].append(m)
        return self

    def bar(self, a: str, b: str, *, length=None, name=None, compression_only: bool = False, EA=None,
            rest_length=None, prestress=None) -> Builder:  # fmt: skip
        """A rigid bar of ``length`` (default drawn), or an elastic one with ``EA`` (and ``rest_length`` or
        ``prestress``)."""
        return self._member("bar", a, b, name, length=length, compression_only=compression_only or None, EA=EA,
                            rest_length=rest_length, prestress=prestress)  # fmt: skip

    def cable(self, a: str, b: str, *, length=None, name=None, EA=None, rest_length=None, prestress=None) -> Builder:
        """A rigid cable of ``length`` (default drawn), or an elastic one with ``EA`` (and ``rest_length`` or
        ``prestress``)."""
        return self._member("cable", a, b, name, length=length, EA=EA, rest_length=rest_length, prestress=prestress)

    def spring(self, a: str, b: str, *, stiffness, rest_length=None, tension_only=False, name=None,
               prestress=None) -> Builder:  # fmt: skip
        """A spring of ``stiffness`` and ``rest_length`` (default 0) or ``prestress``."""
        return self._member("spring", a, b, name, stiffness=stiffness, rest_length=rest_length,
                            tension_only=tension_only, prestress=prestress)  # fmt: skip

    def input(self, name: str, value: float) -> Builder:
        self.d["inputs"][name] = value
        return self

    def gravity(self, g) -> Builder:
        self.d["gravity"] = [float(v) for v in g]
        return self

    def output(self, *nodes: str) -> Builder:
        self.d["output"] = list(nodes)
        return self

    def build(self) -> Structure:
        return from_dict(self.d)
