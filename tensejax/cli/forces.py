"""``tensejax`` subcommands: allowable external force sets (Sec. 3.3)."""

from __future__ import annotations

import numpy as np

from .common import InvalidInput, add_params, finite_float, params_from, positive_float, print_json


def _cmd_forces(args) -> int:
    from .. import loads
    from ..progress import Progress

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
        from .. import plot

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


def add_forces(sub) -> None:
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
