"""The report's section on the paper's open questions (its conclusion, Sec. 5): allowable loads across the
workspace, small vibrations, and the prism reinforced by Knight's diagonal cables."""

from __future__ import annotations

import numpy as np

from ..analyses import comparison, loads, slices, tensegrity, vibrations
from ..views import plot
from .context import Context, row, save


def section_beyond_the_paper(ctx: Context) -> tuple[list[dict], list[str]]:
    """The conclusion's open questions: allowable loads across a workspace slice (7 x 7 poses at z = 2,
    12 x 6 directions) and small vibrations about the equilibrium at rho = [2, 2, 2]."""
    fmap = slices.force_map(2.0, 7, ctx.params, n_v1=12, n_v2=6)
    centre = loads.allowable_forces(fmap.rho[3, 3], ctx.params, v1=[0.0], v2=[-np.pi / 2])
    gap = abs(float(centre.max_force[0, 0]) - float(fmap.payload[3, 3]))
    inside = fmap.inside
    iy, ix = np.unravel_index(np.nanargmax(fmap.payload), fmap.payload.shape)
    mass = ctx.params._replace(m=0.1, g=0.0)
    sym = vibrations.modes(np.full(3, 2.0), mass)
    f = np.asarray(sym.frequencies_hz)
    pairs = int(np.sum(np.diff(f) / f[1:] < 1e-8))
    rows = [
        row(
            "Allowable loads across the workspace",
            "Sec. 5 (open question)",
            "not computed ('a more complete analysis spanning the workspace would be required')",
            f"z = 2, {int(inside.sum())}/{inside.size} poses inside: payload straight down "
            f"{np.nanmin(fmap.payload):.3f} to {fmap.payload[iy, ix]:.3f} K (max at x = {fmap.x[ix]:.2f}, "
            f"y = {fmap.y[iy]:.2f}); weakest direction {np.nanmin(fmap.weakest):.3f} to "
            f"{np.nanmax(fmap.weakest):.3f} K",
            gap <= fmap.forces.resolution,
            "inverse statics at every pose, then one batched bracketing of every pose times 12 x 6 directions plus "
            f"straight down (exact criterion); at the centre pose the map equals a solve of that pose alone "
            f"(difference {gap:.1e} K). `tensejax forces --map --z 2`",
        ),
        row(
            "Vibrations about the equilibrium configurations",
            "Sec. 5 (open question)",
            "not computed ('instantaneous mobility leads to vibrations')",
            "rho = [2, 2, 2], m = 0.1 per rod, Lp = 1, K = 1, no gravity: " + ", ".join(f"{v:.4f}" for v in f) + " Hz",
            pairs == 2,
            f"Z^T H Z v = omega^2 Z^T M Z v on the cables' tangent space; {pairs} degenerate pairs, as the 120 deg "
            "symmetry requires (tests: SciPy eigh on matrices assembled by finite differences, the period of an "
            "integrated oscillation, sqrt(K/m) scaling). `tensejax modes --rho 2 2 2 --m 0.1 --g 0`",
        ),
    ]
    names = save(plot.force_map(fmap), ctx, "force_map")
    names += save(plot.mode_shapes(sym, ctx.params.L), ctx, "mode_shapes")
    return rows, names


