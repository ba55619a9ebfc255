"""Generators of the classic large structures, as descriptions (:class:`~tensejax.structures.description.Structure`).

- :func:`net`: a cable net, an m x n grid of nodes joined to their grid neighbours by springs, the boundary
  fixed and a load on every free node: with springs of rest length 0 its equilibrium is linear in the loads
  (a spring of stiffness k is the force density q = k of the force density method, Schek 1974), the
  benchmark of form-finding codes such as JAX FDM.
- :func:`tower`: a tower of ``stages`` stacked prisms of ``bars`` struts each (Kenner-type stages, Snelson's
  and Fuller's towers: Motro, *Tensegrity*, 2003, ch. 3), every ring shared by the stages below and above it,
  the bottom ring fixed.
- :func:`dome`: a Geiger cable dome (D. H. Geiger, US patent 4,736,553, 1988; S. Pellegrino, "A class of
  tensegrity domes", Int. J. Space Structures 7(2), 1992): a fixed outer compression ring, concentric rings
  of vertical struts, each strut's top held by a ridge cable and its bottom by a diagonal cable from the ring
  outside it, hoop cables around the struts' bottoms, and a central hub held by the innermost ridges; the
  cables elastic (E·A and a prestress at the drawing).
"""

from __future__ import annotations

import math

import numpy as np

from .description import Builder, Structure


