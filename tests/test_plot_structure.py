"""plot.structure_3d and interactive.structure_view: the drawings of a structure at an equilibrium (line
widths, colours by force, slack members dashed, supports, loads and weights, equal axes). The prism is drawn
at Kenner's geometry with its closed-form self-stress as the forces (a true equilibrium without loads), so no
solver runs."""

import math

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from tensejax import Equilibrium, Status, interactive, plot
from tensejax.structure import Builder


def prism_equilibrium():
    """Kenner's 3-prism at twist 150 deg, B0 fixed, B1 on a line, B2 on a plane; forces = the
    self-stress (force densities bars -1, horizontal 1/sqrt 3, verticals 1) times the lengths, with the
    tension-only bottom spring B2-B0 slack (force 0, as if its rest length were longer)."""
    b = Builder("prism")
    supports = ["fixed", {"line": [0.0, 1.0, 0.0]}, {"plane": [0.0, 0.0, 1.0]}]
    for i in range(3):
        a = 2 * math.pi * i / 3
        b.node(f"B{i}", [math.cos(a), math.sin(a), 0.0], support=supports[i])
    for i in range(3):
        a = 2 * math.pi * i / 3 + math.radians(150)
        b.node(f"T{i}", [math.cos(a), math.sin(a), 1.0])
    for i in range(3):
        b.bar(f"B{i}", f"T{i}", name=f"bar{i}")
    for i in range(3):
        b.cable(f"T{i}", f"T{(i + 1) % 3}", name=f"top{i}")
    for i in range(3):
        b.spring(f"B{i}", f"B{(i + 1) % 3}", stiffness=1.0, tension_only=True, name=f"bottom{i}")
    for i in range(3):
        b.spring(f"B{(i + 1) % 3}", f"T{i}", stiffness=1.0, name=f"vertical{i}")
    s = b.output("T0").build()
    x = s.positions
    length = np.array([np.linalg.norm(x[m.j] - x[m.i]) for m in s.members])
    force = np.repeat([-1.0, 1 / math.sqrt(3), 1 / math.sqrt(3), 1.0], 3) * length
    force[8] = 0.0
    out = x[3:].mean(0)
    nan = np.full(0, np.nan)
    e = Equilibrium(
        x=out, q=nan, lam=nan, rho=np.zeros(0), nodes=x, cable_tension=nan, actuator_force=nan, spring_length=nan,
        member_length=length, member_force=force, residual=0.0, iterations=0, min_reduced_hessian_eig=np.nan,
        stable=True, status=Status.CONVERGED, load_factor=1.0,
    )  # fmt: skip
    return s, e


