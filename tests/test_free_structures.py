"""Structures as tensegrity users bring them: free-standing (no supports, no output), members given by E*A and a
rest length or a prestress. Checked against independent models: SciPy's SLSQP with its own supports for the
free prism's forces, a finite-difference Hessian of the free structure for its frequencies, Kenner's twist."""

import json
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from tensejax import Status, analyses, tensegrity
from tensejax.cli import run
from tensejax.structure import Builder, from_dict

K, REST, BAR = 1.0, 0.5, 2.1753


def free_prism(masses: bool = False):
    """The issue's free 3-prism: top, bottom and vertical springs k = 1, rest length 0.5, bars 2.1753, drawn at
    120 degrees of twist, no supports, no output."""
    b = Builder("free prism")
    for i in range(3):
        a = 2 * math.pi * i / 3
        b.node(f"B{i}", [math.cos(a), math.sin(a), 0.0], mass=1.0 if masses else None)
        b.node(
            f"T{i}", [math.cos(a + 2 * math.pi / 3), math.sin(a + 2 * math.pi / 3), 1.3], mass=1.0 if masses else None
        )
    for i in range(3):
        j = (i + 1) % 3
        b.bar(f"B{i}", f"T{i}", length=BAR, name=f"bar{i}")
        b.spring(f"T{i}", f"T{j}", stiffness=K, rest_length=REST, name=f"top{i}")
        b.spring(f"B{i}", f"B{j}", stiffness=K, rest_length=REST, name=f"bottom{i}")
        b.spring(f"B{j}", f"T{i}", stiffness=K, rest_length=REST, name=f"vertical{i}")
    return b.gravity([0, 0, 0]).build()


def _energy_and_bars(s):
    springs = [m for m in s.members if m.type == "spring"]
    bars = [m for m in s.members if m.type == "bar"]

    def energy(x):
        x = x.reshape(-1, 3)
        return sum(0.5 * m.stiffness * (np.linalg.norm(x[m.j] - x[m.i]) - m.rest_length) ** 2 for m in springs)

    def phi(x):
        x = x.reshape(-1, 3)
        return np.array([np.sum((x[m.j] - x[m.i]) ** 2) - m.length**2 for m in bars])

    return energy, phi, bars


def test_free_prism_reaches_kenner_twist_with_independent_forces():
    """No supports: the gauge holds the six rigid motions; the twist is Kenner's 150 degrees with equal rings, the
    member forces those of SciPy's SLSQP with B0 fixed, B1 on a line and B2 in a plane, the reactions zero."""
    s = free_prism()
    t = tensegrity.prepare(s)
    assert t.status == Status.CONVERGED and len(t.layout.gauge) == 6
    e = tensegrity.solve(t)
    assert int(e.status) == Status.CONVERGED and bool(e.stable)
    x = np.asarray(e.nodes)
    B, T = x[0::2], x[1::2]
    axis = T.mean(0) - B.mean(0)
    axis /= np.linalg.norm(axis)

    def flat(v):
        return v - np.outer(v @ axis, axis)

    vb, vt = flat(B - B.mean(0)), flat(T - T.mean(0))
    twist = np.degrees(np.arctan2(np.cross(vb, vt) @ axis, np.sum(vb * vt, axis=1)))
    np.testing.assert_allclose(twist, 90 + 180 / 3, atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(vb, axis=1), np.linalg.norm(vt, axis=1), rtol=1e-9)

    energy, phi, bars = _energy_and_bars(s)
    # SciPy's supports: B0 fixed, B1 on the drawn line B0-B1, B2 in the drawn plane of the bottom ring (z = 0)
    x0 = s.positions.reshape(-1)
    p = s.positions
    normal = np.cross([0.0, 0.0, 1.0], p[2] - p[0])

    def held(x):
        x = x.reshape(-1, 3)
        return np.concatenate([x[0] - p[0], [(x[2] - p[0]) @ normal, x[2, 2], x[4, 2]]])

    cons = [{"type": "eq", "fun": phi}, {"type": "eq", "fun": held}]
    r = scipy.optimize.minimize(energy, x0, constraints=cons, method="SLSQP", options={"ftol": 1e-15, "maxiter": 500})
    xs = r.x.reshape(-1, 3)
    lengths = np.array([np.linalg.norm(xs[m.j] - xs[m.i]) for m in s.members])
    spring = np.array([m.type == "spring" for m in s.members])
    force = np.where(spring, K * (lengths - REST), 0.0)
    # the bars' forces from node equilibrium at SciPy's solution (least squares over the 18 balances)
    A = np.zeros((18, len(bars)))
    rhs = np.zeros(18)
    for k, m in enumerate(s.members):
        u = (xs[m.j] - xs[m.i]) / lengths[k]
        if spring[k]:
            rhs[3 * m.i : 3 * m.i + 3] -= force[k] * u
            rhs[3 * m.j : 3 * m.j + 3] += force[k] * u
    for c, m in enumerate(bars):
        u = (xs[m.j] - xs[m.i]) / np.linalg.norm(xs[m.j] - xs[m.i])
        A[3 * m.i : 3 * m.i + 3, c] += u
        A[3 * m.j : 3 * m.j + 3, c] -= u
    force[~spring] = np.linalg.lstsq(A, rhs, rcond=None)[0]
    np.testing.assert_allclose(np.asarray(e.member_force), force, atol=1e-6)
    assert np.all(force[~spring] < 0) and np.all(force[spring] > 0)
    np.testing.assert_allclose(np.asarray(tensegrity.reactions(t, e)), 0.0, atol=1e-10)


