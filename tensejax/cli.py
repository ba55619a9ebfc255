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


def _cmd_reproduce(args) -> int:
    from . import report
    from .progress import Progress

    with Progress("reproduce", len(report.ROWS) + len(report.FIGURES), delay=0.0) as bar:
        result = report.reproduce(args.out, progress=bar)
    if args.json:
        print_json(result)
    else:
        differs = [r for r in result["rows"] if r["verdict"] != "agreed"]
        print(f"wrote {args.out}/report.md, report.json and {len(result['figures'])} figures")
        print(f"{len(result['rows'])} claims: {len(result['rows']) - len(differs)} agreed, {len(differs)} differ")
        for r in differs:
            print(f"  differs: {r['claim']} ({r['where']})")
    return 0


def _add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper: figures 5-9, figures beyond it, and the paper-versus-tensejax report",
        description="Recompute everything the paper computes, with the paper's parameters (K = 1, L = sqrt(2)/2, "
        "psi = [2, 2, 2], actuator range [1.5, 3]), and write fig5..fig9 (PNG and PDF), the figures the paper could "
        "not make, report.md and report.json into --out. Nothing to configure.",
    )
    p.add_argument("--out", default="reproduce-out", help="output folder (default reproduce-out)")
    p.add_argument("--json", action="store_true", help="print the report rows as JSON")
    p.set_defaults(run=_cmd_reproduce)


# --- stiffness and maps ---------------------------------------------------------------------------


def _stiffness_dict(comp, params, method: str, df) -> dict:
    """The JSON object of ``tensejax stiffness --json`` at one configuration."""
    from . import stiffness
    from .equilibrium import Status

    status = Status(int(comp.status))
    pr = stiffness.principal(comp, params.K)
    d = {
        "method": method,
        "status": status.name.lower(),
        "message": status.message,
        "x": comp.equilibrium.x,
        "compliance": comp.blocks,
        "axis_stiffness": stiffness.axis_stiffness(comp, params.K),
        "principal": [
            {
                "node": i + 1,
                "stiffness": pr.stiffness[i],
                "directions": pr.directions[i],
                "actuator_angle_deg": float(pr.actuator_angle[i]),
            }
            for i in range(3)
        ],
    }
    if method == "fd":
        d["df"] = params.K / 1000.0 if df is None else df
    return d


def _cmd_stiffness(args) -> int:
    from . import stiffness

    params = params_from(args)
    forces, tripod = loads_from(args)
    rho = np.asarray(args.rho)
    if args.method == "exact":
        comp = stiffness.compliance(rho, params, forces=forces, tripod=tripod)
    else:
        comp = stiffness.fd_stiffness(rho, params, forces=forces, tripod=tripod, df=args.df)
    d = _stiffness_dict(comp, params, args.method, args.df)
    if args.json:
        print_json(d)
    else:
        principal = {f"C{p['node']}": p["stiffness"] for p in d["principal"]}
        angle = {f"C{p['node']}": p["actuator_angle_deg"] for p in d["principal"]}
        print(_table({**{k: d[k] for k in ("method", "status", "x", "axis_stiffness")}, "principal": principal}))
        print(_table({"e_max vs A_iC_i (deg)": angle}))
    return 0 if d["status"] == "converged" else EXIT_NO_EQUILIBRIUM


