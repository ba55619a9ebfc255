"""What every ``tensejax`` subcommand shares: exit codes, argument types, the mechanism options, JSON output."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

EXIT_INVALID = 2
EXIT_NO_EQUILIBRIUM = 3


class InvalidInput(ValueError):
    """Raised for input a user must change; reported as one line with exit code 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block, exit 2
        raise InvalidInput(f"{self.prog}: {message}")


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def positive_float(text: str) -> float:
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def add_params(p: argparse.ArgumentParser, loads: bool = True) -> None:
    """The mechanism parameters (paper defaults: K = 1, L = sqrt(2)/2, m = 0) and, optionally, loads."""
    g = p.add_argument_group("mechanism parameters (defaults: the paper's)")
    g.add_argument("--K", type=positive_float, default=1.0, help="transversal spring stiffness (default 1)")
    g.add_argument("--L", type=positive_float, default=0.5**0.5, help="cable length (default sqrt(2)/2)")
    g.add_argument("--m", type=finite_float, default=0.0, help="mass of each actuator sleeve and core (default 0)")
    g.add_argument("--g", type=finite_float, default=9.81, help="gravitational acceleration (default 9.81)")
    g.add_argument("--Lp", type=positive_float, default=1.0, help="sleeve and core length (default 1)")
    g.add_argument(
        "--base-ratio",
        type=positive_float,
        default=3**0.5 / 3,
        help="base spring stiffness / K (default sqrt(3)/3, Sec. 2)",
    )
    if loads:
        g.add_argument(
            "--force",
            nargs=4,
            action="append",
            metavar=("NODE", "FX", "FY", "FZ"),
            default=[],
            help="external force on node C_NODE (NODE 1..3; with --structure: a node name); repeatable",
        )
        g.add_argument(
            "--tripod",
            nargs=3,
            type=finite_float,
            metavar=("FX", "FY", "FZ"),
            help="force at the tripod apex (Sec. 3.3)",
        )


def params_from(args):
    from ..models.pups3 import Params

    if args.m < 0:
        raise InvalidInput("--m must be >= 0")
    return Params(K=args.K, L=args.L, m=args.m, g=args.g, Lp=args.Lp, base_ratio=args.base_ratio)


def loads_from(args):
    """(forces (3, 3), tripod (3,)) from --force and --tripod."""
    forces = np.zeros((3, 3))
    for node, *components in args.force:
        if node not in ("1", "2", "3"):
            raise InvalidInput(f"--force NODE must be 1, 2 or 3, got {node!r}")
        try:
            forces[int(node) - 1] += [finite_float(c) for c in components]
        except argparse.ArgumentTypeError as err:
            raise InvalidInput(f"--force: {err}") from None
    tripod = np.zeros(3) if args.tripod is None else np.asarray(args.tripod)
    return forces, tripod


def to_json(obj):
    """JSON-ready copy: arrays to nested lists, NaN to null."""
    if isinstance(obj, dict):
        return {k: to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):
        return to_json(np.asarray(obj).tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def print_json(obj) -> None:
    print(json.dumps(to_json(obj), indent=2))


def table(d: dict) -> str:
    """A human-readable listing of a JSON object: one key a line, arrays to 6 digits."""

    def fmt(v):
        if isinstance(v, dict):
            return "\n" + "\n".join(f"    {k}: {fmt(w)}" for k, w in v.items())
        a = np.asarray(v)
        if a.dtype.kind == "f":
            return np.array2string(a, precision=6, suppress_small=True, max_line_width=100)
        return str(v)

    return "\n".join(f"{k:>24}: {fmt(v)}" for k, v in d.items())


def add_structure(p, *, loads: bool = True) -> None:
    """``--structure FILE`` and the options that go with it: ``--input NAME=VALUE`` (repeatable) and,
    with ``loads``, ``--force NODE FX FY FZ`` read by :func:`structure_from` (NODE a node name)."""
    g = p.add_argument_group("structure (instead of the 3-PUPS options)")
    g.add_argument("--structure", metavar="FILE", help="a structure description (JSON, docs/structures.md)")
    g.add_argument(
        "--input", action="append", default=[], metavar="NAME=VALUE", help="set an input of the structure; repeatable"
    )
    g.add_argument(
        "--solver",
        choices=("auto", "dense", "sparse"),
        default="auto",
        help="the dense engine or the sparse solver for large structures (auto: by size, docs/large.md)",
    )


def structure_from(args):
    """(Tensegrity, inputs dict, node loads dict or None) from ``--structure``, ``--input`` and
    ``--force``; InvalidInput for a file or value the user must change."""
    from ..analyses import tensegrity
    from ..engine.solution import Status

    if getattr(args, "rho", None) is not None:
        raise InvalidInput("--rho is for the 3-PUPS; a structure takes --input NAME=VALUE")
    try:
        t = tensegrity.prepare(args.structure, solver=getattr(args, "solver", "auto"))
    except ValueError as err:
        raise InvalidInput(str(err)) from None
    if t.status != Status.CONVERGED:
        raise InvalidInput(
            f"{args.structure}: no stable equilibrium found from the drawing ({Status(t.status).name.lower()})"
        )
    inputs = {}
    for item in args.input:
        name, sep, value = item.partition("=")
        if not sep:
            raise InvalidInput(f"--input must be NAME=VALUE, got {item!r}")
        if name not in t.structure.inputs:
            raise InvalidInput(f"--input: unknown input {name!r} (inputs: {', '.join(t.structure.inputs) or 'none'})")
        try:
            inputs[name] = finite_float(value)
        except argparse.ArgumentTypeError as err:
            raise InvalidInput(f"--input {name}: {err}") from None
    loads = None
    if getattr(args, "force", None):
        loads = {n: f.tolist() for n, f in zip(t.structure.node_names, t.structure.loads, strict=True)}
        for node, *components in args.force:
            if node not in t.structure.node_names:
                raise InvalidInput(f"--force: unknown node {node!r}")
            try:
                loads[node] = [finite_float(c) for c in components]
            except argparse.ArgumentTypeError as err:
                raise InvalidInput(f"--force: {err}") from None
    return t, inputs, loads