def _check(name: str, value, least: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise ValueError(f"{name} must be a whole number >= {least}, got {value!r}")
    return int(value)


def net(m: int = 6, n: int = 6, *, spacing: float = 1.0, stiffness: float = 1.0, load=(0.0, 0.0, -0.1)) -> Structure:
    """An m x n cable net in the plane z = 0 (node ``N{i}_{j}`` at (i, j) ``spacing``), springs of rest length
    0 and ``stiffness`` between grid neighbours, the boundary nodes fixed, ``load`` on every other node; the
    output is the node nearest the centre."""
    m, n = _check("m", m, 3), _check("n", n, 3)
    b = Builder(f"net {m} x {n}")
    name = lambda i, j: f"N{i}_{j}"  # noqa: E731
    for i in range(m):
        for j in range(n):
            edge = i in (0, m - 1) or j in (0, n - 1)
            b.node(name(i, j), [i * spacing, j * spacing, 0.0], support="fixed" if edge else None,
                   load=None if edge else list(load))  # fmt: skip
    for i in range(m):
        for j in range(n):
            if i + 1 < m and j not in (0, n - 1):
                b.spring(name(i, j), name(i + 1, j), stiffness=stiffness, name=f"s{i}_{j}x")
            if j + 1 < n and i not in (0, m - 1):
                b.spring(name(i, j), name(i, j + 1), stiffness=stiffness, name=f"s{i}_{j}y")
    return b.gravity([0.0, 0.0, 0.0]).output(name(m // 2, n // 2)).build()


def dome(sectors: int = 6, rings: int = 2, *, radius: float = 1.0, rise: float = 0.25, strut: float = 0.15,
         EA: float = 100.0, prestress: float = 0.1) -> Structure:  # fmt: skip
    """A Geiger cable dome of ``sectors`` radial sectors and ``rings`` rings of struts: the outer ring ``O{s}`` fixed
    on a circle of ``radius`` at z = 0; ring k (1 = outermost) on the circle of radius radius (rings + 1 - k) /
    (rings + 1), its struts ``strut{k}_{s}`` (bars, vertical, of length ``strut``) from ``T{k}_{s}`` on the
    spherical cap of ``rise`` through the rim down to ``B{k}_{s}``; in each sector the ridge cable from the node
    outside (the outer ring, or the top of ring k - 1) to ``T{k}_{s}``, the diagonal cable from the same node to
    ``B{k}_{s}``, the hoop cable ``B{k}_{s}``-``B{k}_{s+1}``; the hub ``C`` at the top, held by the ridges from the
    innermost ring. Cables elastic, of ``EA`` and ``prestress`` (their force at the drawing); no gravity. The
    output is the hub."""
    sectors, rings = _check("sectors", sectors, 3), _check("rings", rings, 1)
    b = Builder(f"Geiger dome {rings} x {sectors}")
    cap = lambda r: rise * (1.0 - (r / radius) ** 2)  # noqa: E731
    angle = lambda s: 2 * math.pi * s / sectors  # noqa: E731
    for s in range(sectors):
        b.node(f"O{s}", [radius * math.cos(angle(s)), radius * math.sin(angle(s)), 0.0], support="fixed")
    for k in range(1, rings + 1):
        r = radius * (rings + 1 - k) / (rings + 1)
        for s in range(sectors):
            b.node(f"T{k}_{s}", [r * math.cos(angle(s)), r * math.sin(angle(s)), cap(r)])
            b.node(f"B{k}_{s}", [r * math.cos(angle(s)), r * math.sin(angle(s)), cap(r) - strut])
    b.node("C", [0.0, 0.0, rise])
    cable = {"EA": EA, "prestress": prestress}
    for k in range(1, rings + 1):
        for s in range(sectors):
            outside = f"O{s}" if k == 1 else f"T{k - 1}_{s}"
            b.bar(f"T{k}_{s}", f"B{k}_{s}", name=f"strut{k}_{s}")
            b.cable(outside, f"T{k}_{s}", name=f"ridge{k}_{s}", **cable)
            b.cable(outside, f"B{k}_{s}", name=f"diagonal{k}_{s}", **cable)
            b.cable(f"B{k}_{s}", f"B{k}_{(s + 1) % sectors}", name=f"hoop{k}_{s}", **cable)
    for s in range(sectors):
        b.cable(f"T{rings}_{s}", "C", name=f"ridge{rings + 1}_{s}", **cable)
    return b.gravity([0.0, 0.0, 0.0]).output("C").build()


def tower(stages: int = 3, bars: int = 3, *, radius: float = 1.0, height: float = 1.0, stiffness: float = 1.0,
          rest_length: float = 0.8, bar_length: float | None = None,
          twist: float | None = None) -> Structure:  # fmt: skip
    """A tower of ``stages`` prisms of ``bars`` struts: rings ``R{k}_{i}`` (k = 0 .. stages) of ``bars`` nodes
    on circles of ``radius``, ``height`` apart, each drawn turned by ``twist`` degrees from the one below; in
    stage k a bar from ring k node i to ring k + 1 node i, a spring from ring k node i + 1 to ring k + 1 node i
    (the verticals) and springs around ring k + 1; ring 0 fixed. Springs of ``stiffness`` and ``rest_length``
    (shorter than drawn: the tower is prestressed; with rest length 0 the springs pull the inner stages flat);
    bars of ``bar_length`` (default the drawn one). Every stage of the tower is a Kenner prism
    (``tensejax/structures/examples/kenner*.json`` for one stage), whose equilibrium twist is 90 + 180 / bars
    degrees, the default ``twist``: the drawing then needs only its heights and radii relaxed. The output is the
    top ring's centre."""
    stages, bars = _check("stages", stages, 1), _check("bars", bars, 3)
    b = Builder(f"tower {stages} x {bars}")
    turn = math.radians(90.0 + 180.0 / bars if twist is None else twist)
    points = lambda k: [  # noqa: E731
        [radius * math.cos(2 * math.pi * i / bars + k * turn), radius * math.sin(2 * math.pi * i / bars + k * turn),
         k * height]
        for i in range(bars)
    ]  # fmt: skip
    for k in range(stages + 1):
        for i, p in enumerate(points(k)):
            b.node(f"R{k}_{i}", p, support="fixed" if k == 0 else None)
    drawn = float(np.linalg.norm(np.subtract(points(1)[0], points(0)[0])))
    for k in range(stages):
        for i in range(bars):
            j = (i + 1) % bars
            b.bar(f"R{k}_{i}", f"R{k + 1}_{i}", length=bar_length or drawn, name=f"bar{k}_{i}")
            b.spring(
                f"R{k}_{j}", f"R{k + 1}_{i}", stiffness=stiffness, rest_length=rest_length, name=f"vertical{k}_{i}"
            )
            b.spring(
                f"R{k + 1}_{i}", f"R{k + 1}_{j}", stiffness=stiffness, rest_length=rest_length, name=f"ring{k + 1}_{i}"
            )
    return b.gravity([0.0, 0.0, 0.0]).output(*(f"R{stages}_{i}" for i in range(bars))).build()
