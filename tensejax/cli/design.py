"""``tensejax`` subcommands: gradient-based design."""

from __future__ import annotations

from .common import EXIT_NO_EQUILIBRIUM, InvalidInput, finite_float, positive_float, print_json


def _cmd_design(args) -> int:
    # compiling the differentiated solver dominates a run: main() has enabled tensejax.cache for it
    from .. import design
    from ..progress import Progress

    if args.steps < 1:
        raise InvalidInput("--steps must be >= 1")
    if args.grid < 1:
        raise InvalidInput("--grid must be >= 1")
    problem = design.problem(args.objective, grid=args.grid, target=tuple(args.target), load=args.load)
    with Progress(f"design {args.objective}", args.steps, delay=0.0) as bar:
        result = design.run(problem, args.steps, progress=bar)
    if args.plot:
        from .. import plot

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


def add_design(sub) -> None:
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