def _add_stiffness(sub) -> None:
    p = sub.add_parser(
        "stiffness",
        help="stiffness of the nodes C1..C3 at one configuration (exact, or the paper's finite differences)",
        description="Stiffness of the 3-PUPS at the nodes C1, C2, C3 (Sec. 3.4) for actuator lengths rho, under "
        "gravity and loads: compliance blocks C_ii, stiffness along X, Y, Z (Eq. 18, normalised by K) and "
        "principal stiffnesses and directions (largest first). --method exact linearises the equilibrium "
        "(KKT) system; --method fd is the paper's +-df finite difference (df = K/1000). "
        "Exit 0: stable equilibrium; 3: none found; 2: invalid input.",
    )
    p.add_argument(
        "--rho", nargs=3, type=positive_float, required=True, metavar=("R1", "R2", "R3"), help="actuator lengths"
    )
    add_params(p)
    p.add_argument("--method", choices=["exact", "fd"], default="exact", help="exact (default) or fd (Eq. 18)")
    p.add_argument("--df", type=positive_float, help="force increment of --method fd (default K/1000)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_cmd_stiffness)


def _cmd_map_stiffness(args) -> int:
    import json

    from . import stiffness
    from .progress import Progress

    params = params_from(args)
    forces, tripod = loads_from(args)
    if args.rho_min >= args.rho_max:
        raise InvalidInput("--rho-min must be smaller than --rho-max")
    with Progress("stiffness map", args.n * args.n) as bar:
        smap = stiffness.stiffness_map(
            args.z, args.n, args.rho_min, args.rho_max, args.node, params, forces=forces, tripod=tripod,
            extent=args.extent, method=args.method, df=args.df, progress=bar.update,
        )  # fmt: skip
    summary = stiffness.map_summary(smap)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(to_json({**smap._asdict(), "summary": summary}), f)
    if args.plot:
        from . import plot

        plot.save(plot.fig6_stiffness_maps(smap), args.plot)
    print_json(summary)
    return 0 if summary["points_inside"] > 0 else EXIT_NO_EQUILIBRIUM


def _add_map_stiffness(maps) -> None:
    p = maps.add_parser(
        "stiffness",
        help="stiffness of one node over a slice z = const of the Cartesian workspace (Fig. 6)",
        description="Stiffness of node C_NODE along X, Y, Z (Eq. 18, normalised by K) over an N x N grid of "
        "effector positions at height Z (Fig. 6): inverse statics with gravity and loads, then the exact "
        "compliance (or --method fd, the paper's finite differences). Points with rho outside "
        "[rho-min, rho-max] or without a stable equilibrium are masked. Prints a JSON summary (maxima and "
        "where); --json FILE writes the whole map, --plot FILE the three panels. Exit 3 if no point is inside.",
    )
    p.add_argument("--z", type=positive_float, default=2.0, help="height of the slice (default 2)")
    p.add_argument("--n", type=int, default=101, help="grid points per side (default 101)")
    p.add_argument("--rho-min", type=positive_float, default=1.5, help="shortest actuator length (default 1.5)")
    p.add_argument("--rho-max", type=positive_float, default=3.0, help="longest actuator length (default 3)")
    p.add_argument("--node", type=int, choices=[1, 2, 3], default=1, help="node C_i (default 1)")
    p.add_argument("--extent", type=positive_float, help="half-width of the grid (default sqrt(rho_max^2 - z^2))")
    p.add_argument("--method", choices=["exact", "fd"], default="exact", help="exact (default) or fd (Eq. 18)")
    p.add_argument("--df", type=positive_float, help="force increment of --method fd (default K/1000)")
    add_params(p)
    p.add_argument("--plot", metavar="FILE", help="write Fig. 6 (three panels) to FILE (.png, .pdf, ...)")
    p.add_argument("--json", metavar="FILE", help="write the map (grid, stiffness, rho, mask, status) to FILE")
    p.set_defaults(run=_cmd_map_stiffness)


MAPS = [_add_map_stiffness]  # `tensejax map <name>`: add a map by writing _add_map_<name>(maps)


def _add_map(sub) -> None:
    p = sub.add_parser(
        "map",
        help="maps over slices of the workspace (stiffness, ...)",
        description="Quantities mapped over a grid of configurations; one sub-command per quantity.",
    )
    maps = p.add_subparsers(dest="map", required=True, parser_class=_Parser)
    for add in MAPS:
        add(maps)


COMMANDS = [_add_solve, _add_inverse, _add_reproduce, _add_stiffness, _add_map]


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
