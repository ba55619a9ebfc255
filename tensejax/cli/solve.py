"""``tensejax`` subcommands: solve, inverse and reproduce."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from .common import (
    EXIT_NO_EQUILIBRIUM,
    InvalidInput,
    add_params,
    add_structure,
    finite_float,
    loads_from,
    params_from,
    positive_float,
    print_json,
    structure_from,
    table,
)


def equilibrium_dict(e) -> dict:
    """The JSON object of one equilibrium (keys of ``tensejax solve --json``)."""
    from ..engine.solution import Status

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


def structure_dict(t, e, loads=None) -> dict:
    """The JSON object of one equilibrium of a structure (keys of ``tensejax solve --structure --json``), reached
    under ``loads`` (None: the described ones); ``output`` null for a structure that names none."""
    from ..analyses import tensegrity
    from ..engine.solution import Status

    s = t.structure
    return {
        "status": Status(int(e.status)).name.lower(),
        "message": Status(int(e.status)).message,
        "structure": s.name,
        "inputs": dict(zip(s.input_names, np.asarray(e.inputs).tolist(), strict=True)),
        "nodes": dict(zip(s.node_names, np.asarray(e.nodes), strict=True)),
        "members": [
            {"name": m.name, "type": m.type, "length": float(length), "force": float(force)}
            for m, length, force in zip(s.members, np.asarray(e.member_length), np.asarray(e.member_force), strict=True)
        ],
        "output": e.output if s.output else None,
        "reactions": dict(zip(s.node_names, np.asarray(tensegrity.reactions(t, e, loads=loads)), strict=True)),
        "residual": float(e.residual),
        "min_reduced_hessian_eig": float(e.min_reduced_hessian_eig),
        "stable": bool(e.stable),
        "load_factor": float(e.load_factor),
    }


class Case(NamedTuple):
    """What ``solve`` and ``inverse`` run on: the subject the command line names (the 3-PUPS, or ``--structure
    FILE``), its target, params and loads as the subject takes them, and how one of its equilibria is printed."""

    subject: Any
    target: Any
    params: Any
    loads: Any
    as_dict: Callable  # equilibrium -> the JSON object
    as_text: Callable  # that object -> the lines printed without --json
    draw: Callable | None  # (equilibrium, file) -> None, for --plot


def _structure_case(args) -> Case:
    t, inputs, loads = structure_from(args)

    def as_text(d):
        members = {m["name"]: f"{m['type']:>6} length {m['length']:.6g} force {m['force']:+.6g}" for m in d["members"]}
        return (
            table({k: d[k] for k in ("status", "structure", "inputs", "output", "residual", "stable")})
            + "\n"
            + (table({"members": members}))
        )

    def draw(e, path):
        from ..views import plot

        plot.save(plot.structure_3d(t.structure, e), path)

    return Case(t, inputs, None, loads, lambda e: structure_dict(t, e, loads), as_text, draw)


def _pups3_case(args, inverse: bool) -> Case:
    from ..analyses import statics

    if not inverse and args.rho is None:
        raise InvalidInput("give --rho R1 R2 R3 (the 3-PUPS) or --structure FILE")
    if inverse and args.x[2] <= 0:
        raise InvalidInput("--x: z must be > 0 (the z > 0 branch, Eq. 24)")
    forces, tripod = loads_from(args)

    def as_dict(e):
        d = equilibrium_dict(e)
        if not inverse:
            d.pop("rho")
        return d

    target = np.asarray(args.x if inverse else args.rho)
    return Case(statics.PUPS3, target, params_from(args), (forces, tripod), as_dict, table, None)


def _cmd_equilibrium(args, inverse: bool) -> int:
    """``solve`` and ``inverse`` for any subject: one solve through :mod:`tensejax.analyses.subject`."""
    from ..analyses import subject

    case = _structure_case(args) if not inverse and args.structure else _pups3_case(args, inverse)
    opts = subject.solver_options(None, criterion=args.criterion)
    e = (subject.inverse if inverse else subject.solve)(case.subject, case.target, case.params, case.loads, opts)
    d = case.as_dict(e)
    if getattr(args, "plot", None) and case.draw:
        case.draw(e, args.plot)
    print_json(d) if args.json else print(case.as_text(d))
    return 0 if d["status"] == "converged" else EXIT_NO_EQUILIBRIUM


def add_solve(sub) -> None:
    p = sub.add_parser(
        "solve",
        help="direct static problem: the equilibrium for given actuator lengths",
        description="Direct static problem (Sec. 3.1): the stable equilibrium for actuator lengths rho, under "
        "gravity and external loads, from the closed-form unloaded equilibrium by load continuation. "
        "With --structure FILE: the equilibrium of any described structure at its inputs (--input NAME=VALUE) "
        "and node loads (--force NODE FX FY FZ, NODE a node name), by continuation from the equilibrium found "
        "from the drawing; JSON keys status, message, nodes, members (name, type, length, force: tension "
        "positive), output (null where the structure names none), reactions (node -> the force its support exerts), "
        "residual, min_reduced_hessian_eig, stable, load_factor. A structure without supports (free-standing) is "
        "held by conditions on its mean displacement and rotation; its loads must be self-balanced. "
        "Exit 0: converged to a stable equilibrium; 3: none found (the status says why); 2: invalid input.",
    )
    p.add_argument(
        "--rho",
        nargs=3,
        type=positive_float,
        metavar=("R1", "R2", "R3"),
        help="actuator lengths rho_1..rho_3 of the 3-PUPS",
    )
    _add_common(p)
    add_structure(p)
    p.add_argument("--plot", metavar="FILE", help="with --structure: draw the equilibrium in 3D (png, pdf, svg)")
    p.set_defaults(run=lambda a: _cmd_equilibrium(a, inverse=False))


def add_inverse(sub) -> None:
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
    from .. import report
    from .progress import Progress

    if args.jobs is not None and args.jobs < 1:
        raise InvalidInput(f"--jobs must be at least 1, got {args.jobs}")
    with Progress("reproduce", len(report.SECTIONS), delay=0.0) as bar:
        result = report.reproduce(args.out, progress=bar, jobs=args.jobs)
    if args.json:
        print_json(result)
    else:
        differs = [r for r in result["rows"] if r["verdict"] != "agreed"]
        print(f"wrote {args.out}/report.md, report.json and {len(result['figures'])} figures")
        print(f"{len(result['rows'])} claims: {len(result['rows']) - len(differs)} agreed, {len(differs)} differ")
        for r in differs:
            print(f"  differs: {r['claim']} ({r['where']})")
    return 0


def add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper: figures 5-9, figures beyond it, and the paper-versus-tensejax report",
        description="Recompute everything the paper computes, with the paper's parameters (K = 1, L = sqrt(2)/2, "
        "psi = [2, 2, 2], actuator range [1.5, 3]), and write fig5..fig9 (PNG and PDF), the figures the paper could "
        "not make, report.md and report.json into --out. Nothing to configure (--jobs only chooses how many processes "
        "share the work).",
    )
    p.add_argument("--out", default="reproduce-out", help="output folder (default reproduce-out)")
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="processes running the report's two groups of sections side by side (default 2 where there are "
        "two cores or more; 1: every section in this process)",
    )
    p.add_argument("--json", action="store_true", help="print the report rows as JSON")
    p.set_defaults(run=_cmd_reproduce)
