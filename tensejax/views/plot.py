"""Matplotlib figures: the paper's Figs. 5-9 and the figures it could not make, and (from
:mod:`tensejax.views.drawing`) 3D views of the mechanism and of any structure at an equilibrium.

Every function takes computed results (never recomputes), returns the ``matplotlib.figure.Figure``,
labels its axes with units and states the normalisation (forces and stiffness divided by K).
"""

from __future__ import annotations

import matplotlib.lines as mlines
import numpy as np

from ..analyses.vibrations import mode_nodes
from ..analyses.workspace import singular_vertices
from ..models.pups3 import SQRT3, Params

# pyplot with the backend that tensejax.views.drawing picks (headless outside a Jupyter kernel)
from .drawing import mechanism_3d, plt, structure_3d  # noqa: F401  (mechanism_3d, structure_3d: this module's API)


def save(fig, path) -> None:
    """Write ``fig`` to ``path`` (format from the suffix) and close it."""
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


# --- stiffness (Sec. 3.4) -------------------------------------------------------------------------


def fig6_stiffness_maps(smap, *, log: bool = True):
    """Fig. 6: K_{Ci,x}, K_{Ci,y}, K_{Ci,z} (normalised by K) over the slice z of a
    :class:`tensejax.stiffness.StiffnessMap`; masked points left blank, each maximum marked."""
    from matplotlib.colors import LogNorm

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4), constrained_layout=True)
    for a, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
        k = smap.stiffness[..., a]
        norm = LogNorm(np.nanmin(k), np.nanmax(k)) if log and np.any(np.isfinite(k)) else None
        mesh = ax.pcolormesh(smap.x, smap.y, k, shading="nearest", norm=norm, cmap="viridis")
        if np.any(np.isfinite(k)):
            iy, ix = np.unravel_index(np.nanargmax(k), k.shape)
            ax.plot(smap.x[ix], smap.y[iy], "r+", ms=12, label=f"max {k[iy, ix]:.3g}")
            ax.legend(loc="upper right", fontsize=8)
        fig.colorbar(mesh, ax=ax, label=f"$K_{{C_{smap.node},{name}}}$ / K")
        ax.set(xlabel="x", ylabel="y", aspect="equal", title=f"({'abc'[a]}) $K_{{C_{smap.node},{name}}}$ / K")
    fig.suptitle(f"Stiffness at node C{smap.node}, z = {smap.z:g} ({smap.method}; normalised by K, Eq. 18)")
    return fig


def fig7_stiffness_sphere(sphere, *, title: str | None = None):
    """Fig. 7: the radial surface k(d) d around node C_i (k normalised by K) of a
    :class:`tensejax.stiffness.Sphere`, with e_max, e_int, e_min and the actuator line A_iC_i."""

    d, k = np.asarray(sphere.directions), np.asarray(sphere.stiffness)
    r = k[..., None] * d
    fig = plt.figure(figsize=(7.5, 7))
    ax = fig.add_subplot(projection="3d")
    colours = plt.cm.viridis(k / k.max())
    ax.plot_surface(r[..., 0], r[..., 1], r[..., 2], facecolors=colours, alpha=0.45, linewidth=0, shade=False)
    ks, es = np.asarray(sphere.principal.stiffness), np.asarray(sphere.principal.directions)
    for name, kk, e, c in zip(("e_max", "e_int", "e_min"), ks, es, ("r", "g", "b"), strict=True):
        ax.plot(*np.stack([-kk * e, kk * e]).T, color=c, lw=2, label=f"${name[0]}_{{{name[2:]}}}$: k = {kk:.3g}")
    axis = np.asarray(sphere.actuator) * 1.15 * ks[0]
    i = sphere.node
    angle = float(sphere.principal.actuator_angle)
    ax.plot(*np.stack([-axis, axis]).T, "k--", lw=1.5, label=f"$e_{{A_{i}C_{i}}}$ ({angle:.1f} deg from $e_{{max}}$)")
    lim = ks[0] * 1.05
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(-lim, lim), xlabel="k_x / K", ylabel="k_y / K", zlabel="k_z / K")
    ax.set_box_aspect((1, 1, 1))
    ax.legend(loc="upper left", fontsize=8)
    x = np.asarray(sphere.compliance.equilibrium.x)
    ax.set_title(title or f"Stiffness at C{i} in all directions (normalised by K), x = {np.round(x, 3)}")
    return fig


