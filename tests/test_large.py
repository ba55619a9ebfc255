"""Large structures on the sparse solver (``tensegrity.prepare(s, solver="sparse")``, automatic above
``large.SPARSE_ABOVE`` unknowns): the same results as the dense engine where both run (equilibria, forces,
multipliers, statuses, stability and its smallest eigenvalue, compliance, modes, derivatives), and at scale
against independent truth: a rest-length-0 net against its exact linear solution (SciPy's sparse solve of the
graph Laplacian), the tower's twist against the Kenner prism's closed form, slack cables against Hooke's law and
the nodes' balance, and a fold where the reduced Hessian's smallest eigenvalue vanishes."""

import json

import jax
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tensejax import Status, analyses, structure, tensegrity
from tensejax.analyses import large
from tensejax.cli import run

import helpers


def _loads(s, rows):
    f = np.zeros((len(s.node_names), 3))
    for name, v in rows.items():
        f[s.node(name)] = v
    return f


CASES = {
    # a tower drawn away from its twist, loaded at the top: relaxation and continuation both work
    "tower": (structure.tower(3, 3, twist=120.0), {"R3_0": [0.01, 0.0, -0.02], "R3_2": [0.0, 0.01, 0.0]}),
    # elastic (tension-only) cables, one of them slack under the load
    "dome": (structure.dome(6, 2), {"B1_0": [0.2, 0.0, 0.0]}),
    "kenner4": (structure.load("kenner4"), {"T1": [0.0, 0.02, -0.05]}),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_sparse_equals_dense(name):
    """Both solvers from the same drawing: equal reference, equilibria, member forces, multipliers, stability and
    smallest eigenvalue of the reduced Hessian (1e-9), compliance (1e-10 relative), over a batch whose points end
    converged, failed (both fail there; the sparse continuation has no Broyden start nor fold approach, so its
    reason may differ: a fold where the dense one runs out of trips) and with a NaN load (INVALID_INPUT, the others
    untouched)."""
    s, rows = CASES[name]
    dense, sparse = tensegrity.prepare(s, solver="dense"), tensegrity.prepare(s, solver="sparse")
    assert isinstance(sparse, large.Large) and not isinstance(dense, large.Large)
    assert dense.status == sparse.status == Status.CONVERGED
    np.testing.assert_allclose(sparse.nodes_ref, dense.nodes_ref, atol=1e-10)
    f = _loads(s, rows)
    batch = np.stack([f, 3 * f, 40 * f, np.where(f != 0, np.nan, 0.0)])
    ed, es = tensegrity.solve(dense, loads=batch), tensegrity.solve(sparse, loads=batch)
    ok = np.asarray(ed.status) == Status.CONVERGED
    np.testing.assert_array_equal(np.asarray(es.status) == Status.CONVERGED, ok)
    assert int(es.status[3]) == int(ed.status[3]) == Status.INVALID_INPUT and ok[0]
    assert {int(c) for c in es.status[:3]} - {Status.CONVERGED} <= {Status.UNSTABLE, Status.FOLD}
    for field in ("nodes", "member_force", "member_length", "lam", "x"):
        np.testing.assert_allclose(np.asarray(getattr(es, field))[ok], np.asarray(getattr(ed, field))[ok], atol=1e-10)
    np.testing.assert_array_equal(es.stable[ok], ed.stable[ok])
    np.testing.assert_allclose(es.min_reduced_hessian_eig[ok], ed.min_reduced_hessian_eig[ok], rtol=1e-9)
    np.testing.assert_array_equal(es.load_factor[ok], 1.0)
    node = next(iter(rows))
    cd, cs = tensegrity.compliance(dense, node, loads=f), tensegrity.compliance(sparse, node, loads=f)
    np.testing.assert_allclose(cs.full, cd.full, rtol=1e-10, atol=1e-10 * np.max(np.abs(cd.full)))


def test_free_structure_sparse_equals_dense():
    """A free-standing prism (six rigid motions held by the gauge) under a self-balanced squeeze: the top nodes
    pushed down, the bottom ones up."""
    from test_free_structures import free_prism

    s = free_prism()
    dense, sparse = tensegrity.prepare(s, solver="dense"), tensegrity.prepare(s, solver="sparse")
    f = np.zeros((len(s.node_names), 3))
    f[:, 2] = [0.05 if n.startswith("B") else -0.05 for n in s.node_names]
    ed, es = tensegrity.solve(dense, loads=f), tensegrity.solve(sparse, loads=f)
    assert int(es.status) == int(ed.status) == Status.CONVERGED
    np.testing.assert_allclose(es.nodes, ed.nodes, atol=1e-10)
    np.testing.assert_allclose(es.member_force, ed.member_force, atol=1e-10)
    np.testing.assert_allclose(es.min_reduced_hessian_eig, ed.min_reduced_hessian_eig, rtol=1e-9)
    np.testing.assert_allclose(tensegrity.reactions(sparse, es, loads=f), 0.0, atol=1e-9)


def test_derivatives_and_modes_equal_dense():
    """The implicit derivative of the nodes along a load and a spring stiffness (one sparse solve each) equals
    jax.jacfwd through the dense solve (1e-10); the five lowest natural frequencies equal the dense modes'."""
    s, rows = CASES["tower"]
    dense, sparse = tensegrity.prepare(s, solver="dense"), tensegrity.prepare(s, solver="sparse")
    f = _loads(s, rows)
    e = tensegrity.solve(sparse, loads=f)
    df = np.zeros_like(f)
    df[-1, 2] = 1.0
    dk = np.zeros(len(dense.params.stiffness))
    dk[2] = 1.0
    p = dense.params
    zero = jax.tree.map(np.zeros_like, p)
    for dparams, dloads in ((None, df), (zero._replace(stiffness=dk), None)):
        _, _, dx = large.derivative(sparse, e, p, f, dparams=dparams, dloads=dloads)

        def nodes(h, dparams=dparams, dloads=dloads):
            moved = p if dparams is None else jax.tree.map(lambda a, b: a + h * b, p, dparams)
            return tensegrity.solve(dense, loads=f + h * (0 if dloads is None else dloads), params=moved).nodes

        np.testing.assert_allclose(dx, jax.jacfwd(nodes)(0.0), atol=1e-10)
    with pytest.raises(ValueError, match="runs on the host"):
        jax.jacfwd(lambda h: tensegrity.solve(sparse, loads=f + h * df).nodes)(0.0)
    rods = {m.name: 0.1 for m in s.members}
    md = analyses.modes(dense, loads=f, rod_masses=rods, count=5)
    ms = analyses.modes(sparse, loads=f, rod_masses=rods, count=5)
    np.testing.assert_allclose(ms.omega, md.omega, rtol=1e-9)
    assert int(ms.status) == Status.CONVERGED


def test_net_with_rest_length_zero_is_its_exact_linear_solution():
    """A 30 x 30 net (1,624 springs, automatically on the sparse solver): with rest length 0 the equilibrium solves
    L x = f on the free nodes (L the graph Laplacian weighted by the stiffnesses, the boundary moved to the right),
    which SciPy's sparse solver gives independently; to 1e-9 relative, stable, every spring in tension."""
    s = structure.net(30, 30, stiffness=2.0, load=(0.01, 0.0, -0.1))
    t = tensegrity.prepare(s)
    assert isinstance(t, large.Large)
    e = tensegrity.solve(t)
    assert int(e.status) == Status.CONVERGED and bool(e.stable)
    n = len(s.node_names)
    i, j = np.array([m.i for m in s.members]), np.array([m.j for m in s.members])
    k = np.array([m.stiffness for m in s.members])
    L = sp.coo_matrix((np.concatenate([k, k, -k, -k]), (np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i]))),
                      shape=(n, n)).tocsr()  # fmt: skip
    free = np.array([kind != "fixed" for kind, _ in s.supports])
    x = s.positions.copy()
    rhs = s.loads[free] - L[free][:, ~free] @ s.positions[~free]
    x[free] = spla.spsolve(L[free][:, free].tocsc(), rhs)
    np.testing.assert_allclose(e.nodes, x, rtol=0, atol=1e-9 * np.max(np.abs(x)))
    assert np.all(np.asarray(e.member_force) > 0)


