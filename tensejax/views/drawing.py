"""3D drawings of what is computed: the 3-PUPS (Secs. 2, 3.1, 3.3) and any described structure at an
equilibrium, members coloured by their force. Re-exported by :mod:`tensejax.plot`.
"""

from __future__ import annotations

import sys
import textwrap

import matplotlib
import numpy as np

# Scripts and the CLI stay headless (Agg); inside a Jupyter kernel the kernel's backend (inline) is kept,
# or the notebooks' figures would never be displayed.
if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ..engine.solution import Status
from ..models.arrays import support_basis
from ..models.pups3 import base_nodes, tripod_apex


def mechanism_3d(equilibrium, *, params, tripod: bool = True, ax=None, title: str | None = None):
    """The 3-PUPS at one equilibrium (a single point of a :class:`tensejax.Equilibrium`), with equal axis
    scaling: base nodes A_i on their passive prismatic joints (dotted lines, Eq. 2), effector nodes C_i
    (Eq. 4) and the effector x (Eq. 15), actuator legs A_iC_i (thick), cables C_iC_{i+1} coloured by their
    tension 2 lambda_i L / K (colour bar from 0, a slack cable, to the largest; Eq. 40), base springs
    A_iA_{i+1} and transversal springs A_{i+1}C_i (thin, Eq. 12) and, with ``tripod``, the tripod of struts
    of length ``params.L`` and its apex T (Sec. 3.3). ``ax``: a 3D axes to draw into. Every line carries a
    ``gid`` ("cable 1", "leg 2", "nodes C", ...)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    a, c = np.asarray(equilibrium.nodes["A"], dtype=float), np.asarray(equilibrium.nodes["C"], dtype=float)
    if a.shape != (3, 3):
        raise ValueError(
            f"mechanism_3d draws one equilibrium, got nodes of shape {a.shape}: "
            "pick a point first, e.g. jax.tree.map(lambda v: v[i], eq)"
        )
    tension = np.asarray(equilibrium.cable_tension, dtype=float) / float(params.K)
    if ax is None:
        fig = plt.figure(figsize=(7.5, 6.5))
        ax = fig.add_subplot(projection="3d")
    fig = ax.get_figure()
    nxt = (1, 2, 0)

    def seg(p, q, **kw):
        ax.plot(*np.stack([p, q]).T, **kw)

    reach = 1.3 * max(np.linalg.norm(a, axis=1).max(), 0.3)
    for i, u in enumerate(np.asarray(base_nodes(np.ones(3)))):
        seg(0 * u, reach * u, ls=":", color="0.45", lw=1, gid=f"joint {i + 1}", label=None if i else "prismatic joints")
    for i in range(3):
        first = i == 0
        seg(a[i], a[nxt[i]], color="tab:orange", lw=1, gid=f"base spring {i + 1}",
            label="base springs $A_iA_{i+1}$" if first else None)  # fmt: skip
        seg(a[nxt[i]], c[i], color="tab:green", lw=1, gid=f"transversal spring {i + 1}",
            label="transversal springs $A_{i+1}C_i$" if first else None)  # fmt: skip
        seg(a[i], c[i], color="0.25", lw=5, solid_capstyle="round", gid=f"leg {i + 1}",
            label="actuators $A_iC_i$" if first else None)  # fmt: skip
    cmap, norm = plt.cm.viridis, Normalize(min(0.0, tension.min()), max(tension.max(), 1e-12))
    for i in range(3):
        seg(c[i], c[nxt[i]], color=cmap(norm(tension[i])), lw=3, gid=f"cable {i + 1}")
    points = [np.zeros((1, 3)), a, c, reach * np.asarray(base_nodes(np.ones(3)))]
    if tripod:
        apex = np.asarray(tripod_apex(c, params.L))
        for i in range(3):
            seg(c[i], apex, ls="--", color="0.6", lw=1, gid=f"tripod {i + 1}", label=None if i else "tripod")
        ax.plot(*apex, "k^", ms=6, gid="apex T")
        ax.text(*apex, "  T", fontsize=9)
        points.append(apex[None])
    ax.plot(*a.T, "o", color="tab:red", ms=6, gid="nodes A", label="$A_i$ (base)")
    ax.plot(*c.T, "o", color="tab:blue", ms=6, gid="nodes C", label="$C_i$ (effector)")
    ax.plot(*np.asarray(equilibrium.x, dtype=float), "k*", ms=9, gid="effector x", label="x (Eq. 15)")
    for i in range(3):
        ax.text(*a[i], f"  $A_{i + 1}$", fontsize=9)
        ax.text(*c[i], f"  $C_{i + 1}$", fontsize=9)
    p = np.concatenate(points)
    centre, half = (p.max(0) + p.min(0)) / 2, 0.55 * np.ptp(p, axis=0).max()
    ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half), xlabel="x",
           ylabel="y", zlabel="z")  # fmt: skip
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.legend(loc="upper left", fontsize=7, framealpha=0.6)
    fig.colorbar(ScalarMappable(norm, cmap), ax=ax, shrink=0.6, pad=0.08, label="cable tension $2\\lambda_i L$ / K")
    rho, x = np.round(np.asarray(equilibrium.rho, dtype=float), 3), np.round(np.asarray(equilibrium.x, dtype=float), 3)
    ax.set_title(title or f"3-PUPS at $\\rho$ = {rho}, x = {x} ({Status(int(equilibrium.status)).name.lower()})")
    return fig


def one_point(structure, equilibrium, who: str):
    """(the description, node positions (N, 3), member forces or None) of ``structure`` (a Structure or a prepared
    Tensegrity) at one point of ``equilibrium`` (None: the drawing, without forces); ValueError (``who`` names the
    caller) for a batch."""
    s = getattr(structure, "structure", structure)
    x = np.asarray(s.positions if equilibrium is None else equilibrium.nodes, dtype=float)
    if x.shape != s.positions.shape:
        raise ValueError(
            f"{who} one equilibrium, got nodes of shape {x.shape}: pick a point first, e.g. "
            "jax.tree.map(lambda v: v[i], eq)"
        )
    return s, x, None if equilibrium is None else np.asarray(equilibrium.member_force, dtype=float)


def slack_members(s, force) -> np.ndarray:
    """Which members of ``s`` are slack under ``force`` (None: none): cables and tension-only springs with a
    force <= 0."""
    if force is None:
        return np.zeros(len(s.members), dtype=bool)
    return np.array([(m.type == "cable" or m.tension_only) and f <= 0 for m, f in zip(s.members, force, strict=True)])


def node_forces(s, loads=None, params=None) -> tuple[np.ndarray, np.ndarray]:
    """The node loads (N, 3) (``loads`` as :func:`tensejax.tensegrity.solve` takes them, one point; default the
    described ones) and the nodes' weights (N, 3) (masses and gravity of ``params``, default the described
    ones) that a drawing shows as arrows."""
    f = s.load_array(loads)
    if params is None:
        return f, s.weights()
    return f, np.asarray(params.mass, dtype=float)[:, None] * np.asarray(params.gravity, dtype=float)


def structure_3d(
    structure, equilibrium=None, *, names: bool = False, loads=None, params=None, ax=None, title: str | None = None
):
    """A structure (a :class:`tensejax.structure.Structure` or a :class:`tensejax.tensegrity.Tensegrity`)
    at one equilibrium (a single point of a :class:`tensejax.tensegrity.StructureEquilibrium`; default
    the drawing, without forces), with equal axis scaling: bars thick, cables and springs thin, every
    member coloured by its force (diverging colour map centred at 0, tension positive, with a colour bar),
    slack members dashed grey (a cable or tension-only spring with force <= 0), supports drawn (fixed: a
    filled triangle; line: a short black segment along its direction; plane: a small grey square in the
    plane), the node loads (green) and weights (brown) as arrows, the longest 0.15 times the structure's size
    (``loads`` and ``params`` as :func:`node_forces` takes them), node names with ``names``. ``ax``: a 3D axes to
    draw into. Every artist carries a ``gid``: the member's name, ``"fixed NODE"``, ``"line NODE"``,
    ``"plane NODE"``, ``"nodes"``, ``"load NODE"``, ``"weight NODE"`` (an arrow's shaft), ``"loads"``, ``"weights"``
    (their heads)."""

    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    s, x, force = one_point(structure, equilibrium, "structure_3d draws")
    if ax is None:
        fig = plt.figure(figsize=(7.5, 6.5))
        ax = fig.add_subplot(projection="3d")
    fig = ax.get_figure()
    cmap = plt.cm.coolwarm
    top = 1.0 if force is None or not np.any(np.isfinite(force)) else max(float(np.nanmax(np.abs(force))), 1e-12)
    norm = Normalize(-top, top)
    slack = slack_members(s, force)
    for k, m in enumerate(s.members):
        f = None if force is None else force[k]
        ax.plot(
            *x[[m.i, m.j]].T,
            color="0.4" if f is None else "0.3" if slack[k] else cmap(norm(f)),
            lw=5.0 if m.type == "bar" else 1.6,
            ls="--" if slack[k] else "-",
            solid_capstyle="round",
            gid=m.name,
        )
    size = max(float(np.ptp(x, axis=0).max()), 1e-12)
    r = 0.06 * size
    for name, (kind, d), p in zip(s.node_names, s.supports, x, strict=True):
        if kind == "fixed":
            ax.plot(*p, marker="^", ms=11, color="k", ls="none", gid=f"fixed {name}")
        elif kind == "line":
            ax.plot(*np.stack([p - 1.5 * r * d, p + 1.5 * r * d]).T, color="k", lw=3, gid=f"line {name}")
        elif kind == "plane":
            e1, e2 = support_basis(kind, d).T * r
            square = Poly3DCollection([[p + e1 + e2, p - e1 + e2, p - e1 - e2, p + e1 - e2]], alpha=0.35)
            square.set_facecolor("0.5")
            square.set_gid(f"plane {name}")
            ax.add_collection3d(square)
    ax.plot(*x.T, "o", color="k", ms=3, gid="nodes")
    f, weight = node_forces(s, loads, params)
    biggest = max(float(np.max(np.linalg.norm(np.concatenate([f, weight]), axis=1), initial=0.0)), 1e-300)
    for label, vectors, colour in (("loads", f, "tab:green"), ("weights", weight, "tab:brown")):
        idx = np.flatnonzero(np.linalg.norm(vectors, axis=1) > 0)
        for k in idx:  # a shaft ending at the node (gid "load NODE", "weight NODE"), its head a cone of lines
            v = vectors[k] * (0.15 * size / biggest)
            ax.plot(*np.stack([x[k] - v, x[k]]).T, color=colour, lw=2, gid=f"{label[:-1]} {s.node_names[k]}")
            ax.quiver(*(x[k] - 0.3 * v), *(0.3 * v), color=colour, lw=2, arrow_length_ratio=1.0, gid=label)
    if names:
        for name, p in zip(s.node_names, x, strict=True):
            ax.text(*p, f"  {name}", fontsize=9)
    centre, half = (x.max(0) + x.min(0)) / 2, 0.55 * size + r
    ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half), xlabel="x",
           ylabel="y", zlabel="z")  # fmt: skip
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    handles = [
        Line2D([], [], color="0.4", lw=5.0, label="bar"),
        Line2D([], [], color="0.4", lw=1.6, label="cable, spring"),
        Line2D([], [], color="0.4", lw=1.6, ls="--", label="slack"),
        Line2D([], [], color="k", marker="^", ls="none", label="fixed"),
        Line2D([], [], color="tab:green", lw=2, label="loads"),
        Line2D([], [], color="tab:brown", lw=2, label="weights"),
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=7)
    if force is not None:
        fig.colorbar(ScalarMappable(norm, cmap), ax=ax, shrink=0.6, pad=0.08, label="member force (tension +)")
    where = "drawing" if equilibrium is None else Status(int(equilibrium.status)).name.lower()
    ax.set_title(title or textwrap.fill(f"{s.name} ({where})", 80))
    return fig
