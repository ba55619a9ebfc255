"""``tensejax`` subcommands: allowable external force sets (Sec. 3.3)."""

from __future__ import annotations

import json

import numpy as np

from .common import InvalidInput, add_params, finite_float, params_from, positive_float, print_json, to_json


def _emit(d: dict, target: str) -> None:
    """--json: print the object, or write it to FILE when one is given."""
    if target == "-":
        print_json(d)
    else:
        with open(target, "w") as f:
            json.dump(to_json(d), f, indent=2)


def _cmd_map(args, params) -> int:
    from ..analyses import loads, slices
    from ..engine.solution import Status
    from .progress import Progress

    if args.z is None:
        raise InvalidInput("--map needs --z Z, the height of the slice")
    if args.direction is not None or args.rho is not None:
        raise InvalidInput("--map computes rho at every pose of the slice: drop --rho and --direction")
    if args.n < 1 or args.n_v1 < 1 or args.n_v2 < 1:
        raise InvalidInput("--n, --n-v1 and --n-v2 must be >= 1")
    total = slices.map_progress_total(args.n, args.n_v1 * args.n_v2, params, args.f_max, args.resolution)
    with Progress("allowable forces over the slice", total) as bar:
        r = slices.force_map(
            args.z, args.n, params, n_v1=args.n_v1, n_v2=args.n_v2, criterion=args.criterion, f_max=args.f_max,
            resolution=args.resolution, progress=bar.update,
        )  # fmt: skip
    names = {int(k): v for k, v in loads.REASONS.items()} | {int(Status.OUTSIDE_WORKSPACE): "outside_workspace"}
    d = {
        "x": r.x,
        "y": r.y,
        "z": r.z,
        "criterion": r.forces.criterion,
        "payload": r.payload,
        "payload_reason": np.vectorize(lambda s: names.get(int(s), Status(int(s)).name.lower()))(r.payload_status),
        "weakest": r.weakest,
        "weakest_direction": r.weakest_direction,
        "rho": r.rho,
    }
    if args.plot:
        from ..views import plot

        plot.save(plot.force_map(r), args.plot)
    if args.json:
        _emit(d, args.json)
    if args.json == "-":
        return 0
    inside = int(r.inside.sum())
    if inside == 0:
        print(f"no pose of the slice z = {r.z:g} lies inside the workspace")
        return 0
    iy, ix = np.unravel_index(np.nanargmax(r.payload), r.payload.shape)
    print(
        f"{inside}/{r.inside.size} poses inside, criterion {r.forces.criterion}: |f_T|/K straight down from "
        f"{np.nanmin(r.payload):.4f} to {r.payload[iy, ix]:.4f} (max at x={r.x[ix]:.3f}, y={r.y[iy]:.3f}); "
        f"weakest direction from {np.nanmin(r.weakest):.4f} to {np.nanmax(r.weakest):.4f}"
    )
    return 0


def _cmd_forces(args) -> int:
    from ..analyses import loads
    from .progress import Progress

    params = params_from(args)
    args.n_v1 = (12 if args.map else 72) if args.n_v1 is None else args.n_v1
    args.n_v2 = (6 if args.map else 36) if args.n_v2 is None else args.n_v2
    if args.map:
        return _cmd_map(args, params)
    args.rho = [2.0, 2.0, 2.0] if args.rho is None else args.rho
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
        from ..views import plot

        if args.direction is not None:
            raise InvalidInput("--plot needs a grid of directions, not --direction")
        plot.save(plot.fig5_allowable_forces(r), args.plot)
    if args.json:
        _emit(d, args.json)
    if args.json == "-":
        return 0
    if args.direction is not None:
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


def add_forces(sub) -> None:
    p = sub.add_parser(
        "forces",
        help="allowable external force set (Fig. 5): the largest tripod force in every direction",
        description="Allowable set of external forces (Sec. 3.3, Fig. 5): for each direction (v1, v2) of the "
        "force f_T at the tripod apex (Eq. 17), the largest |f_T|/K with taut cables, compressed actuators and a "
        "continuously evolving stable equilibrium (criterion exact: reduced Hessian positive definite; paper: "
        "Newton converges, no jump). Default grid 72 x 36 over -pi < v1 <= pi, -pi/2 < v2 <= pi/2. Reasons: "
        "cable_slack, actuator_in_tension, unstable, no_convergence, jump (f_max: not limited below --f-max). "
        "With --map --z Z (beyond the paper): the same set at every pose of an N x N grid of the Cartesian slice "
        "z = Z (inverse statics under gravity, rho in [1.5, 3]; default 12 x 6 directions), summarised per pose as "
        "the largest payload straight down (-Z) and the weakest direction with its magnitude; JSON keys x, y, "
        "payload, weakest (N x N, rows y, null outside the workspace), weakest_direction (N x N x 2: v1, v2). "
        "Exit 0; 2 on invalid input.",
    )
    p.add_argument(
        "--rho", nargs=3, type=positive_float, metavar=("R1", "R2", "R3"), help="actuator lengths (default 2 2 2)",
    )  # fmt: skip
    p.add_argument("--n-v1", type=int, help="number of v1 values (default 72; 12 with --map)")
    p.add_argument("--n-v2", type=int, help="number of v2 values (default 36; 6 with --map)")
    p.add_argument("--map", action="store_true", help="the allowable set at every pose of the slice --z")
    p.add_argument("--z", type=positive_float, help="height of the slice for --map")
    p.add_argument("--n", type=int, default=21, help="poses per side of the --map grid (default 21)")
    p.add_argument(
        "--direction", nargs=2, type=finite_float, metavar=("V1", "V2"), help="one direction (radians) instead"
    )
    p.add_argument("--f-max", type=positive_float, default=10.0, help="largest |f_T|/K searched (default 10)")
    p.add_argument("--resolution", type=positive_float, default=1e-4, help="resolution on |f_T|/K (default 1e-4)")
    add_params(p, loads=False)
    p.add_argument(
        "--criterion", choices=["exact", "paper"], default="exact", help="stability criterion (default exact)"
    )
    p.add_argument(
        "--json", nargs="?", const="-", metavar="FILE", help="print one JSON object (to FILE when one is given)"
    )
    p.add_argument(
        "--plot", metavar="FILE", help="write the Fig. 5 surface and boundary (with --map: the maps) to FILE"
    )
    p.set_defaults(run=_cmd_forces)