def test_free_prism_modes_six_rigid_and_the_free_structure_frequencies():
    """Unit node masses: six zero frequencies reported rigid, then the elastic ones, equal to the eigenvalues of a
    finite-difference Hessian of the Lagrangian on the tangent space of the bars of the free structure (its six
    zero eigenvalues are the rigid motions)."""
    t = tensegrity.prepare(free_prism(masses=True))
    m = analyses.modes(t)
    assert int(m.status) == Status.CONVERGED
    rigid = np.asarray(m.rigid)
    assert rigid.tolist() == [True] * 6 + [False] * 9
    np.testing.assert_allclose(np.asarray(m.omega)[:6], 0.0, atol=1e-12)
    s, e = t.structure, m.equilibrium
    energy, phi, bars = _energy_and_bars(s)
    force = np.asarray(e.member_force)
    lam = np.array([force[s.member(b.name)] / (2 * b.length) for b in bars])
    x0 = np.asarray(e.nodes).reshape(-1)
    lagrangian = lambda x: energy(x) + lam @ phi(x)  # noqa: E731
    h, n = 1e-4, 18
    eye = np.eye(n) * h
    H = np.array([[(lagrangian(x0 + eye[a] + eye[b]) - lagrangian(x0 + eye[a] - eye[b])
                    - lagrangian(x0 - eye[a] + eye[b]) + lagrangian(x0 - eye[a] - eye[b])) / (4 * h * h)
                   for b in range(n)] for a in range(n)])  # fmt: skip
    A = np.array([(phi(x0 + eye[a] / h * 1e-6) - phi(x0 - eye[a] / h * 1e-6)) / 2e-6 for a in range(n)]).T
    Z = scipy.linalg.null_space(A)
    w2 = scipy.linalg.eigh(Z.T @ H @ Z, Z.T @ Z, eigvals_only=True)
    np.testing.assert_allclose(w2[:6], 0.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(m.omega2)[6:], w2[6:], rtol=1e-6)


