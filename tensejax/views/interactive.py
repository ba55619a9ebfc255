"""An interactive 3D view of a structure for notebooks (plotly, the ``interop`` extra): turn and zoom it, read
every node and member on hover. Public as ``tensejax.interactive``.
"""

from __future__ import annotations

import numpy as np

from ..engine.solution import Status
from .drawing import node_forces, one_point, slack_members


def _segments(x, members, values):
    """Coordinates of the members' segments, separated by None, and a value per vertex (for colours, hover)."""
    xs, ys, zs, per = [], [], [], []
    for m, v in zip(members, values, strict=True):
        for p in (x[m.i], x[m.j]):
            xs.append(p[0]), ys.append(p[1]), zs.append(p[2]), per.append(v)
        xs.append(None), ys.append(None), zs.append(None), per.append(v)
    return xs, ys, zs, per


def structure_view(structure, equilibrium=None, *, loads=None, params=None, arrow: float = 0.15):
    """A ``plotly.graph_objects.Figure`` of a structure (a :class:`tensejax.structure.Structure` or a prepared
    :class:`tensejax.tensegrity.Tensegrity`) at one equilibrium (default the drawing, without forces): bars thick,
    cables and springs thin, coloured by their force (tension red, compression blue, one colour bar), slack members
    dashed grey, fixed nodes as black diamonds and line or plane nodes as open ones, the node loads (``loads``, as
    :func:`tensejax.tensegrity.solve` takes them; default the described ones) and the nodes' weights under gravity
    as arrows (cones; the longest ``arrow`` times the structure's size); node and member names, forces and lengths
    on hover. ``params`` (a :class:`~tensejax.models.arrays.StructureParams`): the masses and gravity of the
    weights, default the described ones."""
    import plotly.graph_objects as go

    s, x, force = one_point(structure, equilibrium, "structure_view shows")
    lengths = np.linalg.norm(x[[m.j for m in s.members]] - x[[m.i for m in s.members]], axis=1)
    slack = slack_members(s, force)
    top = 1.0 if force is None else max(float(np.nanmax(np.abs(force))), 1e-12)
    fig = go.Figure()
    for label, pick, width, dash in (
        ("bars", lambda m, k: m.type == "bar" and not slack[k], 9, "solid"),
        ("cables and springs", lambda m, k: m.type != "bar" and not slack[k], 4, "solid"),
        ("slack", lambda m, k: slack[k], 3, "dash"),
    ):
        chosen = [k for k, m in enumerate(s.members) if pick(m, k)]
        if not chosen:
            continue
        members = [s.members[k] for k in chosen]
        values = [0.0 if force is None else float(force[k]) for k in chosen]
        xs, ys, zs, per = _segments(x, members, values)
        _, _, _, text = _segments(x, members, [
            f"{s.members[k].name} ({s.members[k].type})<br>length {lengths[k]:.6g}"
            + ("" if force is None else f"<br>force {force[k]:+.6g}")
            for k in chosen
        ])  # fmt: skip
        colour = "rgb(120,120,120)" if force is None or label == "slack" else per
        line = {"width": width, "dash": dash, "color": colour}
        if not isinstance(colour, str):
            line.update(colorscale="RdBu_r", cmin=-top, cmax=top, showscale=label == "bars" or not any(
                m.type == "bar" and not slack[k] for k, m in enumerate(s.members)),
                colorbar={"title": "member force<br>(tension +)"})  # fmt: skip
        fig.add_trace(go.Scatter3d(x=xs, y=ys, z=zs, mode="lines", name=label, line=line, text=text,
                                   hoverinfo="text"))  # fmt: skip
    kinds = np.array([kind for kind, _ in s.supports])
    for kind, symbol, colour in (("free", "circle", "black"), ("fixed", "diamond", "black"),
                                 ("line", "diamond-open", "black"), ("plane", "square-open", "black")):  # fmt: skip
        idx = np.flatnonzero(kinds == kind)
        if idx.size:
            fig.add_trace(go.Scatter3d(
                x=x[idx, 0], y=x[idx, 1], z=x[idx, 2], mode="markers", name="nodes" if kind == "free" else kind,
                marker={"size": 3 if kind == "free" else 7, "symbol": symbol, "color": colour},
                text=[f"{s.node_names[k]} ({kind})" for k in idx], hoverinfo="text"))  # fmt: skip
    f, weight = node_forces(s, loads, params)
    size = max(float(np.ptp(x, axis=0).max()), 1e-12)
    biggest = max(float(np.max(np.linalg.norm(f, axis=1), initial=0.0)), float(np.max(np.linalg.norm(weight, axis=1),
                  initial=0.0)))  # fmt: skip
    for label, vectors, colour in (("loads", f, "rgb(0,150,60)"), ("weights", weight, "rgb(140,80,0)")):
        idx = np.flatnonzero(np.linalg.norm(vectors, axis=1) > 0)
        if not idx.size:
            continue
        v = vectors[idx] * (arrow * size / biggest)
        fig.add_trace(go.Cone(
            x=x[idx, 0] + v[:, 0], y=x[idx, 1] + v[:, 1], z=x[idx, 2] + v[:, 2], u=v[:, 0], v=v[:, 1], w=v[:, 2],
            anchor="tip", sizemode="absolute", sizeref=arrow * size * 0.5, colorscale=[[0, colour], [1, colour]],
            showscale=False, name=label, showlegend=True,
            text=[f"{label[:-1]} on {s.node_names[k]}: {np.round(vectors[k], 6).tolist()}" for k in idx],
            hoverinfo="text"))  # fmt: skip
    where = "drawing" if equilibrium is None else Status(int(equilibrium.status)).name.lower()
    fig.update_layout(title=f"{s.name} ({where})", scene={"aspectmode": "data"}, margin={"l": 0, "r": 0, "t": 40,
                      "b": 0}, legend={"x": 0, "y": 1})  # fmt: skip
    return fig