def section_reinforced(ctx: Context) -> tuple[list[dict], list[str]]:
    """The 3-PUPS reinforced by Knight's diagonals (``tensejax/structures/examples/pups3_reinforced.json``: the second
    diagonal A_i C_(i+1) of each lateral face as an elastic cable) against the plain description, by the
    same analyses (:func:`tensejax.comparison.analyse`): stiffness at C1, allowable tripod loads,
    frequencies (legs as uniform rods of 0.2), the workspace over a 7^3 grid of rho in [1.5, 3]."""
    grid = np.linspace(1.5, 3.0, 7)
    axes = {"rho1": grid, "rho2": grid, "rho3": grid}
    rods = {f"leg{i}": 0.2 for i in (1, 2, 3)}
    t = {name: tensegrity.prepare(name) for name in ("pups3", "pups3_reinforced")}
    a = {name: comparison.analyse(s, node="C1", load_node="T", axes=axes, rod_masses=rods) for name, s in t.items()}
    plain, reinf = a["pups3"], a["pups3_reinforced"]
    k0, k1 = plain.principal_stiffness, reinf.principal_stiffness
    f0, f1 = plain.allowable.max_force, reinf.allowable.max_force
    w0, w1 = (np.asarray(r.modes.frequencies_hz) for r in (plain, reinf))
    change = comparison.workspace_change(plain.workspace, reinf.workspace)
    legs = [t["pups3"].structure.node(n) for n in ("A1", "A2", "A3", "C1", "C2", "C3")]
    flat = np.all(np.abs(np.asarray(reinf.workspace.equilibrium.nodes)[..., legs, 2]) < 1e-9, axis=-1)
    where = "Sec. 5 (conclusion: Knight's reinforced prisms)"
    cited = "not computed (cited: additional tensile components improve stiffness and load resistance)"
    same = "`python -m pytest tests/test_reinforced.py` checks these results against an independent NumPy/SciPy model"
    rows = [
        row(
            "Reinforced 3-PUPS: stiffness at C1",
            where,
            cited,
            f"principal stiffness / K at rho = (2, 2, 2): plain {', '.join(f'{v:.4f}' for v in k0)}; reinforced "
            f"{', '.join(f'{v:.4f}' for v in k1)} (softest +{100 * (k1[-1] / k0[-1] - 1):.0f} %)",
            bool(k1[-1] > k0[-1]),
            "exact linearisation of the KKT system of each description (Sec. 3.4); " + same,
        ),
        row(
            "Reinforced 3-PUPS: allowable tripod loads",
            where,
            cited,
            f"|f_T| / K over 12 x 6 directions: plain {f0.min():.3f} to {f0.max():.3f} (median {np.median(f0):.3f}); "
            f"reinforced {f1.min():.3f} to {f1.max():.3f} (median {np.median(f1):.3f})",
            bool(np.median(f1) > np.median(f0) and f1.min() > f0.min()),
            "Sec. 3.3 on each description, exact criterion, resolution 1e-3 K (figure reinforced_forces)",
        ),
        row(
            "Reinforced 3-PUPS: vibrations",
            where,
            "not computed ('instantaneous mobility leads to vibrations'; reinforced prisms cited against it)",
            "Hz at rho = (2, 2, 2), legs as uniform rods of 0.2, no gravity: plain "
            + ", ".join(f"{v:.4f}" for v in w0)
            + "; reinforced "
            + ", ".join(f"{v:.4f}" for v in w1),
            bool(np.all(w1 > w0)),
            f"every frequency rises, by {100 * np.min(w1 / w0 - 1):.0f} to {100 * np.max(w1 / w0 - 1):.0f} % "
            f"(the lowest, degenerate pair by {100 * (w1[0] / w0[0] - 1):.0f} %; omega grows as the square root "
            "of the modal stiffness). "
            "`tensejax modes --structure FILE` with masses in the description gives the same for any structure",
        ),
        row(
            "Reinforced 3-PUPS: workspace",
            where,
            "not computed",
            f"7^3 grid of rho in [1.5, 3]: plain {int(plain.workspace.inside.sum())}, reinforced "
            f"{int(reinf.workspace.inside.sum())} stable points; lost {int(change.lost.sum())}, gained "
            f"{int(change.gained.sum())}, of which {int(np.sum(change.gained & flat))} flat (legs in the base plane)",
            int(change.lost.sum()) == 0,
            "stable, admissible equilibria along the input path from rho = (2, 2, 2); the gained points lie where the "
            "plain mechanism folds (S1 < 0, Eq. 25), mostly the mirror-symmetric flat pose z = 0 that the diagonals' "
            "tension makes stable (the model has no ground: not a usable pose)",
        ),
    ]
    fig = plot.allowable_forces_criteria(
        plain.allowable,
        reinf.allowable,
        labels=("plain", "reinforced"),
        title="Allowable tripod force / K: plain and reinforced 3-PUPS at rho = (2, 2, 2)",
    )
    return rows, save(fig, ctx, "reinforced_forces")
