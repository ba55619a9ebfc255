"""The ``tensejax`` command. Every subcommand has --help, --json, the paper's parameters as defaults,
exit 2 with a one-line message on invalid input, and exit 3 when no stable equilibrium is found."""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

EXIT_INVALID = 2
EXIT_NO_EQUILIBRIUM = 3


class InvalidInput(ValueError):
    """Raised for input a user must change; reported as one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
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
            help="external force on node C_NODE (NODE 1..3); repeatable",
        )
        g.add_argument(
            "--tripod",
            nargs=3,
            type=finite_float,
            metavar=("FX", "FY", "FZ"),
            help="force at the tripod apex (Sec. 3.3)",
        )


def params_from(args):
    from .mechanisms.pups3 import Params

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


# --- solve and inverse ----------------------------------------------------------------------------


def equilibrium_dict(e) -> dict:
    """The JSON object of one equilibrium (keys of ``tensejax solve --json``)."""
    from .equilibrium import Status

    return {
        "status": Status(int(e.status)).name.lower(),
        "message": Status(int(e.status)).message,
        "x": e.x,
        "q": e.q,
        "lambda": e.lam,
        "rho": e.rho,
        "nodes": {"A": e.nodes["A"], "C": e.nodes["C"]},
        "cable_tension": e.cable_tension,
        "actuator_force": e.actuator_force,
        "spring_length": e.spring_length,
        "residual": float(e.residual),
        "iterations": int(e.iterations),
        "min_reduced_hessian_eig": float(e.min_reduced_hessian_eig),
        "stable": bool(e.stable),
        "load_factor": float(e.load_factor),
    }


def _table(d: dict) -> str:
    def fmt(v):
        if isinstance(v, dict):
            return "\n" + "\n".join(f"    {k}: {fmt(w)}" for k, w in v.items())
        a = np.asarray(v)
        if a.dtype.kind == "f":
            return np.array2string(a, precision=6, suppress_small=True, max_line_width=100)
        return str(v)

    return "\n".join(f"{k:>24}: {fmt(v)}" for k, v in d.items())


def _cmd_equilibrium(args, inverse: bool) -> int:
    from . import statics

    params = params_from(args)
    forces, tripod = loads_from(args)
    if inverse:
        if args.x[2] <= 0:
            raise InvalidInput("--x: z must be > 0 (the z > 0 branch, Eq. 24)")
        e = statics.inverse(np.asarray(args.x), params, forces=forces, tripod=tripod, criterion=args.criterion)
    else:
        e = statics.solve(np.asarray(args.rho), params, forces=forces, tripod=tripod, criterion=args.criterion)
    d = equilibrium_dict(e)
    if not inverse:
        d.pop("rho")
    print_json(d) if args.json else print(_table(d))
    return 0 if d["status"] == "converged" else EXIT_NO_EQUILIBRIUM


def _add_solve(sub) -> None:
    p = sub.add_parser(
        "solve",
        help="direct static problem: the equilibrium for given actuator lengths",
        description="Direct static problem (Sec. 3.1): the stable equilibrium for actuator lengths rho, under "
        "gravity and external loads, from the closed-form unloaded equilibrium by load continuation. "
        "Exit 0: converged to a stable equilibrium; 3: none found (the status says why); 2: invalid input.",
    )
    p.add_argument(
        "--rho",
        nargs=3,
        type=positive_float,
        required=True,
        metavar=("R1", "R2", "R3"),
        help="actuator lengths rho_1..rho_3",
    )
    _add_common(p)
    p.set_defaults(run=lambda a: _cmd_equilibrium(a, inverse=False))


def _add_inverse(sub) -> None:
    p = sub.add_parser(
        "inverse",
        help="inverse static problem: actuator lengths that put the effector at x",
        description="Inverse static problem (Sec. 3.2): actuator lengths rho and the equilibrium that place the "
        "effector at x (Eqs. 14, 16) under gravity and loads, warm-started by Eqs. 26-28. Exit codes as solve.",
    )
    p.add_argument(
        "--x", nargs=3, type=finite_float, required=True, metavar=("X", "Y", "Z"), help="effector position (z > 0)"
    )
    _add_common(p)
    p.set_defaults(run=lambda a: _cmd_equilibrium(a, inverse=True))


def _add_common(p) -> None:
    add_params(p)
    p.add_argument(
        "--criterion",
        choices=["exact", "paper"],
        default="exact",
        help="stability criterion during load continuation (default exact)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")


COMMANDS = [_add_solve, _add_inverse]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="tensejax", description="Statics of tensegrity mechanisms: the 3-PUPS of Arsenault and Gosselin."
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv=None) -> int:
    sys.exit(run(argv))


def run(argv=None) -> int:
    """Run the command line ``argv`` and return its exit code."""
    try:
        args = build_parser().parse_args(argv)
        return args.run(args)
    except InvalidInput as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_INVALID
    except ValueError as err:  # raised by validation before tracing
        print(f"error: {str(err).splitlines()[0]}", file=sys.stderr)
        return EXIT_INVALID
