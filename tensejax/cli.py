"""The ``tensejax`` command. Every subcommand has --help, --json, the paper's parameters as defaults,
exit 2 with a one-line message on invalid input, and exit 3 when no stable equilibrium is found."""

from __future__ import annotations

import argparse
import json
import math
import os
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

    with Progress("reproduce", len(report.SECTIONS), delay=0.0) as bar:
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


# --- forces: allowable external force sets (Sec. 3.3) --------------------------------------------


def _cmd_forces(args) -> int:
    from . import loads
    from .progress import Progress

    params = params_from(args)
    if args.direction is not None:
        v1, v2 = [args.direction[0]], [args.direction[1]]
    else:
        if args.n_v1 < 1 or args.n_v2 < 1:
            raise InvalidInput("--n-v1 and --n-v2 must be >= 1")
        v1, v2 = loads.default_grid(args.n_v1, args.n_v2)
    total = loads.progress_total(len(v1) * len(v2), params, args.f_max, args.resolution)
    with Progress("allowable forces", total) as bar:
        r = loads.allowable_forces(
            args.rho, params, v1=v1, v2=v2, criterion=args.criterion, f_max=args.f_max,
            resolution=args.resolution, progress=bar.update,
        )  # fmt: skip
    if args.direction is not None:
        d = {"max_force": float(r.max_force[0, 0]), "reason": str(r.reason[0, 0])}
    else:
        d = {"v1": r.v1, "v2": r.v2, "max_force": r.max_force, "reason": r.reason.tolist()}
    d["criterion"] = r.criterion
    if args.plot:
        from . import plot

        if args.direction is not None:
            raise InvalidInput("--plot needs a grid of directions, not --direction")
        plot.save(plot.fig5_allowable_forces(r), args.plot)
    if args.json:
        print_json(d)
    elif args.direction is not None:
        print(f"max |f_T|/K = {d['max_force']:.4f} ({d['reason']}, criterion {r.criterion})")
    else:
        i, j = np.unravel_index(np.argmax(r.max_force), r.max_force.shape)
        k, m = np.unravel_index(np.argmin(r.max_force), r.max_force.shape)
        print(
            f"{r.max_force.size} directions, criterion {r.criterion}: |f_T|/K from {r.max_force[k, m]:.4f} "
            f"(v1={r.v1[k]:.4f}, v2={r.v2[m]:.4f}) to {r.max_force[i, j]:.4f} (v1={r.v1[i]:.4f}, v2={r.v2[j]:.4f})"
        )
        names, counts = np.unique(r.reason, return_counts=True)
        print("limited by: " + ", ".join(f"{n} {c}" for n, c in zip(names, counts, strict=True)))
    return 0


def _add_forces(sub) -> None:
    p = sub.add_parser(
        "forces",
        help="allowable external force set (Fig. 5): the largest tripod force in every direction",
        description="Allowable set of external forces (Sec. 3.3, Fig. 5): for each direction (v1, v2) of the "
        "force f_T at the tripod apex (Eq. 17), the largest |f_T|/K with taut cables, compressed actuators and a "
        "continuously evolving stable equilibrium (criterion exact: reduced Hessian positive definite; paper: "
        "Newton converges, no jump). Default grid 72 x 36 over -pi < v1 <= pi, -pi/2 < v2 <= pi/2. Reasons: "
        "cable_slack, actuator_in_tension, unstable, no_convergence, jump (f_max: not limited below --f-max). "
        "Exit 0; 2 on invalid input.",
    )
    p.add_argument(
        "--rho", nargs=3, type=positive_float, default=[2.0, 2.0, 2.0], metavar=("R1", "R2", "R3"),
        help="actuator lengths (default 2 2 2)",
    )  # fmt: skip
    p.add_argument("--n-v1", type=int, default=72, help="number of v1 values (default 72)")
    p.add_argument("--n-v2", type=int, default=36, help="number of v2 values (default 36)")
    p.add_argument(
        "--direction", nargs=2, type=finite_float, metavar=("V1", "V2"), help="one direction (radians) instead"
    )
    p.add_argument("--f-max", type=positive_float, default=10.0, help="largest |f_T|/K searched (default 10)")
    p.add_argument("--resolution", type=positive_float, default=1e-4, help="resolution on |f_T|/K (default 1e-4)")
    add_params(p, loads=False)
    p.add_argument(
        "--criterion", choices=["exact", "paper"], default="exact", help="stability criterion (default exact)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE", help="write the Fig. 5 surface and boundary to FILE (png, pdf, svg)")
    p.set_defaults(run=_cmd_forces)