@pytest.mark.parametrize("bars", [3, 4])
def test_tower_twists_as_a_kenner_prism(bars):
    """A 12-stage tower drawn with 120 degrees between its rings relaxes to the Kenner prism's twist
    90 + 180 / bars degrees in every stage (1e-9 degrees), on the sparse solver."""
    s = structure.tower(12, bars, twist=120.0)
    t = tensegrity.prepare(s, solver="sparse")
    assert t.status == Status.CONVERGED
    x = t.nodes_ref
    angle = np.degrees(np.arctan2(x[::bars, 1], x[::bars, 0]))
    np.testing.assert_allclose(np.diff(angle) % 360.0, 90.0 + 180.0 / bars, atol=1e-9)


def test_slack_cables_at_scale():
    """An 840-member Geiger dome pushed sideways at one strut: converged and stable with three cables slack,
    each at or below its rest length with no force, every other cable in tension by Hooke's law, and every free
    node in balance (its support reaction zero; a strut may go into tension, none is compression-only)."""
    s = structure.dome(40, 5)
    t = tensegrity.prepare(s)
    assert isinstance(t, large.Large)
    loads = {"B1_0": [0.3, 0.0, 0.0]}
    e = tensegrity.solve(t, loads=loads)
    assert int(e.status) == Status.CONVERGED and bool(e.stable)
    force, length = np.asarray(e.member_force), np.asarray(e.member_length)
    cables = np.array([m.type == "cable" for m in s.members])
    rest = np.array([m.rest_length if m.type == "cable" else np.nan for m in s.members])
    k = np.array([m.stiffness if m.type == "cable" else np.nan for m in s.members])
    slack = cables & (length <= rest)
    assert slack.sum() == 3 and np.all(force[slack] == 0.0)
    np.testing.assert_allclose(force[cables & ~slack], (k * (length - rest))[cables & ~slack], rtol=1e-12)
    assert np.all(force[cables & ~slack] > 0)
    free = np.array([kind != "fixed" for kind, _ in s.supports])
    assert np.max(np.abs(np.asarray(tensegrity.reactions(t, e, loads=loads))[free])) < 1e-9