def test_free_structure_unbalanced_loads_refused_and_moments_flagged(tmp_path, capsys):
    """A resultant on a free structure is refused before any solve (CLI: exit 2, one line naming it); a couple (two
    opposite forces off one line) has no resultant but a moment the gauge must carry: UNBALANCED; a pair pulling
    along the line of its nodes is balanced: CONVERGED with zero reactions."""
    s = free_prism()
    t = tensegrity.prepare(s)
    with pytest.raises(ValueError, match=r"not self-balanced: their resultant \[0\.0, 0\.0, -1\.0\]"):
        tensegrity.solve(t, loads={"T0": [0, 0, -1.0]})
    d = s.to_dict()
    d["loads"] = {"T1": [0.0, 0.0, -1.0]}
    path = tmp_path / "unbalanced.json"
    path.write_text(json.dumps(d))
    assert run(["solve", "--structure", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not self-balanced" in err[0] and "Traceback" not in err[0]

    e = tensegrity.solve(t)
    x = np.asarray(e.nodes)
    along = 0.05 * (x[1] - x[0]) / np.linalg.norm(x[1] - x[0])  # B0 and T0: the ends of bar0, pulled apart
    pair = tensegrity.solve(t, loads={"B0": -along, "T0": along})
    assert int(pair.status) == Status.CONVERGED
    np.testing.assert_allclose(np.asarray(tensegrity.reactions(t, pair, loads={"B0": -along, "T0": along})), 0.0,
                               atol=1e-9)  # fmt: skip
    with pytest.raises(ValueError, match="may translate rigidly .* no allowable set of forces"):
        analyses.allowable_forces(t, "T0")
    couple = np.array([0.0, 0.0, 0.05])
    twisted = tensegrity.solve(t, loads={"B0": couple, "B1": -couple})
    assert int(twisted.status) == Status.UNBALANCED


def test_no_output_solves_and_inverse_says_why(tmp_path, capsys):
    """Without an output: solve and selfstress run (CLI output null); the inverse problem refuses in one line."""
    path = tmp_path / "prism.json"
    path.write_text(json.dumps(free_prism().to_dict()))
    assert run(["solve", "--structure", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["output"] is None and d["status"] == "converged"
    assert np.allclose([r for r in d["reactions"].values()], 0.0, atol=1e-10)
    assert run(["selfstress", "--structure", str(path), "--json"]) == 0
    capsys.readouterr()
    t = tensegrity.prepare(str(path))
    with pytest.raises(ValueError, match="needs an output"):
        tensegrity.inverse(t, [0.0, 0.0, 1.0])


def test_ea_members_equal_springs_and_prestress_holds_at_the_drawing():
    """A Kenner 3-prism whose springs are elastic cables given by EA and rest lengths equals the one given by
    springs k = EA / l0 (tension-only); drawn at that equilibrium with the cables given by their forces there
    (prestress) and EA, it stays there with those forces."""
    base = tensegrity.prepare("kenner3")
    ref = tensegrity.solve(base)
    d = base.structure.to_dict()
    EA, rest = 3.0, 0.4
    springs = {k: dict(m) for k, m in enumerate(d["members"]) if m["type"] == "spring"}
    as_springs, as_cables = json.loads(json.dumps(d)), json.loads(json.dumps(d))
    for k, m in springs.items():
        as_springs["members"][k] = {**m, "stiffness": EA / rest, "rest_length": rest, "tension_only": True}
        as_cables["members"][k] = {
            "name": m["name"],
            "type": "cable",
            "nodes": m["nodes"],
            "EA": EA,
            "rest_length": rest,
        }
    a = tensegrity.solve(tensegrity.prepare(from_dict(as_springs)))
    b = tensegrity.solve(tensegrity.prepare(from_dict(as_cables)))
    assert int(a.status) == int(b.status) == Status.CONVERGED
    np.testing.assert_allclose(np.asarray(b.nodes), np.asarray(a.nodes), atol=1e-12)
    np.testing.assert_allclose(np.asarray(b.member_force), np.asarray(a.member_force), atol=1e-12)
    assert not np.allclose(np.asarray(a.nodes), np.asarray(ref.nodes), atol=1e-3)  # the numbers mattered

    drawn = json.loads(json.dumps(d))
    forces = np.asarray(ref.member_force)
    drawn["nodes"] = {n: p.tolist() for n, p in zip(base.structure.node_names, np.asarray(ref.nodes), strict=True)}
    for k, m in springs.items():
        drawn["members"][k] = {"name": m["name"], "type": "cable", "nodes": m["nodes"], "EA": 50.0,
                               "prestress": float(forces[k])}  # fmt: skip
    for m in drawn["members"]:
        m.pop("length", None)  # rigid bars at their (new) drawn length
    c = tensegrity.solve(tensegrity.prepare(from_dict(drawn)))
    assert int(c.status) == Status.CONVERGED
    np.testing.assert_allclose(np.asarray(c.nodes), np.asarray(ref.nodes), atol=1e-9)
    np.testing.assert_allclose(np.asarray(c.member_force), forces, atol=1e-9)


def test_a_loose_assembly_is_not_stable():
    """Bars too short for the cables' rest lengths: relaxation stops where every cable reaches its rest length
    (zero force, no stiffness against shortening): not a stable equilibrium, so prepare reports it and solve
    refuses; with longer bars the same cables are prestressed and the prism stable."""

    def prism(bar):
        b = Builder("loose" if bar < 2.2 else "taut")
        for i in range(3):
            a = 2 * math.pi * i / 3
            b.node(f"B{i}", [math.cos(a), math.sin(a), 0.0])
            b.node(f"T{i}", [math.cos(a + 2 * math.pi / 3), math.sin(a + 2 * math.pi / 3), 1.3])
        for i in range(3):
            j = (i + 1) % 3
            b.bar(f"B{i}", f"T{i}", length=bar, name=f"bar{i}")
            for ring in "BT":
                b.cable(f"{ring}{i}", f"{ring}{j}", EA=20.0, prestress=0.5, name=f"{ring.lower()}ring{i}")
            b.cable(f"B{j}", f"T{i}", EA=20.0, prestress=0.5, name=f"vertical{i}")
        return b.gravity([0, 0, 0]).build()

    loose = tensegrity.prepare(prism(2.1753))
    assert loose.status != Status.CONVERGED
    with pytest.raises(ValueError, match="no stable equilibrium found from the drawing"):
        tensegrity.solve(loose)
    taut = tensegrity.solve(tensegrity.prepare(prism(2.6)))
    assert int(taut.status) == Status.CONVERGED
    cables = np.array([m.type == "cable" for m in prism(2.6).members])
    assert np.all(np.asarray(taut.member_force)[cables] > 1e-3)


def test_free_prism_gradients_and_compliance():
    """jax.grad of a free structure's member forces w.r.t. its rest lengths and stiffnesses equals central
    differences of fresh solves; its compliance (the gauge taking the resultant) gives the relative displacement of
    two nodes under a balanced pair of forces on them as fresh solves under that pair do."""
    import jax
    import jax.numpy as jnp

    import helpers

    t = tensegrity.prepare(free_prism())
    p0 = t.params
    weights = jnp.arange(1.0, 13.0)

    def objective(p):
        e = tensegrity.solve(t, params=p)
        return jnp.sum(weights * e.member_force)

    g = jax.grad(objective)(p0)

    def values(batch, field):
        params = p0._replace(**{field: jnp.asarray(batch)})
        e = tensegrity.solve(t, np.zeros((len(batch), 0)), params=params)
        assert np.all(np.asarray(e.status) == Status.CONVERGED)
        return np.asarray(e.member_force) @ np.asarray(weights)

    for field in ("rest_length", "stiffness"):
        fd = helpers.central_differences(lambda b, f=field: values(b, f), np.asarray(getattr(p0, field)), 1e-5)
        np.testing.assert_allclose(np.asarray(getattr(g, field)), fd, rtol=1e-6, atol=1e-8)

    e = tensegrity.solve(t)
    x = np.asarray(e.nodes)
    d = (x[3] - x[1]) / np.linalg.norm(x[3] - x[1])  # along the spring top0, T0 -> T1
    C = np.asarray(tensegrity.compliance(t, ["T0", "T1"]).full)
    pair = np.concatenate([-d, d])  # pulling T0 and T1 apart
    predicted = (C @ pair)[3:] - (C @ pair)[:3]
    h = 1e-5
    moved = [np.asarray(tensegrity.solve(t, loads={"T0": -s * h * d, "T1": s * h * d}).nodes) for s in (1, -1)]
    fd = ((moved[0][3] - moved[0][1]) - (moved[1][3] - moved[1][1])) / (2 * h)
    np.testing.assert_allclose(predicted, fd, atol=1e-7)
    assert predicted @ d > 1e-3  # the spring's ends move apart


def test_a_second_free_structure_of_a_bucket_compiles_nothing():
    """The gauge is data: another free prism of the same bucket (other rest and bar lengths) prepares, solves, and
    has its modes and compliance without tracing or compiling a program."""
    import helpers

    def run(rest, bar):
        d = free_prism(masses=True).to_dict()
        for m in d["members"]:
            m.update({"rest_length": rest} if m["type"] == "spring" else {"length": bar})
        t = tensegrity.prepare(from_dict(d))
        return t, tensegrity.solve(t), analyses.modes(t), tensegrity.compliance(t, ["T0"])

    first = run(REST, BAR)
    (t, e, m, c), events = helpers.compiled_by(lambda: run(0.45, 2.2))
    assert t.bucket == first[0].bucket and events == []
    assert int(e.status) == int(m.status) == Status.CONVERGED and np.all(np.isfinite(np.asarray(c.full)))
    assert not np.allclose(np.asarray(e.nodes), np.asarray(first[1].nodes))
