"""``tensejax`` subcommands: stiffness and maps."""

from __future__ import annotations

import numpy as np

from .common import (
    EXIT_NO_EQUILIBRIUM,
    InvalidInput,
    Parser,
    add_params,
    add_structure,
    loads_from,
    params_from,
    positive_float,
    print_json,
    structure_from,
    table,
    to_json,
)


def _stiffness_dict(comp, params, method: str, df) -> dict:
    """The JSON object of ``tensejax stiffness --json`` at one configuration."""
    from ..analyses import stiffness
    from ..engine.solution import Status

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


def _structure_dict(t, node: str, r) -> dict:
    """The JSON object of ``tensejax stiffness --structure FILE --node NAME``: the keys of the 3-PUPS's for one
    node (stiffness in force per length, principal directions as rows, stiffest first)."""
    from ..engine.solution import Status

    status = Status(int(r.status))
    c = np.asarray(r.blocks[0])
    w, v = np.linalg.eigh(c) if status == Status.CONVERGED else (np.full(3, np.nan), np.full((3, 3), np.nan))
    with np.errstate(divide="ignore"):  # a direction the supports hold: infinite stiffness (null in JSON)
        axis, principal = 1.0 / np.diagonal(c), 1.0 / w
    return {
        "method": "exact",
        "status": status.name.lower(),
        "message": status.message,
        "node": node,
        "x": np.asarray(r.equilibrium.nodes)[t.structure.node(node)],
        "compliance": c,
        "axis_stiffness": axis,
        "principal": {"node": node, "stiffness": principal, "directions": v.T},
    }


def _structure_text(d) -> str:
    return (
        table({k: d[k] for k in ("status", "node", "x", "axis_stiffness")})
        + "\n"
        + (table({"principal stiffness": d["principal"]["stiffness"]}))
    )


def _pups3_text(d) -> str:
    principal = {f"C{p['node']}": p["stiffness"] for p in d["principal"]}
    angle = {f"C{p['node']}": p["actuator_angle_deg"] for p in d["principal"]}
    return table({**{k: d[k] for k in ("method", "status", "x", "axis_stiffness")}, "principal": principal}) + (
        "\n" + table({"e_max vs A_iC_i (deg)": angle})
    )


def _cmd_stiffness(args) -> int:
    """``stiffness`` for any subject: the exact compliance through :func:`tensejax.analyses.subject.compliance`
    (the 3-PUPS's nodes C1..C3, or one node of a structure), or the paper's finite differences (the 3-PUPS)."""
    from ..analyses import statics, stiffness, subject

    if args.structure:
        if args.node is None:
            raise InvalidInput("--structure needs --node NAME (the node whose stiffness is computed)")
        if args.method != "exact":
            raise InvalidInput("--method fd is the paper's 3-PUPS procedure; structures use the exact linearisation")
        t, target, loads = structure_from(args)
        if args.node not in t.structure.node_names:
            raise InvalidInput(f"--node: unknown node {args.node!r} (nodes: {', '.join(t.structure.node_names)})")
        who, nodes, params = t, [t.structure.node(args.node)], None
        as_dict, as_text = (lambda comp: _structure_dict(t, args.node, comp)), _structure_text
    else:
        if args.rho is None:
            raise InvalidInput("give --rho R1 R2 R3 (the 3-PUPS) or --structure FILE --node NAME")
        who, nodes, target, params = statics.PUPS3, stiffness.C_NODES, np.asarray(args.rho), params_from(args)
        loads = loads_from(args)
        as_dict, as_text = (lambda comp: _stiffness_dict(comp, params, args.method, args.df)), _pups3_text
    if args.method == "fd":
        forces, tripod = loads
        comp = stiffness.fd_stiffness(target, params, forces=forces, tripod=tripod, df=args.df)
    else:
        comp = subject.compliance(who, nodes, target, params, loads, subject.solver_options(None))
    d = as_dict(comp)
    print_json(d) if args.json else print(as_text(d))
    return 0 if d["status"] == "converged" else EXIT_NO_EQUILIBRIUM


def add_stiffness(sub) -> None:
    p = sub.add_parser(
        "stiffness",
        help="stiffness of the nodes C1..C3 at one configuration (exact, or the paper's finite differences)",
        description="Stiffness of the 3-PUPS at the nodes C1, C2, C3 (Sec. 3.4) for actuator lengths rho, under "
        "gravity and loads: compliance blocks C_ii, stiffness along X, Y, Z (Eq. 18, normalised by K) and "
        "principal stiffnesses and directions (largest first). --method exact linearises the equilibrium "
        "(KKT) system; --method fd is the paper's +-df finite difference (df = K/1000). "
        "With --structure FILE --node NAME: the same keys for one node of any described structure (stiffness "
        "in force per length, not normalised; principal directions as rows, stiffest first). "
        "Exit 0: stable equilibrium; 3: none found; 2: invalid input.",
    )
    p.add_argument("--rho", nargs=3, type=positive_float, metavar=("R1", "R2", "R3"), help="actuator lengths")
    add_params(p)
    add_structure(p)
    p.add_argument("--node", help="with --structure: the node (a name)")
    p.add_argument("--method", choices=["exact", "fd"], default="exact", help="exact (default) or fd (Eq. 18)")
    p.add_argument("--df", type=positive_float, help="force increment of --method fd (default K/1000)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_cmd_stiffness)


def _cmd_map_stiffness(args) -> int:
    import json

    from ..analyses import stiffness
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
        from ..views import plot

        plot.save(plot.fig6_stiffness_maps(smap), args.plot)
    print_json(summary)
    return 0 if summary["points_inside"] > 0 else EXIT_NO_EQUILIBRIUM


def add_map_stiffness(maps) -> None:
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


MAPS = [add_map_stiffness]  # `tensejax map <name>`: add a map by writing add_map_<name>(maps)


def add_map(sub) -> None:
    p = sub.add_parser(
        "map",
        help="maps over slices of the workspace (stiffness, ...)",
        description="Quantities mapped over a grid of configurations; one sub-command per quantity.",
    )
    maps = p.add_subparsers(dest="map", required=True, parser_class=Parser)
    for add in MAPS:
        add(maps)