def test_fold_at_scale():
    """A 999-member tower under a load on its top ring loses stability on the way: the status says so, the load
    factor reached is where the reduced Hessian's smallest eigenvalue has fallen to nearly zero (below 1e-3 of
    the unloaded tower's), and 98 % of that load is carried (converged, stable)."""
    s = structure.tower(111, 3)
    t = tensegrity.prepare(s)
    assert isinstance(t, large.Large)
    f = np.zeros((len(s.node_names), 3))
    f[-3:, 2] = -1e-4
    e0 = tensegrity.solve(t)
    e = tensegrity.solve(t, loads=f)
    assert int(e.status) in (Status.UNSTABLE, Status.FOLD) and 0 < float(e.load_factor) < 1
    assert 0 < float(e.min_reduced_hessian_eig) < 1e-3 * float(e0.min_reduced_hessian_eig)
    below = tensegrity.solve(t, loads=0.98 * float(e.load_factor) * f)
    assert int(below.status) == Status.CONVERGED and bool(below.stable)


def test_a_second_structure_of_the_same_size_compiles_nothing():
    """The sparse solver's programs take a structure's arrays as arguments: another 20 x 20 net (other stiffness,
    loads, drawing scale) prepares, solves and has its compliance without tracing or compiling anything."""
    first = tensegrity.prepare(structure.net(20, 20))
    tensegrity.solve(first), tensegrity.compliance(first, "N10_10")

    def other():
        t = tensegrity.prepare(structure.net(20, 20, spacing=1.5, stiffness=2.0, load=(0.0, 0.05, -0.3)))
        return t, tensegrity.solve(t), tensegrity.compliance(t, "N10_10")

    (t, e, c), events = helpers.compiled_by(other)
    assert isinstance(t, large.Large) and events == []
    assert int(e.status) == Status.CONVERGED and np.all(np.isfinite(c.full))
    assert not np.allclose(e.nodes, tensegrity.solve(first).nodes)


def test_cli_solves_a_large_structure(tmp_path, capsys):
    """`tensejax solve --structure` on a 1,012-member net takes the sparse solver and prints what the Python API
    gives; analyses that the sparse solver does not have refuse in one line."""
    s = structure.net(24, 24)
    path = tmp_path / "net.json"
    path.write_text(json.dumps(s.to_dict()))
    assert run(["solve", "--structure", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    e = tensegrity.solve(tensegrity.prepare(s))
    assert d["status"] == "converged" and d["stable"]
    np.testing.assert_allclose([d["nodes"][n] for n in s.node_names], e.nodes, atol=1e-12)
    t = tensegrity.prepare(s)
    with pytest.raises(ValueError, match="not available on the sparse solver"):
        tensegrity.track(t, {"none": [1.0]})