def test_structure_3d_styles():
    s, e = prism_equilibrium()
    fig = plot.structure_3d(s, e, names=True)
    ax = fig.axes[0]
    lines = {ln.get_gid(): ln for ln in ax.lines}
    bars, strings = [lines[f"bar{i}"] for i in range(3)], [lines[f"top{i}"] for i in range(3)]
    assert min(ln.get_linewidth() for ln in bars) > 2 * max(ln.get_linewidth() for ln in strings)
    for ln in bars:  # compression: the blue end of the diverging map, the most compressed the darkest
        r, _, blue, _ = to_rgba(ln.get_color())
        assert blue > r
    for name in ("top0", "vertical1", "bottom0"):  # tension: red
        r, _, blue, _ = to_rgba(lines[name].get_color())
        assert r > blue
    assert lines["bottom2"].get_linestyle() == "--"  # slack tension-only spring
    assert all(lines[n].get_linestyle() == "-" for n in ("bottom0", "top0", "bar0", "vertical0"))
    # the colour bar is centred at 0 and spans the largest |force|
    cbar = fig.axes[1]
    lo, hi = cbar.get_ylim()
    assert lo == pytest.approx(-hi) and hi == pytest.approx(np.max(np.abs(e.member_force)))
    # supports: a filled triangle at the fixed node, a segment along the line, a square in the plane
    fixed = lines["fixed B0"]
    assert fixed.get_marker() == "^" and np.allclose(np.ravel(fixed.get_data_3d()), s.positions[0])
    seg = np.array(lines["line B1"].get_data_3d()).T
    assert np.allclose(np.cross(seg[1] - seg[0], [0.0, 1.0, 0.0]), 0.0) and np.allclose(seg.mean(0), s.positions[1])
    assert [c.get_gid() for c in ax.collections if c.get_gid()] == ["plane B2"]
    assert sorted(t.get_text().strip() for t in ax.texts) == sorted(s.node_names)
    spans = [np.ptp(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    assert np.allclose(spans, spans[0])
    plot.plt.close(fig)


def test_structure_3d_drawing_and_batch():
    s, e = prism_equilibrium()
    fig = plot.structure_3d(s)  # the drawing: no forces, no colour bar
    members = [ln for ln in fig.axes[0].lines if ln.get_gid() in {m.name for m in s.members}]
    assert len(fig.axes) == 1 and len(members) == 12 and all(ln.get_linestyle() == "-" for ln in members)
    plot.plt.close(fig)
    with pytest.raises(ValueError, match="one equilibrium"):
        plot.structure_3d(s, e._replace(nodes=np.stack([e.nodes, e.nodes])))


def test_structure_3d_loads_and_weights():
    """Loads and weights as arrows ending at their nodes, along the force, the longest 0.15 of the size."""
    s, e = prism_equilibrium()
    d = s.to_dict()
    d.update(masses={"T1": 0.5}, gravity=[0.0, 0.0, -2.0])
    from tensejax.structure import from_dict

    s = from_dict(d)
    fig = plot.structure_3d(s, e, loads={"T0": [0.0, 3.0, 0.0]})
    lines = {ln.get_gid(): np.array(ln.get_data_3d()).T for ln in fig.axes[0].lines}
    size = np.ptp(np.asarray(e.nodes), axis=0).max()
    shaft = lines["load T0"]  # from the tail to the node
    assert np.allclose(shaft[1], s.positions[3]) and np.allclose(shaft[1] - shaft[0], [0.0, 0.15 * size, 0.0])
    shaft = lines["weight T1"]  # weight 0.5 * 2 = 1: a third of the load's length
    assert np.allclose(shaft[1], s.positions[4]) and np.allclose(shaft[1] - shaft[0], [0.0, 0.0, -0.15 * size / 3])
    assert not any(gid.startswith("load ") and gid != "load T0" for gid in lines)
    plot.plt.close(fig)


def test_structure_view_interactive():
    """The plotly view: bars, strings and slack members in their traces (slack dashed), colours centred at 0 over
    the largest |force|, supports by kind, one cone per load, names and forces on hover."""
    s, e = prism_equilibrium()
    fig = interactive.structure_view(s, e, loads={"T0": [0.0, 0.0, -1.0], "T2": [1.0, 0.0, 0.0]})
    traces = {t.name: t for t in fig.data}
    assert {"bars", "cables and springs", "slack", "fixed", "line", "plane", "nodes", "loads"} <= set(traces)
    assert traces["slack"].line.dash == "dash" and traces["bars"].line.width > traces["cables and springs"].line.width
    top = np.max(np.abs(e.member_force))
    assert traces["bars"].line.cmin == pytest.approx(-top) and traces["bars"].line.cmax == pytest.approx(top)
    assert all(v < 0 for v in traces["bars"].line.color if v is not None)  # compressed bars
    assert any("bottom2" in t for t in traces["slack"].text if t)
    assert len(traces["loads"].u) == 2 and "load on T0" in traces["loads"].text[0]
    assert list(traces["fixed"].text) == ["B0 (fixed)"]
    drawing = interactive.structure_view(s)  # the drawing: grey, no colour scale
    assert all(t.line.color == "rgb(120,120,120)" for t in drawing.data if t.type == "scatter3d" and t.mode == "lines")
