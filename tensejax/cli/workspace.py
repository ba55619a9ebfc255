"""``tensejax`` subcommands: actuator and Cartesian workspaces (Secs. 4.5, 4.6), loaded workspace."""

from __future__ import annotations

import numpy as np

from .common import InvalidInput, add_params, finite_float, loads_from, params_from, positive_float, print_json


def _cmd_workspace(args) -> int:
    from ..analyses import workspace as ws
    from ..engine.solution import Status
    from .progress import Progress

    rng = ws.validate_range(ws.Range(L=args.L, rho_min=args.rho_min, rho_max=args.rho_max))
    if args.actuator:
        return _actuator_workspace(args, rng)
    if args.samples < 1:
        raise InvalidInput("--samples must be >= 1")
    params = params_from(args)
    forces, tripod = loads_from(args)
    loaded = params.m * params.g != 0 or np.any(forces) or np.any(tripod)
    chunks = ws.loaded_chunks(rng, args.spacing) if loaded else 0
    with Progress("workspace", 2 + chunks) as bar:
        v = ws.volume(rng, args.dz)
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
        from ..views import plot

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

    from ..analyses import workspace as ws
    from ..models import pups3_closed as closed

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
        from ..views import plot

        plot.save(plot.fig8_actuator_workspace(rng.L, max(rng.rho_max, 3.0)), args.plot)
    if args.json:
        print_json(d)
    else:
        print(
            f"actuator workspace S1 > 0 in [{rng.rho_min:g}, {rng.rho_max:g}]^3: {100 * d['fraction_inside']:.2f} % "
            f"of the cube ({args.n}^3 grid), volume {d['actuator_volume']:.4f}"
        )
    return 0


def add_workspace(sub) -> None:
    p = sub.add_parser(
        "workspace",
        help="actuator and Cartesian workspaces (Figs. 8, 9), their volume, and the workspace under loads",
        description="Cartesian workspace (Sec. 4.6): the z > 0 points whose actuator lengths (Eqs. 26-28) lie in "
        "[rho-min, rho-max]; exact slice areas and the volume summed over dz (the paper's method), checked by Monte "
        "Carlo. With gravity (--m) or loads (--force, --tripod) also the loaded workspace: grid points where "
        "inverse statics finds a stable equilibrium with taut cables, compressed actuators and rho in range. "
        "With --actuator: the actuator workspace S1 > 0 (Sec. 4.5) in the range cube and Fig. 8.",
    )
    add_params(p)
    p.add_argument("--rho-min", type=finite_float, default=1.5, help="shortest actuator length (default 1.5)")
    p.add_argument("--rho-max", type=finite_float, default=3.0, help="longest actuator length (default 3)")
    p.add_argument("--dz", type=positive_float, default=0.01, help="slice spacing (default 0.01, the paper's)")
    p.add_argument("--samples", type=int, default=4_000_000, help="Monte Carlo samples of the check (default 4e6)")
    p.add_argument("--spacing", type=positive_float, default=0.2, help="grid spacing of the loaded workspace (0.2)")
    p.add_argument("--actuator", action="store_true", help="the actuator workspace instead (Fig. 8 with --plot)")
    p.add_argument("--n", type=int, default=40, help="grid points per axis of the actuator cube (default 40)")
    p.add_argument("--plot", metavar="FILE", help="write Fig. 9 slices, loaded-vs-unloaded slices or Fig. 8")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_cmd_workspace)
