"""``tensejax modes``: natural frequencies and mode shapes of small vibrations about an equilibrium."""

from __future__ import annotations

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
)


def modes_dict(r, position: str):
    """(status, the JSON object of ``tensejax modes``) for one point of a :class:`~tensejax.vibrations.Modes`;
    ``position`` names the key of the effector position (``x`` for the 3-PUPS, ``output`` for a structure)."""
    from ..engine.solution import Status

    status = Status(int(r.status))
    return status, {
        "status": status.name.lower(),
        "message": status.message,
        "frequencies_hz": r.frequencies_hz,
        "omega": r.omega,
        "modes": r.modes,
        position: r.equilibrium.x,
    }


def _structure_modes(args):
    """The modes of ``--structure FILE`` (node masses) and the key of its effector position."""
    from ..analyses import structures as analyses
    from ..engine.solution import Status

    t, inputs, loads = structure_from(args)
    r = analyses.modes(t, inputs, loads=loads, criterion=args.criterion)
    if int(r.status) == Status.INVALID_INPUT and int(r.equilibrium.status) == Status.CONVERGED:
        raise InvalidInput(
            "small vibrations need mass on every moving node: give the description's 'masses' (without, the "
            "mass matrix is singular on the tangent space of the bars and cables)"
        )
    return r, "output", None


def _pups3_modes(args):
    """The modes of the 3-PUPS at ``--rho``, the key of its effector position, and how to draw them."""
    from ..analyses import vibrations

    if args.rho is None:
        raise InvalidInput("give --rho R1 R2 R3 (the 3-PUPS) or --structure FILE")
    params = params_from(args)
    if args.payload < 0:
        raise InvalidInput("--payload must be >= 0")
    if params.m <= 0:
        raise InvalidInput(
            "small vibrations need --m > 0: with massless actuators the mass matrix is singular "
            "(a payload alone moves only the tripod apex, 3 of the 6 degrees of freedom)"
        )
    forces, tripod = loads_from(args)
    r = vibrations.modes(
        np.asarray(args.rho), params, forces=forces, tripod=tripod, payload=args.payload, criterion=args.criterion
    )

    def draw(r, path):
        from ..views import plot

        plot.save(plot.mode_shapes(r, params.L), path)

    return r, "x", draw


def _cmd_modes(args) -> int:
    """``modes`` for either subject: its :class:`~tensejax.vibrations.Modes` (one implementation,
    :func:`tensejax.vibrations.frequencies`), printed with the same keys."""
    from ..engine.solution import Status

    r, position, draw = _structure_modes(args) if args.structure else _pups3_modes(args)
    status, d = modes_dict(r, position)
    if args.plot:
        if draw is None:
            raise InvalidInput("--plot draws the 3-PUPS's mode shapes; draw a structure with solve --plot")
        if status != Status.CONVERGED:
            raise InvalidInput(f"no stable equilibrium to draw ({d['status']})")
        draw(r, args.plot)
    if args.json:
        print_json(d)
    elif status == Status.CONVERGED:
        print("  #   f (Hz)      omega (rad/s)")
        for k, (f, w) in enumerate(zip(np.asarray(r.frequencies_hz), np.asarray(r.omega), strict=True), 1):
            print(f"{k:3d}   {f:<11.6g} {w:.6g}")
    else:
        print(f"{d['status']}: {d['message']}")
    return 0 if status == Status.CONVERGED else EXIT_NO_EQUILIBRIUM


def add_modes(sub) -> None:
    p = sub.add_parser(
        "modes",
        help="natural frequencies and mode shapes of small vibrations about an equilibrium",
        description="Small vibrations (beyond the paper): about the equilibrium of `tensejax solve` at actuator "
        "lengths rho (held fixed), the generalised eigenproblem Z^T H Z v = omega^2 Z^T M Z v on the tangent space "
        "of the cable constraints (H = d2 eta/dq2, Z a basis of null(d phi/dq)). Mass model: each actuator's "
        "sleeve and core are uniform thin rods of mass --m and length --Lp (the sleeve from A_i along e_i, the "
        "core ending at C_i); cables, springs and tripod massless; --payload a point mass at the tripod apex, "
        "whose weight joins the loads. Units: those of K, m and the lengths (N/m, kg, m give rad/s). JSON keys: "
        "status, message, frequencies_hz (ascending), omega (rad/s), modes (one vector in q per frequency, unit "
        "modal mass), x. Exit 0: stable equilibrium; 3: none (the status says why); 2: invalid input (--m must "
        "be > 0). With --structure FILE: the same keys for a described structure about its equilibrium at "
        "--input NAME=VALUE, point masses from its 'masses' (exit 2 where they leave a moving node "
        "massless); modes in its free coordinates.",
    )
    p.add_argument(
        "--rho", nargs=3, type=positive_float, metavar=("R1", "R2", "R3"), help="actuator lengths rho_1..rho_3"
    )
    add_params(p)
    add_structure(p)
    p.add_argument("--payload", type=finite_float, default=0.0, help="point mass at the tripod apex (default 0)")
    p.add_argument(
        "--criterion", choices=["exact", "paper"], default="exact", help="stability criterion (default exact)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE", help="the 3-PUPS: draw the mode shapes in 3D to FILE (png, pdf, svg)")
    p.set_defaults(run=_cmd_modes)
