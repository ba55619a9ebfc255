"""Structures in other tools' formats, read and written as descriptions (:class:`~.description.Structure`).

- **Matrices** (:func:`from_matrices`, :func:`to_matrices`), as TsgFEM and MOTES (node matrix ``N`` 3 x n,
  connectivity ``C_b``, ``C_s``: one row per member, -1 at its first node and +1 at its second) and tnsgrt
  (nodes 3 x n, members 2 x m) hold them: nodes, bars and strings given by their end nodes (0-based, or
  1-based with ``one_based``). Bars are rigid (their drawn length unless given) or elastic (``bar_EA``);
  strings are springs (``string_stiffness`` and ``string_rest_length``) or elastic cables (``string_EA`` with
  ``string_rest_length`` or ``string_prestress``). Every property is one number or one per member.
- **COMPAS networks** (:func:`from_compas`, :func:`to_compas`): the JSON of a ``compas.datastructures.Graph``
  or a JAX FDM ``FDNetwork`` (``network.to_json(path)``): node coordinates ``x, y, z``, supports
  ``is_support``, loads ``px, py, pz``, edges with force densities ``q``. An edge becomes a spring of
  stiffness ``q`` and rest length 0, the force density method's member (Schek 1974: the spring's force
  ``k l`` is ``q l``), so that the structure's equilibrium is the network's; an edge written by
  :func:`to_compas` keeps its member's type and numbers (its attributes ``tensejax``), and the network's
  attribute ``tensejax`` keeps what a network cannot hold (line and plane supports, masses, gravity,
  inputs, output, member order), so that a description goes there and back unchanged.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .description import Structure, from_dict


def _array(a, where: str, dtype=float) -> np.ndarray:
    try:
        out = np.asarray(a, dtype=dtype)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected an array of numbers") from None
    if dtype is float and not np.all(np.isfinite(out)):
        raise ValueError(f"{where}: must be finite")
    return out


def _nodes(nodes) -> np.ndarray:
    """(n, 3) positions from a 3 x n node matrix (an n x 3 one is accepted where n != 3)."""
    N = _array(nodes, "nodes")
    if N.ndim != 2 or 3 not in N.shape:
        raise ValueError(f"nodes: expected a 3 x n matrix, got shape {N.shape}")
    return N.T if N.shape[0] == 3 else N


def _ends(members, n: int, where: str, one_based: bool) -> np.ndarray:
    """(m, 2) node indices (0-based) of members given as index pairs (m x 2 or 2 x m) or as a connectivity
    matrix (m x n, -1 and +1 in each row)."""
    C = _array(members, where)
    if C.size == 0:
        return np.zeros((0, 2), dtype=int)
    if C.ndim != 2:
        raise ValueError(f"{where}: expected index pairs or a connectivity matrix, got shape {C.shape}")
    if C.shape[1] == n and n > 2 and np.all(np.isin(C, (-1, 0, 1))):
        if not (np.all(np.sum(C == -1, axis=1) == 1) and np.all(np.sum(C == 1, axis=1) == 1)):
            bad = int(np.flatnonzero((np.sum(C == -1, axis=1) != 1) | (np.sum(C == 1, axis=1) != 1))[0])
            raise ValueError(f"{where}: row {bad} of the connectivity matrix must hold one -1 and one +1")
        return np.stack([np.argmax(C == -1, axis=1), np.argmax(C == 1, axis=1)], axis=1)
    pairs = C if C.shape[1] == 2 else C.T if C.shape[0] == 2 else None
    if pairs is None or not np.all(pairs == np.round(pairs)):
        raise ValueError(f"{where}: expected m x 2 (or 2 x m) node indices or an m x n connectivity matrix")
    pairs = pairs.astype(int) - (1 if one_based else 0)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        first = 1 if one_based else 0
        raise ValueError(f"{where}: node indices must be in {first} .. {n - 1 + first} ({n} nodes)")
    return pairs


def _each(value, m: int, where: str) -> list:
    """One value per member from a number, a list of m numbers or None."""
    if value is None:
        return [None] * m
    a = _array(value, where)
    if a.ndim == 0:
        return [float(a)] * m
    if a.shape != (m,):
        raise ValueError(f"{where}: expected one number or {m} (one per member), got shape {a.shape}")
    return [float(v) for v in a]


def from_matrices(
    nodes,
    bars=(),
    strings=(),
    *,
    one_based: bool = False,
    fixed=(),
    node_names=None,
    bar_names=None,
    string_names=None,
    bar_length=None,
    bar_EA=None,
    bar_rest_length=None,
    string_stiffness=None,
    string_rest_length=None,
    string_EA=None,
    string_prestress=None,
    tension_only: bool = True,
    loads=None,
    masses=None,
    gravity=(0.0, 0.0, 0.0),
    output=(),
    name: str = "structure",
) -> Structure:
    """A description from matrices (module docstring): ``nodes`` 3 x n; ``bars`` and ``strings`` as index pairs
    or connectivity matrices; ``fixed`` the indices (or names) of fixed nodes; ``node_names`` (default N1 ..
    Nn); bars rigid of ``bar_length`` (default drawn) or elastic with ``bar_EA``; strings springs of
    ``string_stiffness`` (default 1) and ``string_rest_length`` (default 0), tension-only unless
    ``tension_only`` is false, or elastic cables with ``string_EA`` (and ``string_rest_length`` or
    ``string_prestress``); ``loads`` n x 3 (or 3 x n) node forces, ``masses`` (n,). Members come bars first,
    named ``bar_names`` and ``string_names`` (default bar1 .., string1 ..). Indices in ``fixed`` and ``output``
    follow ``one_based`` too."""
    x = _nodes(nodes)
    n = len(x)
    names = [f"N{k + 1}" for k in range(n)] if node_names is None else [str(v) for v in node_names]
    if len(names) != n or len(set(names)) != n:
        raise ValueError(f"node_names: expected {n} distinct names, got {len(names)}")
    index = lambda v, where: names[v - one_based] if isinstance(v, (int, np.integer)) else v  # noqa: E731
    b, s = _ends(bars, n, "bars", one_based), _ends(strings, n, "strings", one_based)
    bar_names = [f"bar{k + 1}" for k in range(len(b))] if bar_names is None else [str(v) for v in bar_names]
    string_names = [f"string{k + 1}" for k in range(len(s))] if string_names is None else list(map(str, string_names))
    if len(bar_names) != len(b) or len(string_names) != len(s):
        raise ValueError(f"bar_names, string_names: expected {len(b)} and {len(s)} names")
    members = []
    length, bEA = _each(bar_length, len(b), "bar_length"), _each(bar_EA, len(b), "bar_EA")
    rest = _each(bar_rest_length, len(b), "bar_rest_length")
    for k, (i, j) in enumerate(b):
        m = {"name": bar_names[k], "type": "bar", "nodes": [names[i], names[j]]}
        if bEA[k] is not None:
            m["EA"] = bEA[k]
            if rest[k] is not None:
                m["rest_length"] = rest[k]
        elif length[k] is not None:
            m["length"] = length[k]
        members.append(m)
    if string_EA is not None and string_stiffness is not None:
        raise ValueError("give string_EA (elastic cables) or string_stiffness (springs), not both")
    props = {
        "EA": _each(string_EA, len(s), "string_EA"),
        "stiffness": _each(1.0 if string_EA is None and string_stiffness is None else string_stiffness, len(s),
                           "string_stiffness"),
        "rest_length": _each(string_rest_length, len(s), "string_rest_length"),
        "prestress": _each(string_prestress, len(s), "string_prestress"),
    }  # fmt: skip
    for k, (i, j) in enumerate(s):
        m = {"name": string_names[k], "nodes": [names[i], names[j]]}
        m.update({key: v[k] for key, v in props.items() if v[k] is not None})
        if string_EA is None:
            m.update(type="spring", tension_only=bool(tension_only))
        else:
            m["type"] = "cable"
        members.append(m)
    d = {
        "name": name,
        "nodes": dict(zip(names, x.tolist(), strict=True)),
        "supports": {index(v, "fixed"): "fixed" for v in fixed},
        "members": members,
        "gravity": [float(v) for v in gravity],
        "output": [index(v, "output") for v in output],
    }
    if loads is not None:
        f = _nodes(loads)
        d["loads"] = {nm: v for nm, v in zip(names, f.tolist(), strict=True) if any(v)}
    if masses is not None:
        d["masses"] = {nm: v for nm, v in zip(names, _each(masses, n, "masses"), strict=True) if v}
    return from_dict(d)


def to_matrices(s: Structure, *, one_based: bool = False) -> dict:
    """The matrices of ``s`` (the keyword arguments of :func:`from_matrices`, as lists): ``nodes`` 3 x n,
    ``bars`` and ``strings`` m x 2 node indices, ``fixed``, ``node_names``, and the members' numbers. Holds
    structures whose supports are fixed or free, whose bars are rigid (or all elastic), whose strings are
    springs (or all elastic cables), without inputs: ValueError naming what it cannot hold."""
    if s.inputs:
        raise ValueError(f"matrices cannot hold inputs ({', '.join(s.inputs)})")
    for name, (kind, _) in zip(s.node_names, s.supports, strict=True):
        if kind not in ("fixed", "free"):
            raise ValueError(f"matrices hold fixed and free nodes only: node {name!r} is on a {kind}")
    bars = [m for m in s.members if m.type == "bar"]
    strings = [m for m in s.members if m.type != "bar"]
    for group, what in ((bars, "bars"), (strings, "strings")):
        if len({m.EA is not None for m in group}) > 1:
            raise ValueError(f"matrices hold {what} all rigid or all elastic, not both")
    if len({m.type for m in strings}) > 1:
        raise ValueError("matrices hold strings that are all springs or all cables, not both")
    if strings and strings[0].type == "cable" and strings[0].EA is None:
        raise ValueError(f"matrices hold elastic cables only (member {strings[0].name!r} is a rigid cable)")
    if any(m.compression_only for m in bars):
        raise ValueError("matrices cannot hold compression-only bars")
    if len({m.tension_only for m in strings if m.type == "spring"}) > 1:
        raise ValueError("matrices hold strings that are all tension-only or none")
    ends = lambda ms: [[m.i + one_based, m.j + one_based] for m in ms]  # noqa: E731
    out = {
        "nodes": np.asarray(s.positions).T.tolist(),
        "bars": ends(bars),
        "strings": ends(strings),
        "one_based": one_based,
        "fixed": [k + one_based for k, (kind, _) in enumerate(s.supports) if kind == "fixed"],
        "node_names": list(s.node_names),
        "bar_names": [m.name for m in bars],
        "string_names": [m.name for m in strings],
        "gravity": np.asarray(s.gravity).tolist(),
        "loads": np.asarray(s.loads).tolist(),
        "masses": [float(v) for v in s.masses],
        "output": [k + one_based for k in s.output],
        "name": s.name,
    }
    if bars and bars[0].EA is not None:
        out["bar_EA"] = [m.EA for m in bars]
    elif bars:
        out["bar_length"] = [m.length for m in bars]
    if strings and strings[0].EA is not None:
        out["string_EA"] = [m.EA for m in strings]
    elif strings:
        out["string_stiffness"] = [m.stiffness for m in strings]
        out["tension_only"] = strings[0].tension_only
    if any(m.prestress is not None for m in strings):
        if not all(m.prestress is not None for m in strings):
            raise ValueError("matrices hold strings given all by prestress or all by rest length")
        out["string_prestress"] = [m.prestress for m in strings]
    elif strings:
        out["string_rest_length"] = [m.rest_length for m in strings]
    if any(m.prestress is not None for m in bars):
        raise ValueError("matrices cannot hold bars given by prestress")
    if bars and bars[0].EA is not None:
        out["bar_rest_length"] = [m.rest_length for m in bars]
    return out


def from_compas(network) -> Structure:
    """A description from a COMPAS network (module docstring): the path of its JSON file, or the JSON object
    (a ``compas.datastructures.Graph`` or JAX FDM ``FDNetwork`` as ``to_json`` writes it, or its ``data``)."""
    if isinstance(network, (str, Path)):
        path = Path(network)
        try:
            network = json.loads(path.read_text())
        except OSError as err:
            raise ValueError(f"cannot read network file {str(path)!r}: {err.strerror}") from None
        except json.JSONDecodeError as err:
            raise ValueError(f"{path.name}: not valid JSON ({err.msg} at line {err.lineno})") from None
    data = network.get("data", network) if isinstance(network, dict) else None
    if not isinstance(data, dict) or not isinstance(data.get("node"), dict) or not isinstance(data.get("edge"), dict):
        raise ValueError("a COMPAS network's JSON needs 'node' and 'edge' objects (in 'data')")
    node_default = data.get("default_node_attributes", {})
    edge_default = data.get("default_edge_attributes", {})
    extra = data.get("attributes", {}).get("tensejax", {})
    names, nodes, supports, loads = {}, {}, {}, {}
    for key, attrs in data["node"].items():
        a = {**node_default, **(attrs or {})}
        name = str(a.get("name", key))
        names[str(key)] = name
        try:
            nodes[name] = [float(a["x"]), float(a["y"]), float(a["z"])]
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"network node {key!r}: needs numbers x, y, z") from None
        if a.get("is_support"):
            supports[name] = "fixed"
        f = [float(a.get(c, 0.0) or 0.0) for c in ("px", "py", "pz")]
        if any(f):
            loads[name] = f
    members = []
    for u, row in data["edge"].items():
        for v, attrs in (row or {}).items():
            if str(u) not in names or str(v) not in names:
                raise ValueError(f"network edge ({u}, {v}): unknown node")
            a = {**edge_default, **(attrs or {})}
            ends = [names[str(u)], names[str(v)]]
            if "tensejax" in a:
                members.append({**a["tensejax"], "nodes": ends})
                continue
            q = a.get("q", 0.0)
            if not isinstance(q, (int, float)) or isinstance(q, bool) or q <= 0:
                raise ValueError(
                    f"network edge ({u}, {v}): force density q must be > 0 (a spring of stiffness q), got {q!r}"
                )
            members.append({"name": f"edge{u}_{v}", "type": "spring", "nodes": ends, "stiffness": float(q)})
    if "order" in extra:
        rank = {name: k for k, name in enumerate(extra["order"])}
        members.sort(key=lambda m: rank.get(m.get("name"), len(rank)))
    supports.update(extra.get("supports", {}))
    d = {"name": extra.get("name", "network"), "nodes": nodes, "supports": supports, "members": members,
         "loads": loads, "gravity": extra.get("gravity", [0.0, 0.0, 0.0])}  # fmt: skip
    d.update({k: extra[k] for k in ("masses", "inputs", "output") if k in extra})
    return from_dict(d)


def to_compas(s: Structure) -> dict:
    """The JSON object of ``s`` as a JAX FDM ``FDNetwork``, a ``compas.datastructures.Graph`` (``Graph.from_json``
    and ``FDNetwork.from_json`` read it; :func:`from_compas` reads it back unchanged): nodes 0 .. n-1 with ``name``,
    ``x, y, z``, ``is_support`` (fixed nodes) and loads ``px, py, pz``; one edge per member, ``q`` its stiffness
    where it is a spring of rest length 0 (the force density method's member); ValueError where two members
    join the same two nodes (a network holds one edge per pair)."""
    d = s.to_dict()
    node = {}
    for k, name in enumerate(s.node_names):
        x, y, z = (float(v) for v in s.positions[k])
        a = {"name": name, "x": x, "y": y, "z": z, "is_support": s.supports[k][0] == "fixed"}
        a.update({c: float(f) for c, f in zip(("px", "py", "pz"), s.loads[k], strict=True) if f != 0})
        node[str(k)] = a
    edge = {str(k): {} for k in range(len(s.node_names))}
    seen = {}
    for m, md in zip(s.members, d["members"], strict=True):
        pair = frozenset((m.i, m.j))
        if pair in seen:
            raise ValueError(
                f"a COMPAS network holds one edge per pair of nodes: members {seen[pair]!r} and {m.name!r} both join "
                f"{s.node_names[m.i]!r} and {s.node_names[m.j]!r}"
            )
        seen[pair] = m.name
        a = {"tensejax": {k: v for k, v in md.items() if k != "nodes"}}
        if m.type == "spring" and m.rest_length == 0 and not isinstance(m.stiffness, str):
            a["q"] = float(m.stiffness)
        edge[str(m.i)][str(m.j)] = a
    extra = {k: d[k] for k in ("name", "gravity", "masses", "inputs", "output")}
    extra["supports"] = {n: v for n, v in d["supports"].items() if v != "fixed"}
    extra["order"] = [m.name for m in s.members]
    return {
        "dtype": "jax_fdm.datastructures/FDNetwork",
        "inheritance": ["compas.datastructures/Graph"],  # what COMPAS reads where JAX FDM is not installed
        "data": {
            "attributes": {"name": s.name, "tensejax": extra},
            "default_node_attributes": {"x": 0.0, "y": 0.0, "z": 0.0, "is_support": False},
            "default_edge_attributes": {},
            "node": node,
            "edge": edge,
            "max_node": len(s.node_names) - 1,
        },
    }
