"""``tensejax selfstress``: self-stress states and infinitesimal mechanisms of a structure file."""

from __future__ import annotations

import sys

from .common import EXIT_NO_EQUILIBRIUM, InvalidInput, positive_float, print_json, table


def _cmd_selfstress(args) -> int:
    from ..analyses.selfstress import selfstress
    from ..structures import description as structure

    if args.rtol is not None and args.rtol >= 1:
        raise InvalidInput("--rtol must be < 1")
    s = structure.load(args.structure)  # ValueError: exit 2 with its one-line message
    positions = None
    if args.at_equilibrium:
        from ..analyses import tensegrity
        from ..engine.solution import Status
        from .progress import Progress

        with Progress("equilibrium from the drawing", 1) as bar:
            t = tensegrity.prepare(s)
            bar.update()
        if t.status != Status.CONVERGED:
            status = Status(t.status)
            print(f"no stable equilibrium from the drawing ({status.name.lower()}: {status.message})", file=sys.stderr)
            return EXIT_NO_EQUILIBRIUM
        positions = t.nodes_ref
    try:
        r = selfstress(s, positions, states=not args.no_states, **({} if args.rtol is None else {"rtol": args.rtol}))
    except ValueError as err:
        raise InvalidInput(str(err)) from None
    d = {
        "rank": r.rank,
        "self_stress_states": r.self_stress_states,
        "mechanisms": r.mechanisms,
        "rigid_motions": r.rigid_motions,
        "members": [m.name for m in s.members],
        "states": r.states,
        "singular_values": r.singular_values,
    }
    print_json(d) if args.json else print(table(d))
    return 0


def add_selfstress(sub) -> None:
    p = sub.add_parser(
        "selfstress",
        help="self-stress states and infinitesimal mechanisms of a structure (equilibrium matrix)",
        description="Rank of the equilibrium matrix A (rows: free node coordinates, columns: members; A q = node "
        "loads for force densities q = force / length, tension positive) by SVD, the number of independent "
        "self-stress states s = b - r and of infinitesimal mechanisms m = n_free - r - (rigid-body motions the "
        "supports allow) (Maxwell-Calladine), and the states as force densities in member order, each scaled to a "
        "largest absolute value of 1 (cables and springs pulling, bars pushing on balance). At the drawn "
        "positions unless --at-equilibrium. Exit 0; 2: invalid file; 3: --at-equilibrium found no equilibrium.",
    )
    p.add_argument("--structure", required=True, metavar="FILE", help="structure description (JSON)")
    p.add_argument(
        "--at-equilibrium",
        action="store_true",
        help="analyse the stable equilibrium reached from the drawing (tensegrity.prepare) instead of the drawing",
    )
    p.add_argument(
        "--rtol",
        type=positive_float,
        help="rank tolerance: singular values above rtol times the largest count (default 1e-8)",
    )
    p.add_argument(
        "--no-states",
        action="store_true",
        help="the counts without the states (a large structure's equilibrium matrix is analysed sparse, docs/large.md)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_cmd_selfstress)
