"""The report's sections on the paper's own claims: the closed forms (Secs. 4.1-4.2, 4.7), the allowable
forces (Sec. 3.3), the stiffness (Sec. 3.4), the workspace and its stability (Secs. 4.5-4.6, 4.8)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import closed
from ..analyses import loads, statics
from ..analyses import stability as st
from ..analyses import stiffness as sf
from ..analyses import workspace as ws
from ..models.pups3 import SQRT3
from ..views import plot
from .context import Context, row, save

# --- Sec. 4.1-4.2 and 4.7: the closed forms against the numerical equilibria ------------------------


def unloaded_sample(p, n: int = 1000, seed: int = 0) -> tuple[np.ndarray, object]:
    """``n`` random actuator inputs in [1.5, 3]^3 inside the workspace (S1 > 0, Eq. 25) and their unloaded
    equilibria, reached by the paper's actuator-path continuation from psi_0 = [2, 2, 2] (Sec. 3.1), so
    that the numerical equilibria are not seeded with the closed forms they are compared with."""
    rho = np.random.default_rng(seed).uniform(1.5, 3.0, (4 * n, 3))
    inside = np.asarray(jax.vmap(closed.S1, (0, None))(jnp.asarray(rho), p.L)) > 0
    rho = rho[inside][:n]
    return rho, statics.solve(rho, p, start=np.full(3, 2.0))


def section_closed_forms(ctx: Context) -> tuple[list[dict], list[str]]:
    """Eq. 1, Sec. 4.1 (xi_i and pure translation), Eqs. 22-28, Eqs. 39-40 on an :func:`unloaded_sample`."""
    p = ctx.params
    rho, eq = unloaded_sample(p)
    ok = np.asarray(eq.status) == 0
    n = len(rho)
    e = jax.tree.map(lambda a: np.asarray(a)[ok], eq)
    rho = rho[ok]
    A, C = e.nodes["A"], e.nodes["C"]
    # rotation of the effector triangle relative to the base triangle about Z (Eq. 1)
    a0, c0 = A - A.mean(axis=1, keepdims=True), C - C.mean(axis=1, keepdims=True)
    ang = np.arctan2(a0[..., 0] * c0[..., 1] - a0[..., 1] * c0[..., 0], np.sum(a0[..., :2] * c0[..., :2], axis=-1))
    phi_err = float(np.max(np.abs(np.angle(np.exp(1j * (ang - 5 * np.pi / 6))))))
    tilt = float(np.max(np.abs(c0[..., 2])))
    xi_err = float(np.max(np.abs(e.q[:, :3] - SQRT3 * p.L / 3)))
    x_closed = np.asarray(jax.vmap(closed.direct, (0, None))(jnp.asarray(rho), p.L))
    x_err = float(np.max(np.abs(e.x - x_closed)))
    inv = statics.inverse(x_closed, p)
    rho_err = float(np.max(np.abs(np.asarray(inv.rho) - rho)))
    f_err = float(np.max(np.abs(e.actuator_force - p.K * rho)))
    t_err = float(np.max(np.abs(e.cable_tension - SQRT3 * p.K * p.L / 3)))
    sample = (
        f"{n} random rho in [1.5, 3]^3 with S1 > 0, L = sqrt(2)/2, reached numerically (KKT Newton) by actuator-path "
        f"continuation from psi_0 = [2, 2, 2]; {int(ok.sum())}/{n} converged to stable equilibria"
    )
    tol = 1e-9
    return [
        row(
            "Rotation between base and effector triangles",
            "Eq. 1",
            "5pi/6",
            f"max |phi - 5pi/6| = {phi_err:.2e}",
            phi_err < tol,
            sample,
        ),
        row(
            "xi_i = sqrt(3)L/3 and pure translation of the effector",
            "Sec. 4.1",
            "xi_i = sqrt(3)L/3; C1C2C3 parallel to the base",
            f"max |xi - sqrt(3)L/3| = {xi_err:.2e}; max out-of-plane offset {tilt:.2e}",
            xi_err < tol and tilt < tol,
            sample,
        ),
        row(
            "Direct static problem in closed form",
            "Eqs. 22-25",
            "x(rho)",
            f"max |x - x_closed| = {x_err:.2e}",
            x_err < tol,
            sample,
        ),
        row(
            "Inverse static problem in closed form",
            "Eqs. 26-28",
            "rho(x)",
            f"max |rho_numeric - rho| = {rho_err:.2e}",
            rho_err < tol,
            "numerical inverse statics (Eqs. 14 + 16) at x = x_closed(rho) on the same sample",
        ),
        row(
            "Actuator forces f = K rho (compression)",
            "Eq. 39",
            "K rho_i",
            f"max error {f_err:.2e}",
            f_err < tol,
            sample + "; force = d eta / d rho (envelope theorem)",
        ),
        row(
            "Cable tensions sqrt(3)KL/3, constant",
            "Eq. 40",
            f"{SQRT3 * p.K * p.L / 3:.6f}",
            f"max error {t_err:.2e}",
            t_err < tol,
            sample + "; tension = 2 lambda L",
        ),
        _row_singular_determinants(ctx),
    ], []


def _row_singular_determinants(ctx: Context) -> dict:
    """Eqs. 35-38: det J_D = det B / det A and det J_I = det D / det C, at x = [0.3, -0.2, 1.5]."""
    L = ctx.params.L
    x = jnp.array([0.3, -0.2, 1.5])
    rho = closed.inverse(x, L)
    direct = float(jnp.linalg.det(closed.jacobian_direct(rho, L)) / (closed.det_B(rho, L) / closed.det_A(rho, L)))
    inverse = float(jnp.linalg.det(closed.jacobian_inverse(x, L)) / (closed.det_D(x, L) / closed.det_C(x, L)))
    return row(
        "Singularity determinants",
        "Eqs. 35-38",
        "J_D = A^-1 B, J_I = C^-1 D",
        f"det J_D / (det B / det A) = {direct:.6f}; det J_I / (det D / det C) = {inverse:.6f}",
        abs(direct - 1) < 1e-9 and abs(inverse - 1) < 1e-9,
        "det J_D and det J_I by jacfwd of Eqs. 22-24 and 26-28; Eqs. 35-36 are consistent, while Eqs. 37-38 "
        "carry a different scale (a factor 1/27): their zeros, the singular configurations, are right",
    )


# --- Sec. 3.3: allowable external forces -----------------------------------------------------------


def section_forces(ctx: Context) -> tuple[list[dict], list[str]]:
    """Fig. 5 under both criteria: the symmetry claim, the larger resistance to extension, and the
    ~3.3 K that the paper says can be sustained straight down at psi = [2, 2, 2]."""
    rho = (2.0, 2.0, 2.0)
    exact = loads.allowable_forces(rho, ctx.params, n_v1=36, n_v2=18, criterion="exact")
    paper = loads.allowable_forces(rho, ctx.params, n_v1=36, n_v2=18, criterion="paper")
    down = {}
    for c in ("exact", "paper"):
        d = loads.allowable_forces(rho, ctx.params, v1=[0.0], v2=[-np.pi / 2], criterion=c)
        down[c] = (float(d.max_force[0, 0]), str(d.reason[0, 0]))
    n1 = len(exact.v1)
    rot = float(np.max(np.abs(np.roll(exact.max_force, n1 // 3, axis=0) - exact.max_force)))
    partner = [int(np.argmin(np.abs(np.angle(np.exp(1j * (np.pi - a - exact.v1)))))) for a in exact.v1]
    mirror = float(np.max(np.abs(exact.max_force - exact.max_force[partner])))
    up, low = exact.max_force[:, -1].mean(), exact.max_force[:, 0].mean()
    rows = [
        row(
            "Larger resistance to loads that extend the mechanism",
            "Sec. 3.3, Fig. 5",
            "largest toward +Z",
            f"mean max ||f_T||/K at v2 = {exact.v2[-1]:.2f}: {up:.3f}; at v2 = {exact.v2[0]:.2f}: {low:.3f}",
            bool(up > low),
            f"36 x 18 grid of directions, exact criterion, bracketed to {exact.resolution:g} K",
        ),
        row(
            "Symmetry of the allowable set about the prismatic-joint directions",
            "Sec. 3.3, Fig. 5",
            "symmetric about v1 = -5pi/6, -pi/6, pi/2",
            f"120 deg rotation: max difference {rot:.1e} K; mirror about v1 = pi/2: max difference {mirror:.3f} K",
            False,
            "the set repeats exactly under the 120 deg rotation that maps the mechanism onto itself, but it is "
            "not mirror symmetric: the transversal springs join A_{i+1} to C_i, so the mechanism is chiral and a "
            "reflection gives a different mechanism. Shown by `tensejax forces --json` on a grid whose v1 contains "
            "mirror pairs.",
        ),
        row(
            "Straight down: about 3.3 K can be sustained, but the configuration is unstable",
            "Sec. 3.3",
            "approximately 3.3 K (unstable)",
            f"paper criterion {down['paper'][0]:.4f} K ({down['paper'][1]}); exact criterion {down['exact'][0]:.4f} K "
            f"({down['exact'][1]})",
            abs(down["paper"][0] - 3.3) < 0.1,
            "with the paper's criterion (Newton converges) the symmetric branch is followed to its fold at ~3.27 K, "
            "matching the paper; but two reduced-Hessian eigenvalues cross zero near 0.48 K (a symmetric "
            "bifurcation that Newton walks past): the exact criterion stops there. A slightly tilted force "
            "collapses the mechanism below 0.48 K, which is the paper's 'slight deviation' remark made precise. "
            "`tensejax forces --direction 0 -1.5707963 --criterion paper|exact`",
        ),
    ]
    names = save(plot.fig5_allowable_forces(exact), ctx, "fig5")
    names += save(plot.allowable_forces_criteria(exact, paper), ctx, "forces_criteria")
    return rows, names


# --- Sec. 4.5-4.6 and 4.8: workspace and stability -----------------------------------------------


def section_workspace(ctx: Context) -> tuple[list[dict], list[str]]:
    """The ~70 cubic units of Sec. 4.6 against the slice sum and a Monte Carlo check; Figs. 8 and 9 and
    the loaded workspace beside the unloaded one."""
    r = _range(ctx)
    v, mc = ws.volume(r, dz=0.01), ws.volume_monte_carlo(r)
    wide = ws.volume(r._replace(rho_max=4.0), dz=0.01)["volume"]
    shell = 2 / 3 * np.pi * (r.rho_max**3 - r.rho_min**3)
    rel = abs(v["volume"] - mc["volume"]) / v["volume"]
    rows = [
        row(
            "Cartesian workspace volume, L = sqrt(2)/2, rho in [1.5, 3]",
            "Sec. 4.6, Fig. 9",
            "approximately 70",
            f"{v['volume']:.4f} (z > 0), {2 * v['volume']:.4f} (both sides)",
            False,
            f"slice sum with dz = 0.01 as in the paper ({len(v['z'])} slices); independent Monte Carlo check "
            f"{mc['volume']:.4f} +- {mc['stderr']:.4f} ({rel:.2%} apart). 70 is impossible for this range: the "
            f"workspace lies inside one half spherical shell of volume (2/3)pi(3^3 - 1.5^3) = {shell:.2f}. "
            f"The nearest variant found is rho in [1.5, 4]: {wide:.2f} for z > 0. Shown by `tensejax workspace "
            f"--json`.",
        )
    ]
    names = save(plot.fig8_actuator_workspace(r.L), ctx, "fig8")
    names += save(plot.fig9_cartesian_slices(ws.figure_slices(r, v["z_range"]), r, v["volume"]), ctx, "fig9")
    loaded = ws.loaded_workspace(r, ctx.params._replace(m=0.02 / ctx.params.g), spacing=0.3)
    names += save(plot.loaded_vs_unloaded(loaded, title="gravity m g = 0.02 K"), ctx, "loaded_workspace")
    return rows, names


def section_stability(ctx: Context) -> tuple[list[dict], list[str]]:
    """Eq. 65 (signs of N_1..N_11 at rho = 2), Eqs. 48-53 against the numerical Hessian (Eqs. 41-46) and
    the stability map over the actuator workspace."""
    rho = jnp.full(3, 2.0)
    signs = tuple(int(v) for v in np.asarray(st.sign_table(rho, ctx.params.L)))
    minors = np.asarray(st.leading_minors(st.minimal_hessian(rho, ctx.params.K, ctx.params.L)))
    closed_minors = np.asarray(closed.det_H(rho, ctx.params.K, ctx.params.L))
    rel = float(np.max(np.abs(minors - closed_minors) / np.abs(minors)))
    sym = {1: "+", -1: "-"}
    smap = st.stability_map(_range(ctx), n=12)
    rows = [
        row(
            "Signs of N_1..N_11 at rho = [2, 2, 2]",
            "Eq. 65",
            " ".join(sym[v] for v in st.EQ65_SIGNS),
            " ".join(sym.get(v, "0") for v in signs),
            signs == st.EQ65_SIGNS,
            "N_i from Eqs. 54-64; N_3 (Eq. 56, garbled in the source text) reconstructed exactly from det H_3 "
            "(see tensejax.closed.N)",
        ),
        row(
            "det H_1..H_6 in closed form",
            "Eqs. 48-53",
            "positive at rho = 2",
            f"max relative error vs numeric leading minors {rel:.1e}; all positive: {bool(np.all(minors > 0))}",
            rel < 1e-8 and bool(np.all(minors > 0)),
            "jax.hessian of U in the minimal coordinates (Eqs. 41-44) at the closed-form equilibrium",
        ),
        row(
            "Every unloaded equilibrium in the workspace is a stable minimum",
            "Sec. 4.8",
            "proved graphically (N_i surfaces do not enter the workspace)",
            f"min reduced-Hessian eigenvalue {smap['minimum']:.2e} K over "
            f"{int(np.isfinite(smap['min_eig']).sum())} grid points with S1 > 0",
            smap["minimum"] > 0,
            "general-case test: Z^T Hess(eta) Z positive definite, on a 12^3 grid of [1.5, 3]^3; it tends to 0 "
            "only on S1 = 0 (figure stability_map)",
        ),
    ]
    return rows, save(plot.stability_map(smap), ctx, "stability_map")


# --- Sec. 3.4: stiffness ------------------------------------------------------------------------


def section_stiffness(ctx: Context) -> tuple[list[dict], list[str]]:
    """Fig. 6 maps at z = 2 (exact, 81 x 81) and, on a 31 x 31 grid, exact against the paper's FD method."""

    fine = sf.stiffness_map(z=2.0, n=81, params=ctx.params)
    coarse = sf.stiffness_map(z=2.0, n=31, params=ctx.params)
    fd = sf.stiffness_map(z=2.0, n=31, params=ctx.params, method="fd")
    return rows_stiffness(ctx, fine, coarse, fd), figures_stiffness(ctx, fine, coarse, fd)


