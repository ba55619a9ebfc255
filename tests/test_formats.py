"""Structures from and to other tools' formats: matrices (TsgFEM, MOTES, tnsgrt), COMPAS graphs and JAX FDM
networks, written by the real libraries (compas and jax-fdm, in the test extra), and the ``convert`` command."""

import json

import numpy as np
import pytest

from tensejax import Status, tensegrity
from tensejax.cli import run
from tensejax.structure import example_path, examples, from_compas, from_matrices, load, to_compas, to_matrices

KENNERS = ["kenner3", "kenner4", "kenner5", "kenner6"]


@pytest.mark.parametrize("one_based", [False, True])
@pytest.mark.parametrize("name", KENNERS)
def test_matrices_round_trip_is_identity(name, one_based):
    s = load(name)
    m = json.loads(json.dumps(to_matrices(s, one_based=one_based)))  # through a file's JSON
    assert from_matrices(**m).to_dict() == s.to_dict()


def test_connectivity_matrices_as_tsgfem_writes_them():
    """C_b, C_s with -1 at a member's first node and +1 at its second (rows: members) give the structure of the
    index pairs; a node matrix n x 3 is read as its transpose; a bad row is named."""
    s = load("kenner3")
    m = to_matrices(s)
    n = len(s.node_names)

    def connectivity(pairs):
        C = np.zeros((len(pairs), n))
        for r, (i, j) in enumerate(pairs):
            C[r, i], C[r, j] = -1, 1
        return C

    given = {**m, "bars": connectivity(m["bars"]), "strings": connectivity(m["strings"]).T.T}
    assert from_matrices(**given).to_dict() == s.to_dict()
    assert from_matrices(**{**m, "nodes": np.asarray(m["nodes"]).T}).to_dict() == s.to_dict()
    bad = connectivity(m["bars"])
    bad[1, 0] = 1
    with pytest.raises(ValueError, match="row 1 of the connectivity matrix"):
        from_matrices(**{**m, "bars": bad})
    with pytest.raises(ValueError, match=r"node indices must be in 1 \.\. 6"):
        from_matrices(**{**m, "one_based": True})  # 0-based indices read as 1-based: node 0 is out of range


def test_elastic_cables_from_matrices_equal_springs():
    """Strings by EA and rest length (elastic cables) solve as springs of stiffness EA / l0, tension-only."""
    m = to_matrices(load("kenner3"))
    m.pop("string_stiffness")
    m.pop("tension_only")
    EA, l0 = 2.0, np.array(m.pop("string_rest_length")) + 0.3
    cables = from_matrices(**m, string_EA=EA, string_rest_length=l0)
    springs = from_matrices(**m, string_stiffness=EA / l0, string_rest_length=l0, tension_only=True)
    a, b = (tensegrity.solve(tensegrity.prepare(s)) for s in (cables, springs))
    assert int(a.status) == int(b.status) == Status.CONVERGED
    np.testing.assert_allclose(np.asarray(a.member_force), np.asarray(b.member_force), atol=1e-12)


@pytest.mark.parametrize("name", examples())
def test_compas_round_trip_is_identity(name):
    """Every shipped example (inputs, line and plane supports, masses included) there and back."""
    s = load(name)
    assert from_compas(json.loads(json.dumps(to_compas(s)))).to_dict() == s.to_dict()


def _fdm_net(tmp_path):
    """A 5 x 5 net of force densities written by JAX FDM itself, boundary supported, loads down."""
    from jax_fdm.datastructures import FDNetwork

    nodes = [[i, j, 0.0] for i in range(5) for j in range(5)]
    edges = [(5 * i + j, 5 * i + j + 1) for i in range(5) for j in range(4)]
    edges += [(5 * i + j, 5 * (i + 1) + j) for i in range(4) for j in range(5)]
    net = FDNetwork.from_nodes_and_edges(nodes, edges)
    for k in net.nodes():
        i, j = divmod(k, 5)
        if i in (0, 4) or j in (0, 4):
            net.node_support(k)
        else:
            net.node_load(k, [0.0, 0.1 * (j - 2), -0.5])
    for r, e in enumerate(net.edges()):
        net.edge_forcedensity(e, 1.0 + 0.1 * (r % 7))
    path = tmp_path / "net.json"
    net.to_json(str(path))
    return net, path


def test_jax_fdm_network_solves_to_jax_fdm_equilibrium(tmp_path):
    """A network file written by jax-fdm imports (edges: springs of stiffness q, rest length 0) and solves to
    jax-fdm's own equilibrium (its force density method, the same run), positions and edge forces."""
    from jax_fdm.equilibrium import fdm

    net, path = _fdm_net(tmp_path)
    s = from_compas(path)
    e = tensegrity.solve(tensegrity.prepare(s))
    assert int(e.status) == Status.CONVERGED
    eq = fdm(net)
    x = np.array([eq.node_coordinates(k) for k in net.nodes()])
    np.testing.assert_allclose(np.asarray(e.nodes), x, atol=1e-9)
    forces = {f"edge{u}_{v}": eq.edge_force((u, v)) for u, v in net.edges()}
    np.testing.assert_allclose(np.asarray(e.member_force), [forces[m.name] for m in s.members], atol=1e-9)


def test_compas_and_jax_fdm_read_what_tensejax_writes(tmp_path):
    """to_compas's JSON is a compas Graph (Graph.from_json) and a JAX FDM network (FDNetwork.from_json) with the
    structure's nodes, supports, loads and force densities."""
    from compas.datastructures import Graph
    from jax_fdm.datastructures import FDNetwork

    net, path = _fdm_net(tmp_path)
    s = from_compas(path)
    out = tmp_path / "out.json"
    out.write_text(json.dumps(to_compas(s)))
    g = Graph.from_json(str(out))
    assert g.number_of_nodes() == len(s.node_names) and g.number_of_edges() == len(s.members)
    back = FDNetwork.from_json(str(out))
    np.testing.assert_allclose(sorted(back.edges_forcedensities()), sorted(net.edges_forcedensities()), atol=1e-15)
    assert sorted(back.nodes_supports()) == sorted(net.nodes_supports())
    np.testing.assert_allclose(back.nodes_loads(), net.nodes_loads(), atol=1e-15)


def test_convert_command(tmp_path, capsys):
    """json -> matrices (1-based) -> compas -> json is the identity; what a format cannot hold exits 2 in one
    line (inputs in matrices, two members on one pair of nodes in a network)."""
    source = str(example_path("kenner4"))
    for k, (src, to, flags) in enumerate(
        [("json", "matrices", ["--one-based"]), ("matrices", "compas", ["--one-based"]), ("compas", "json", [])]
    ):
        assert run(["convert", source, "--from", src, "--to", to, *flags]) == 0
        source = str(tmp_path / f"step{k}.json")
        (tmp_path / f"step{k}.json").write_text(capsys.readouterr().out)
    assert load(source).to_dict() == load("kenner4").to_dict()

    assert run(["convert", str(example_path("pups3")), "--to", "matrices"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot hold inputs" in err[0]
    d = load("kenner3").to_dict()
    d["members"].append({**d["members"][0], "name": "twin"})
    twin = tmp_path / "twin.json"
    twin.write_text(json.dumps(d))
    assert run(["convert", str(twin), "--to", "compas"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'bar1' and 'twin' both join" in err[0]