# --- workspace: actuator and Cartesian workspaces (Secs. 4.5, 4.6), loaded workspace ---------------


def _cmd_workspace(args) -> int:
    from . import workspace as ws
    from .equilibrium import Status
    from .progress import Progress

    rng = ws.validate_range(ws.Range(L=args.L, rho_min=args.rho_min, rho_max=args.rho_max))
    if args.actuator:
        return _actuator_workspace(args, rng)
    if args.nx < 1 or args.samples < 1:
        raise InvalidInput("--nx and --samples must be >= 1")
    params = params_from(args)
    forces, tripod = loads_from(args)
    loaded = params.m * params.g != 0 or np.any(forces) or np.any(tripod)
    chunks = ws.loaded_chunks(rng, args.spacing) if loaded else 0
    with Progress("workspace", 2 + chunks) as bar:
        v = ws.volume(rng, args.dz, args.nx)
        bar.update(1)
        mc = ws.volume_monte_carlo(rng, args.samples)
        bar.update(1)
        d = {
            "L": rng.L, "rho_min": rng.rho_min, "rho_max": rng.rho_max, "dz": args.dz,
            "volume": v["volume"], "volume_both_sides": 2 * v["volume"],
            "volume_check": mc["volume"], "volume_check_stderr": mc["stderr"],
            "volume_check_method": f"Monte Carlo, {mc['samples']} uniform samples in the bounding box",
            "relative_difference": abs(v["volume"] - mc["volume"]) / v["volume"],
            "z_range": v["z_range"],
            "slices": [{"z": float(z), "area": float(a)} for z, a in zip(v["z"], v["area"], strict=True) if a > 0],
        }  # fmt: skip
        if loaded:
            lw = ws.loaded_workspace(rng, params, forces=forces, tripod=tripod, spacing=args.spacing,
                                     progress=bar.update)  # fmt: skip
            names = {int(k): k.name for k in Status}
            codes, counts = np.unique(lw["status"], return_counts=True)
            d["loaded"] = {
                "volume": lw["volume"], "unloaded_volume_same_grid": lw["unloaded_volume_same_grid"],
                "spacing": lw["spacing"], "solved_points": lw["solved"],
                "statuses": {names[int(c)]: int(n) for c, n in zip(codes, counts, strict=True)},
                "slices": [{"z": float(z), "area": float(a)} for z, a in zip(lw["z"], lw["area"], strict=True)],
            }  # fmt: skip
    if args.plot:
        from . import plot

        if loaded:
            fig = plot.loaded_vs_unloaded(lw)
        else:
            fig = plot.fig9_cartesian_slices(ws.figure_slices(rng, v["z_range"]), rng, v["volume"])
        plot.save(fig, args.plot)
    if args.json:
        print_json(d)
    else:
        print(f"Cartesian workspace (z > 0), L = {rng.L:.6g}, rho in [{rng.rho_min:g}, {rng.rho_max:g}]:")
        print(
            f"  volume {d['volume']:.4f} (slices, dz = {args.dz:g}); check {mc['volume']:.4f} +- {mc['stderr']:.4f} "
            f"(Monte Carlo); both sides of z = 0: {2 * d['volume']:.4f}"
        )
        print(f"  z range {d['z_range'][0]:.3f} .. {d['z_range'][1]:.3f}, {len(d['slices'])} slices")
        if loaded:
            print(
                f"  loaded: volume {d['loaded']['volume']:.4f} (grid {args.spacing:g}; unloaded on the same grid "
                f"{d['loaded']['unloaded_volume_same_grid']:.4f}); statuses {d['loaded']['statuses']}"
            )
    return 0


