"""The generated structures (net, tower, dome) and ``tensejax example``: the Geiger dome solves to a stable,
prestressed equilibrium with the n-fold symmetry of its description; the command prints what the generators
and the shipped examples describe."""

import json
import math

import numpy as np
import pytest

from tensejax import Status, tensegrity
from tensejax.cli import run
from tensejax.structure import dome, load, net, tower


def _sectors(s, sectors):
    """Member indices grouped by kind and ring: the sectors' copies of one member, in sector order."""
    groups = {}
    for k, m in enumerate(s.members):
        kind, _, sector = m.name.rpartition("_")
        groups.setdefault(kind, []).append((int(sector), k))
    return [[k for _, k in sorted(g)] for g in groups.values() if len(g) == sectors]


@pytest.mark.parametrize("load_hub", [False, True])
def test_geiger_dome_is_stable_prestressed_and_symmetric(load_hub):
    """Struts compressed, every cable taut, a stable equilibrium; each member's force the same in every sector (to
    1e-9) and the nodes a rotation of 360/n degrees of one sector's, with and without a load on the hub."""
    n = 6
    s = dome(sectors=n, rings=2)
    t = tensegrity.prepare(s)
    e = tensegrity.solve(t, loads={"C": [0.0, 0.0, -0.05]} if load_hub else None)
    assert int(e.status) == Status.CONVERGED and bool(e.stable)
    f = np.asarray(e.member_force)
    struts = np.array([m.type == "bar" for m in s.members])
    assert np.all(f[struts] < 0) and np.all(f[~struts] > 0)
    groups = _sectors(s, n)
    assert len(groups) == 2 * 4 + 1  # per ring: strut, ridge, diagonal, hoop; the hub's ridges
    for g in groups:
        np.testing.assert_allclose(f[g], f[g[0]], atol=1e-9)
    x = np.asarray(e.nodes)
    c, w = math.cos(2 * math.pi / n), math.sin(2 * math.pi / n)
    turn = np.array([[c, -w, 0.0], [w, c, 0.0], [0.0, 0.0, 1.0]])
    for k in (1, 2):
        for top in "TB":
            ring = x[[s.node(f"{top}{k}_{i}") for i in range(n)]]
            np.testing.assert_allclose(ring[1:], (ring @ turn.T)[:-1], atol=1e-9)
    hub = x[s.node("C")]
    np.testing.assert_allclose(hub[:2], 0.0, atol=1e-12)
    if load_hub:  # the load lowers the hub
        assert hub[2] < np.asarray(tensegrity.solve(t).nodes)[s.node("C"), 2]


def test_example_command_prints_the_generators_and_examples(capsys):
    """`tensejax example NAME [--param VALUE]...` prints the generator's description (the same as calling it) or a
    shipped example's; bad names and sizes exit 2 with one line."""
    for argv, expected in (
        (["example", "tower", "--stages", "2", "--bars", "4"], tower(stages=2, bars=4)),
        (["example", "net", "--m", "4", "--n", "5", "--load", "0", "0", "-1"], net(4, 5, load=(0.0, 0.0, -1.0))),
        (["example", "dome", "--sectors", "5", "--prestress", "0.2"], dome(sectors=5, prestress=0.2)),
        (["example", "kenner4"], load("kenner4")),
    ):
        assert run(argv) == 0
        assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(expected.to_dict()))
    for argv, needle in ((["example", "nope"], "invalid choice"), (["example", "net", "--m", "2"], "m must be")):
        assert run(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0]