def stiffness_error_map(exact, fd):
    """Relative error |K_fd / K_exact - 1| of the paper's finite differences over a slice, per axis
    (two :class:`tensejax.stiffness.StiffnessMap` of the same grid), on a log colour scale."""
    from matplotlib.colors import LogNorm

    err = np.abs(fd.stiffness / exact.stiffness - 1.0)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4), constrained_layout=True)
    finite = err[np.isfinite(err) & (err > 0)]
    norm = LogNorm(finite.min(), finite.max()) if finite.size else None
    for a, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
        mesh = ax.pcolormesh(exact.x, exact.y, err[..., a], shading="nearest", norm=norm, cmap="magma")
        fig.colorbar(mesh, ax=ax, label="relative error")
        ax.set(xlabel="x", ylabel="y", aspect="equal", title=f"$K_{{C_{exact.node},{name}}}$: |fd / exact - 1|")
    fig.suptitle(f"Paper's finite differences vs exact linearisation, z = {exact.z:g}")
    return fig


# --- allowable external forces (Sec. 3.3) ---------------------------------------------------------


def _reason_markers(ax, forces) -> None:
    """Mark, on a (v1, v2) map in degrees, the directions not limited by a cable going slack."""

    V1, V2 = np.meshgrid(np.degrees(forces.v1), np.degrees(forces.v2), indexing="ij")
    reason = forces.reason
    for name, marker in (("no_convergence", "x"), ("unstable", "o"), ("jump", "^"), ("actuator_in_tension", "s")):
        sel = reason == name
        if np.any(sel):
            ax.scatter(V1[sel], V2[sel], s=6, marker=marker, c="w", lw=0.6, label=f"{name} ({int(sel.sum())})")
    ax.legend(loc="lower left", fontsize=7, title="limited by (rest: cable_slack)", title_fontsize=7)


def fig5_allowable_forces(forces, *, title: str | None = None):
    """Fig. 5: the allowable set of a :class:`tensejax.loads.AllowableForces`, as the surface
    |f_T|/K over (v1, v2) (colour bar; limiting conditions marked) and the boundary surface in force
    space, |f_T|/K times the direction of Eq. 17."""

    f = np.asarray(forces.max_force)
    fig = plt.figure(figsize=(14, 5.6), constrained_layout=True)
    ax = fig.add_subplot(1, 2, 1)
    mesh = ax.pcolormesh(np.degrees(forces.v1), np.degrees(forces.v2), f.T, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="$\\|f_T\\|$ / K")
    _reason_markers(ax, forces)
    ax.set(xlabel="$v_1$ (deg)", ylabel="$v_2$ (deg)", title="(a) largest allowable $\\|f_T\\|$ / K (Eq. 17)")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    r = f[..., None] * forces.directions
    colours = plt.cm.viridis((f - f.min()) / max(np.ptp(f), 1e-12))
    ax3.plot_surface(r[..., 0], r[..., 1], r[..., 2], facecolors=colours, linewidth=0.1, edgecolor="k", alpha=0.8)
    ax3.set(xlabel="$f_x$ / K", ylabel="$f_y$ / K", zlabel="$f_z$ / K", title="(b) boundary of the allowable set")
    ax3.set_box_aspect((np.ptp(r[..., 0]), np.ptp(r[..., 1]), np.ptp(r[..., 2])))
    fig.suptitle(title or f"Allowable external forces at the tripod apex (criterion {forces.criterion}; "
                 f"normalised by K; resolution {forces.resolution:g})")  # fmt: skip
    return fig


def allowable_forces_criteria(exact, paper, *, labels=("exact criterion", "paper's criterion"), title=None):
    """Two allowable sets side by side and their difference, over (v1, v2): by default |f_T|/K with the
    exact criterion (reduced Hessian positive definite) and with the paper's (Newton converges, no
    jump); ``labels`` names the two sets otherwise (e.g. two mechanisms)."""

    fig, axes = plt.subplots(1, 3, figsize=(17, 4.8), constrained_layout=True)
    vmax = max(np.max(exact.max_force), np.max(paper.max_force))
    panels = (
        (exact, exact.max_force, f"(a) {labels[0]}", "viridis", (0, vmax)),
        (paper, paper.max_force, f"(b) {labels[1]}", "viridis", (0, vmax)),
        (None, paper.max_force - exact.max_force, "(c) (b) minus (a)", "magma", (None, None)),
    )
    for ax, (forces, value, name, cmap, (lo, hi)) in zip(axes, panels, strict=True):
        marked = forces is not None
        forces = forces or exact
        v1, v2 = np.degrees(forces.v1), np.degrees(forces.v2)
        mesh = ax.pcolormesh(v1, v2, np.asarray(value).T, shading="nearest", cmap=cmap, vmin=lo, vmax=hi)
        fig.colorbar(mesh, ax=ax, label="$\\|f_T\\|$ / K")
        if marked:
            _reason_markers(ax, forces)
        ax.set(xlabel="$v_1$ (deg)", ylabel="$v_2$ (deg)", title=name)
    fig.suptitle(title or "Allowable $\\|f_T\\|$ / K: exact versus the paper's stability criterion (normalised by K)")
    return fig