def rows_stiffness(ctx: Context, fine, coarse, fd) -> list[dict]:
    """Fig. 6 maxima, infinite z-stiffness where A1C1 is vertical, e_max nearly parallel to A1C1 (Fig. 7)."""
    summ = sf.map_summary(fine)
    kx, ky, kz = (summ[f"K_C1{a}"] for a in "xyz")
    vert = np.asarray(sf.vertical_actuator_xy(1, ctx.params.L))
    err = np.nanmax(np.abs(fd.stiffness / coarse.stiffness - 1.0), axis=(0, 1))
    at_222 = sf.sphere_stiffness(jnp.full(3, 2.0), 1, 24, ctx.params)
    x_002 = closed.inverse(jnp.asarray(closed.HOME), ctx.params.L)
    at_002 = sf.sphere_stiffness(x_002, 1, 24, ctx.params)
    a222, a002 = float(at_222.principal.actuator_angle), float(at_002.principal.actuator_angle)
    return [
        row(
            "Each stiffness map at z = 2 has a distinct maximum",
            "Sec. 3.4, Fig. 6",
            "distinct maxima (figure)",
            f"K_C1x max {kx['max']:.3f} at {np.round(kx['at_max'], 3).tolist()}; K_C1y max {ky['max']:.3f} at "
            f"{np.round(ky['at_max'], 3).tolist()}; K_C1z max {kz['max']:.3g} at {np.round(kz['at_max'], 3).tolist()}",
            True,
            f"exact linearisation on an 81 x 81 grid, {summ['points_inside']} points inside the slice "
            "(rho in [1.5, 3]); the paper gives the maps only as images, so locations are ours",
        ),
        row(
            "K_C1z is infinite where A1C1 is parallel to Z",
            "Sec. 3.4",
            "infinite",
            f"A1C1 vertical at (x, y) = {np.round(vert, 4).tolist()}; the grid maximum of K_C1z lies next to it",
            bool(np.linalg.norm(np.asarray(kz["at_max"]) - vert) < 2 * (fine.x[1] - fine.x[0])),
            "the z-compliance of C1 vanishes there exactly (tests: it grows as the square of the distance)",
        ),
        row(
            "The paper's finite differences (df = K/1000) are accurate",
            "Eq. 18",
            "delta f = K/1000",
            f"max relative error vs exact: x {err[0]:.1e}, y {err[1]:.1e}, z {err[2]:.1e}",
            bool(np.all(err < 1e-3)),
            "31 x 31 grid at z = 2; FD needs 18 extra solves per point, exact one factorisation "
            "(figure stiffness_error)",
        ),
        row(
            "e_max is nearly parallel to A1C1",
            "Sec. 3.4, Fig. 7",
            "very close to parallel",
            f"{a222:.2f} deg at psi = [2, 2, 2]; {a002:.2f} deg at x = [0, 0, 2]",
            max(a222, a002) < 10,
            "principal directions are the eigenvectors of the exact 3 x 3 compliance block of C1",
        ),
        row(
            "Configuration of Fig. 7",
            "Fig. 7 caption vs text",
            "caption: x = [0, 0, 2]; text: psi = [2, 2, 2]",
            f"psi = [2, 2, 2] gives x = {np.round(np.asarray(closed.direct(jnp.full(3, 2.0), ctx.params.L)), 4).tolist()}"  # noqa: E501
            f"; x = [0, 0, 2] needs psi = {np.round(np.asarray(x_002), 4).tolist()}",
            False,
            "an inconsistency inside the paper: the two are different configurations; both are computed (figures "
            "fig7_psi222 and fig7_x002)",
        ),
    ]


def figures_stiffness(ctx: Context, fine, coarse, fd) -> list[str]:
    """Fig. 6, Fig. 7 at both configurations the paper names, and the FD error map."""
    names = save(plot.fig6_stiffness_maps(fine), ctx, "fig6")
    names += save(plot.stiffness_error_map(coarse, fd), ctx, "stiffness_error")
    for name, rho in (
        ("fig7_psi222", jnp.full(3, 2.0)),
        ("fig7_x002", closed.inverse(jnp.asarray(closed.HOME), ctx.params.L)),
    ):
        names += save(plot.fig7_stiffness_sphere(sf.sphere_stiffness(rho, 1, 32, ctx.params)), ctx, name)
    return names


def _range(ctx: Context):
    return ws.Range(L=ctx.params.L)