def _actuator_workspace(args, rng) -> int:
    import jax.numpy as jnp

    from . import workspace as ws
    from .mechanisms import pups3_closed as closed

    if args.n < 2:
        raise InvalidInput("--n must be >= 2")
    inside = np.asarray(ws.in_actuator_workspace(ws.actuator_grid(rng, args.n), rng))
    cube = (rng.rho_max - rng.rho_min) ** 3
    d = {
        "L": rng.L, "rho_min": rng.rho_min, "rho_max": rng.rho_max, "n": args.n,
        "fraction_inside": float(inside.mean()), "actuator_volume": float(inside.mean() * cube),
        "singular_vertices": ws.singular_vertices(rng.L),
        "S1_at_vertices": [float(closed.S1(jnp.asarray(v), rng.L)) for v in ws.singular_vertices(rng.L)],
    }  # fmt: skip
    if args.plot:
        from . import plot

        plot.save(plot.fig8_actuator_workspace(rng.L, max(rng.rho_max, 3.0)), args.plot)
    if args.json:
        print_json(d)
    else:
        print(
            f"actuator workspace S1 > 0 in [{rng.rho_min:g}, {rng.rho_max:g}]^3: {100 * d['fraction_inside']:.2f} % "
            f"of the cube ({args.n}^3 grid), volume {d['actuator_volume']:.4f}"
        )
    return 0


def _add_workspace(sub) -> None:
    p = sub.add_parser(
        "workspace",
        help="actuator and Cartesian workspaces (Figs. 8, 9), their volume, and the workspace under loads",
        description="Cartesian workspace (Sec. 4.6): the z > 0 points whose actuator lengths (Eqs. 26-28) lie in "
        "[rho-min, rho-max]; slice areas and the volume summed over dz (the paper's method), checked by Monte "
        "Carlo. With gravity (--m) or loads (--force, --tripod) also the loaded workspace: grid points where "
        "inverse statics finds a stable equilibrium with taut cables, compressed actuators and rho in range. "
        "With --actuator: the actuator workspace S1 > 0 (Sec. 4.5) in the range cube and Fig. 8.",
    )
    add_params(p)
    p.add_argument("--rho-min", type=finite_float, default=1.5, help="shortest actuator length (default 1.5)")
    p.add_argument("--rho-max", type=finite_float, default=3.0, help="longest actuator length (default 3)")
    p.add_argument("--dz", type=positive_float, default=0.01, help="slice spacing (default 0.01, the paper's)")
    p.add_argument("--nx", type=int, default=2000, help="x lines per slice area (default 2000)")
    p.add_argument("--samples", type=int, default=4_000_000, help="Monte Carlo samples of the check (default 4e6)")
    p.add_argument("--spacing", type=positive_float, default=0.2, help="grid spacing of the loaded workspace (0.2)")
    p.add_argument("--actuator", action="store_true", help="the actuator workspace instead (Fig. 8 with --plot)")
    p.add_argument("--n", type=int, default=40, help="grid points per axis of the actuator cube (default 40)")
    p.add_argument("--plot", metavar="FILE", help="write Fig. 9 slices, loaded-vs-unloaded slices or Fig. 8")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_cmd_workspace)