def force_map(fmap):
    """Allowable loads over a slice of the Cartesian workspace (a :class:`tensejax.slices.ForceMap`):
    (a) the largest payload straight down and (b) the weakest direction's magnitude, with arrows of its
    horizontal part; forces normalised by K, poses outside the workspace blank."""

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    panels = ((fmap.payload, "(a) largest payload straight down"), (fmap.weakest, "(b) weakest direction"))
    for ax, (value, name) in zip(axes, panels, strict=True):
        mesh = ax.pcolormesh(fmap.x, fmap.y, value, shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="$\\|f_T\\|$ / K")
        ax.set(xlabel="x", ylabel="y", aspect="equal", title=name)
    v1, v2 = fmap.weakest_direction[..., 0], fmap.weakest_direction[..., 1]
    X, Y = np.meshgrid(fmap.x, fmap.y)
    axes[1].quiver(X, Y, np.cos(v1) * np.cos(v2), np.sin(v1) * np.cos(v2), color="w", scale=25, width=0.004)
    n1, n2 = fmap.forces.max_force.shape[-2:]
    fig.suptitle(f"Allowable tripod forces over the slice z = {fmap.z:g} (criterion {fmap.forces.criterion}; "
                 f"{n1} x {n2} directions; normalised by K)")  # fmt: skip
    return fig


# --- small vibrations (beyond the paper) ----------------------------------------------------------


