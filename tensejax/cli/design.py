"""``tensejax`` subcommands: gradient-based design."""

from __future__ import annotations

from .common import EXIT_NO_EQUILIBRIUM, InvalidInput, finite_float, positive_float, print_json


def _cmd_design(args) -> int:
    # compiling the differentiated solver dominates a run: main() has enabled tensejax.engine.cache for it
    from .. import design
    from .progress import Progress

    if args.steps is None:
        args.steps = 40 if args.objective == "pareto" else 20
    if args.steps < 1:
        raise InvalidInput("--steps must be >= 1")
    if args.objective == "pareto":
        return _pareto(args)
    if args.grid is not None and args.grid < 1:
        raise InvalidInput("--grid must be >= 1")
    problem = design.problem(args.objective, grid=args.grid or 8, target=tuple(args.target), load=args.load)
    with Progress(f"design {args.objective}", args.steps, delay=0.0) as bar:
        result = design.run(problem, args.steps, progress=bar)
    if args.plot:
        from ..views import plot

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


def _pareto(args) -> int:
    from ..design import front, tradeoff
    from .progress import Progress

    if args.grid is not None and args.grid < 2:
        raise InvalidInput("--grid must be >= 2 for 'pareto' (points per side of the actuator range)")
    if not 0 < args.clearance:
        raise InvalidInput("--clearance must be positive")
    if args.weights < 2:
        raise InvalidInput("--weights must be >= 2")
    setup = tradeoff.Setup(clearance=args.clearance, grid=args.grid or tradeoff.Setup().grid)
    weights = front.default_weights(args.weights)
    with Progress("design pareto", args.steps, delay=0.0) as bar:
        result = front.pareto(weights, steps=args.steps, setup=setup, progress=bar.update)
    if args.plot:
        from ..views import plot

        plot.save(plot.pareto_front(result), args.plot)
    if args.json:
        print_json(result)
    else:
        print(result["question"])
        print(f"{result['non_dominated']} non-dominated designs (of {len(result['designs'])} weights), verified by a "
              f"fresh solve; front monotone: {result['front_monotone']}")  # fmt: skip
        print(f"{'volume':>8} {'stiffness':>9} {'K':>6} {'K_base':>6} {'L':>6} {'rho_min':>7} {'rho_max':>7}  limits")
        for d in result["front"]:
            v, c, o = d["variables"], d["verification"], d["optimality"]
            held = o["active_constraints"] + (["fold under gravity"] if o["fold_limit_active"] else [])
            print(f"{c['usable_volume']:8.3f} {c['min_stiffness']:9.4f} {v['K']:6.3f} {v['K_base']:6.3f} {v['L']:6.3f} "
                  f"{v['rho_min']:7.3f} {v['rho_max']:7.3f}  {', '.join(held) or 'none'}")  # fmt: skip
        if result["fold_between_grid_points"]:
            print(f"{len(result['fold_between_grid_points'])} design(s) fold at a point of the refined grid "
                  "(between the optimiser's grid points): see --json, verification.refined_grid")  # fmt: skip
        if result["starts_disagree"]:
            print(f"the starts reached different designs for {len(result['starts_disagree'])} weight(s): see --json")
    return 0 if result["all_verified"] and result["non_dominated"] else EXIT_NO_EQUILIBRIUM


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
        "differences at the initial design and re-verifies the optimum with a fresh solve. 'pareto': the front of the "
        "usable workspace volume (the Cartesian workspace above --clearance) against the smallest stiffness over it "
        "under gravity, with L, the springs and the actuator range (rho_min, rho_max; stroke <= 2, rho in [0.5, 3]) "
        "as variables: a batch of weighted problems solved together from two starts, every design re-solved, its "
        "first-order conditions and active constraints reported. Exit 0: verified; 3: an optimum has failed points "
        "or violates a constraint; 2: invalid input.",
    )
    p.add_argument("--objective", choices=["stiffness", "target", "load", "pareto"], default="stiffness",
                   help="design problem")  # fmt: skip
    p.add_argument("--steps", type=int, default=None, help="optimiser steps (default 20; 'pareto': 40)")
    p.add_argument("--grid", type=int, default=None,
                   help="poses per side of the grid for 'stiffness' (default 8); 'pareto': points per side of the "
                   "actuator range (default 3)")  # fmt: skip
    p.add_argument("--clearance", type=finite_float, default=1.0, help="'pareto': the usable workspace is z > this (1)")
    p.add_argument("--weights", type=int, default=12, help="'pareto': weighted problems along the front (default 12)")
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