def _cmd_design(args) -> int:
    import os

    import jax

    if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):  # compiling the differentiated solver dominates a run
        jax.config.update("jax_compilation_cache_dir", os.path.expanduser("~/.cache/tensejax/xla"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    from . import design
    from .progress import Progress

    if args.steps < 1:
        raise InvalidInput("--steps must be >= 1")
    if args.grid < 1:
        raise InvalidInput("--grid must be >= 1")
    problem = design.problem(args.objective, grid=args.grid, target=tuple(args.target), load=args.load)
    with Progress(f"design {args.objective}", args.steps, delay=0.0) as bar:
        result = design.run(problem, args.steps, progress=bar)
    if args.plot:
        from . import plot

        plot.save(plot.design_history(result), args.plot)
    v = result["verification"]
    if args.json:
        print_json(result)
    else:
        print(result["question"])
        print(f"objective ({result['sense']}): {result['objective_initial']:.6g} -> {result['objective_final']:.6g}")
        for k in result["design"]["initial"]:
            print(f"  {k:>10}: {result['design']['initial'][k]:.6g} -> {result['design']['final'][k]:.6g}")
        print(f"gradient check (implicit vs central differences): rel. error {result['gradient_check_rel_error']:.2e}")
        print(
            f"verified by a fresh solve: {v['failed_points']} failed point(s), "
            f"constraints {'satisfied' if v['constraints_satisfied'] else 'VIOLATED'}"
        )
    return 0 if v["all_converged"] and v["constraints_satisfied"] else EXIT_NO_EQUILIBRIUM


def _add_design(sub) -> None:
    p = sub.add_parser(
        "design",
        help="gradient-based design of spring stiffnesses and cable length (implicit differentiation)",
        description="Optimise the spring stiffnesses K (transversal) and K_base (base) and the cable length L with "
        "optax, gradients by implicit differentiation of every equilibrium, under gravity (m g = 0.02), a budget "
        "3 (K + K_base) <= 3 (1 + sqrt(3)/3) (the paper's springs) and 0.5 <= L <= 1. Objectives: 'stiffness' "
        "(default): maximise a soft minimum of the node stiffness along X, Y, Z over a grid of poses at z = 2; "
        "'target': reach a stiffness of node C1 along X, Y, Z at the home pose (L-BFGS); 'load': maximise the "
        "stability margin at the home pose under a downward tripod load. Checks the gradient against central "
        "differences at the initial design and re-verifies the optimum with a fresh solve. Exit 0: verified; "
        "3: the optimum has failed points or violates a constraint; 2: invalid input.",
    )
    p.add_argument("--objective", choices=["stiffness", "target", "load"], default="stiffness", help="design problem")
    p.add_argument("--steps", type=int, default=20, help="optimiser steps (default 20)")
    p.add_argument("--grid", type=int, default=8, help="poses per side of the grid for 'stiffness' (default 8)")
    p.add_argument(
        "--target",
        nargs=3,
        type=positive_float,
        default=[0.5, 0.5, 2.4],
        metavar=("KX", "KY", "KZ"),
        help="stiffness of node C1 along X, Y, Z for 'target' (default 0.5 0.5 2.4)",
    )
    p.add_argument("--load", type=finite_float, default=0.4, help="downward tripod force for 'load' (default 0.4)")
    p.add_argument("--plot", metavar="FILE", help="save the objective and design history figure")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_cmd_design)


COMMANDS = [
    _add_solve,
    _add_inverse,
    _add_reproduce,
    _add_stiffness,
    _add_map,
    _add_forces,
    _add_workspace,
    _add_design,
]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="tensejax", description="Statics of tensegrity mechanisms: the 3-PUPS of Arsenault and Gosselin."
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in COMMANDS:
        add(sub)
    return parser


def main(argv=None) -> int:
    from .cache import enable_persistent_cache

    enable_persistent_cache()  # compiled solvers survive between invocations (TENSEJAX_NO_CACHE=1: off)
    try:
        try:
            code = run(argv)
        except SystemExit as done:  # --help: flush below like any other output
            code = done.code
        sys.stdout.flush()
    except BrokenPipeError:  # stdout piped into a command that stopped reading (head): quiet, exit 1
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the flush at exit must not fail again
        code = 1
    sys.exit(code)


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