def mode_shapes(modes, L: float | None = None, amplitude: float = 0.15):
    """Every mode of a single-configuration :class:`tensejax.vibrations.Modes` in 3D: the equilibrium
    (grey) and the mechanism displaced by +-``amplitude`` along the mode (largest q component; blue, red):
    actuators A_iC_i (thick), cables C_iC_{i+1}, tripod struts to the apex. ``L``: the cable length
    (default the paper's)."""

    L = Params().L if L is None else L

    e = modes.equilibrium
    f = np.asarray(modes.frequencies_hz)
    fig = plt.figure(figsize=(15, 9), constrained_layout=True)
    for k in range(len(f)):
        ax = fig.add_subplot(2, (len(f) + 1) // 2, k + 1, projection="3d")
        shapes = mode_nodes(e.q, e.rho, np.asarray(modes.modes)[k], L, amplitude)
        for key, colour, lw in (("0", "0.6", 1.0), ("+", "tab:blue", 1.6), ("-", "tab:red", 1.6)):
            a, c, t = shapes[key]["A"], shapes[key]["C"], shapes[key]["T"]
            for i in range(3):
                ax.plot(*np.stack([a[i], c[i]]).T, color=colour, lw=2.5 * lw)
                ax.plot(*np.stack([c[i], c[(i + 1) % 3]]).T, color=colour, lw=lw)
                ax.plot(*np.stack([c[i], t]).T, color=colour, lw=0.6 * lw, ls=":")
            ax.plot(*np.vstack([a, a[:1]]).T, color=colour, lw=0.6 * lw, ls="--")
        ax.set(xlabel="x", ylabel="y", zlabel="z", title=f"mode {k + 1}: {f[k]:.4g} Hz")
        ax.set_box_aspect((1, 1, 1))
    fig.suptitle(f"Mode shapes about the equilibrium at rho = {np.round(np.asarray(e.rho), 4).tolist()} "
                 f"(grey; blue and red: +- {amplitude:g} along each mode)")  # fmt: skip
    return fig


def frequency_map(fmap, modes: tuple = (0, -1)):
    """Natural frequencies over a slice of the Cartesian workspace (a
    :class:`tensejax.vibrations.FrequencyMap`): one panel per mode index in ``modes`` (default the
    lowest and the highest), poses outside the workspace blank."""

    f = fmap.frequencies_hz
    fig, axes = plt.subplots(1, len(modes), figsize=(6 * len(modes), 4.8), constrained_layout=True, squeeze=False)
    for ax, k in zip(axes[0], modes, strict=True):
        mesh = ax.pcolormesh(fmap.x, fmap.y, f[..., k], shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="frequency (Hz)")
        ax.set(xlabel="x", ylabel="y", aspect="equal", title=f"mode {np.arange(f.shape[-1])[k] + 1} of {f.shape[-1]}")
    fig.suptitle(f"Natural frequencies over the slice z = {fmap.z:g}")
    return fig


# --- workspaces and stability (Secs. 4.5, 4.6, 4.8) -----------------------------------------------


def fig8_actuator_workspace(L: float, rho_max: float = 3.0, n: int = 48):
    """The S1 = 0 surface (Eq. 25) bounding the theoretical actuator workspace (Fig. 8), with the vertices
    (ii)-(iv) of Sec. 4.4 marked. For each (rho1, rho2) the boundary rho3 solves S1 = 0, a quadratic in
    rho3^2; both roots are drawn (the tube's two sheets)."""

    t = np.linspace(0.0, rho_max, n)
    R1, R2 = np.meshgrid(t, t)
    p1, p2 = R1**2, R2**2
    b = (2 + SQRT3) * L**2 + p1 + p2  # S1 = -p3^2 + b p3 + c
    c = (2 + SQRT3) * L**2 * (p1 + p2) - p1**2 - p2**2 + p1 * p2 - (7 + 4 * SQRT3) * L**4
    disc = b**2 + 4 * c
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for sign in (-1.0, 1.0):
        p3 = np.where(disc >= 0, (b + sign * np.sqrt(np.maximum(disc, 0))) / 2, np.nan)
        R3 = np.sqrt(np.where(p3 >= 0, p3, np.nan))
        R3 = np.where(R3 <= rho_max, R3, np.nan)
        ax.plot_surface(R1, R2, R3, alpha=0.45, cmap="viridis", linewidth=0, rstride=1, cstride=1)
    v = singular_vertices(L)
    ax.scatter(*v.T, color="red", s=40, depthshade=False, label="singular configurations (ii)-(iv)")
    for name, p in zip(("ii", "iii", "iv"), v, strict=True):
        ax.text(*p, f" ({name})", color="red")
    ax.set(xlabel="$\\rho_1$", ylabel="$\\rho_2$", zlabel="$\\rho_3$", xlim=(0, rho_max), ylim=(0, rho_max))
    ax.set_zlim(0, rho_max)
    ax.set_title(f"Actuator workspace boundary $S_1 = 0$ (Eq. 25), L = {L:.4g}")
    ax.legend(loc="upper left")
    return fig


def fig9_cartesian_slices(slices: list, rng, unloaded_volume: float):
    """Boundaries of Cartesian-workspace slices (Fig. 9). ``slices``: (z, X, Y, margin) from
    ``workspace.slice_grid``; the boundary is the zero contour of the margin."""

    fig, ax = plt.subplots(figsize=(6.5, 6))
    colours = plt.cm.viridis([i / max(1, len(slices) - 1) for i in range(len(slices))])
    handles = []
    for (z, X, Y, m), col in zip(slices, colours, strict=True):
        ax.contour(X, Y, m, levels=[0.0], colors=[col])
        handles.append(mlines.Line2D([], [], color=col, label=f"z = {z:.2f}"))
    ax.set(xlabel="x", ylabel="y", aspect="equal")
    ax.set_title(
        f"Cartesian workspace slices, L = {rng.L:.4g}, $\\rho \\in$ [{rng.rho_min:g}, {rng.rho_max:g}]\n"
        f"volume (z > 0) = {unloaded_volume:.3f}"
    )
    ax.legend(handles=handles, fontsize=8)
    return fig


def stability_map(result: dict, rho3_index: int | None = None):
    """Smallest reduced-Hessian eigenvalue (/K) over slices rho3 = const of the actuator workspace
    (``stability.stability_map``); blank outside S1 > 0."""

    grid, eig = result["grid"], result["min_eig"]
    n = grid.shape[2]
    picks = [rho3_index] if rho3_index is not None else sorted({0, n // 3, 2 * n // 3, n - 1})
    fig, axes = plt.subplots(1, len(picks), figsize=(4.3 * len(picks), 4), constrained_layout=True, squeeze=False)
    vmax = np.nanmax(eig)
    for ax, k in zip(axes[0], picks, strict=True):
        mesh = ax.pcolormesh(grid[:, :, k, 0], grid[:, :, k, 1], eig[:, :, k], shading="nearest", vmin=0, vmax=vmax)
        ax.set(xlabel="$\\rho_1$", ylabel="$\\rho_2$", title=f"$\\rho_3$ = {grid[0, 0, k, 2]:.3f}", aspect="equal")
    fig.colorbar(mesh, ax=axes[0].tolist(), label="min eigenvalue of reduced Hessian / K")
    fig.suptitle(f"Stability over the actuator workspace (min = {result['minimum']:.3g} K)")
    return fig


def loaded_vs_unloaded(result: dict, heights: tuple = (0.5, 1.5, 2.5), title: str = "loaded"):
    """Slices of the loaded workspace (``workspace.loaded_workspace``) beside the unloaded one on the same
    grid: cells inside both, only unloaded, only loaded."""
    from matplotlib.colors import ListedColormap

    z = np.asarray(result["z"])
    ks = sorted({int(np.argmin(np.abs(z - h))) for h in heights})
    fig, axes = plt.subplots(1, len(ks), figsize=(4.3 * len(ks), 4.2), constrained_layout=True, squeeze=False)
    cmap = ListedColormap(["white", "tab:orange", "tab:blue", "tab:green"])
    for ax, k in zip(axes[0], ks, strict=True):
        code = result["unloaded_inside"][:, :, k] * 1 + result["inside"][:, :, k] * 2
        pts = result["points"][:, :, k]
        ax.pcolormesh(pts[..., 0], pts[..., 1], code, cmap=cmap, vmin=-0.5, vmax=3.5, shading="nearest")
        ax.set(xlabel="x", ylabel="y", title=f"z = {z[k]:.2f}", aspect="equal")
    fig.suptitle(
        f"Workspace {title}: green both, orange unloaded only, blue loaded only "
        f"(volumes {result['unloaded_volume_same_grid']:.2f} unloaded, {result['volume']:.2f} loaded, same grid)"
    )
    return fig


def design_history(result: dict):
    """Objective and free design variables against the optimiser step (``tensejax.design.run``'s result)."""
    history = result["history"]
    steps = [h["step"] for h in history]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(9.5, 3.8), constrained_layout=True)
    ax0.plot(steps, [h["objective"] for h in history], marker="o", ms=3)
    ax0.set(xlabel="step", ylabel=f"objective ({result['sense']}imise)", title=result["objective"])
    for k in result["free"]:
        ax1.plot(steps, [h["design"][k] for h in history], marker="o", ms=3, label=k)
    ax1.set(xlabel="step", ylabel="K, K_base (paper's K = 1); L", title="design variables")
    ax1.legend()
    fig.suptitle(f"verified optimum: {result['objective_final']:.4g} (from {result['objective_initial']:.4g})")
    return fig


def pareto_front(result: dict):
    """Usable workspace volume against the smallest stiffness over it (``tensejax.front.pareto``): the
    verified non-dominated designs joined in order, the dominated ones grey, each labelled L; [rho range]."""
    fig, ax = plt.subplots(figsize=(6.4, 4.6), constrained_layout=True)
    point = lambda d: (d["verification"]["usable_volume"], d["verification"]["min_stiffness"])  # noqa: E731
    front = [point(d) for d in result["front"]]
    ax.scatter(*zip(*(point(d) for d in result["designs"]), strict=True), c="0.7", s=18, label="dominated")
    ax.plot(*zip(*front, strict=True), "o-", color="C0", label="non-dominated (verified)")
    for d in result["front"]:
        v = d["variables"]
        ax.annotate(f"L {v['L']:.2f}; [{v['rho_min']:.2f}, {v['rho_max']:.2f}]", point(d), fontsize=7,
                    xytext=(4, 3), textcoords="offset points")  # fmt: skip
    s = result["setup"]
    ax.set(xlabel=f"usable workspace volume (z > {s['clearance']:g})", ylabel="smallest stiffness over it (units of K)",
           title=f"workspace against stiffness under gravity, m g = {s['m'] * s['g']:.3g}")  # fmt: skip
    ax.legend(fontsize=8)
    return fig
