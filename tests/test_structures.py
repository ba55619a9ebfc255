"""Structures from a description (tensejax.structure, tensejax.tensegrity) against independent truth:
the 3-PUPS hand model (its own coordinates, closed forms and solver), closed forms of small
structures, central differences, and the validation of every bad description.

Compile time dominates: each structure is compiled once per program shape, so the checks share a few
batched calls."""

import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tensejax as tj
from tensejax import analyses, stiffness, tensegrity
from tensejax.cli import run
from tensejax.models.nodal import StructureParams
from tensejax.structure import Builder, from_dict

import helpers

EXAMPLES = pathlib.Path(tj.__file__).parent / "structures" / "examples"
CONVERGED = tj.Status.CONVERGED
N = 1024
G = 9.81
SQRT3 = 3.0**0.5


@pytest.fixture(scope="module")
def pups3():
    t = tensegrity.prepare(EXAMPLES / "pups3.json")
    assert t.status == CONVERGED and t.residual <= 1e-10
    return t


def test_prepare_reuses_an_equal_description(pups3):
    """An equal description (a path, a name, a dict) is the same prepared structure, with its compiled
    programs; a changed input or other options is prepared anew, at its own reference."""
    assert tensegrity.prepare("pups3") is pups3
    d = json.loads((EXAMPLES / "pups3.json").read_text())
    assert tensegrity.prepare(d) is pups3
    d["inputs"]["rho1"] = 2.1
    other = tensegrity.prepare(d)
    assert other is not pups3 and other.status == CONVERGED
    np.testing.assert_allclose(np.asarray(other.inputs), [2.1, 2.0, 2.0])
    assert not np.allclose(np.asarray(other.z_ref), np.asarray(pups3.z_ref))
    assert tensegrity.prepare("pups3", options=tj.Options(tol=1e-11)) is not pups3


def pups3_params(t, K, m):
    """The description's parameters for spring stiffness K (base springs sqrt(3)/3 K) and a mass m at
    every A_i and C_i (the statics of the sleeves and cores, DESIGN.md)."""
    ratio = np.array(
        [SQRT3 / 3.0 if mb.name.startswith("base") else 1.0 for mb in t.structure.members if mb.type == "spring"]
    )
    heavy = np.array([n[0] in "AC" for n in t.structure.node_names], dtype=float)
    return t.params._replace(stiffness=K * jnp.asarray(ratio), mass=m * jnp.asarray(heavy))


def random_loaded(rng, n):
    """Random poses (Fig. 6 region), gravity m g = 0.02 K and random tripod forces |f_T| <= 0.1 K."""
    x = np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n), rng.uniform(1.7, 2.3, n)])
    rho = np.asarray(jax.vmap(tj.closed.inverse, (0, None))(jnp.asarray(x), 0.5**0.5))
    f = rng.normal(size=(n, 3))
    f *= rng.uniform(0, 0.1, (n, 1)) / np.linalg.norm(f, axis=1, keepdims=True)
    return rho, f


def test_pups3_description_matches_hand_model(pups3):
    """>= 1000 random inputs under gravity (m g = 0.02 K) and tripod loads: x, cable tensions, actuator
    forces (minus the leg forces), compliance at C1..C3 and the sign of the smallest reduced-Hessian
    eigenvalue agree with the hand model (other coordinates, closed-form warm start) to 1e-9."""
    rng = np.random.default_rng(1)
    rho, f = random_loaded(rng, N)
    m = 0.02 / G
    hand = stiffness.compliance(rho, tj.Params(m=m), tripod=f)
    loads = np.zeros((N,) + pups3.loads.shape)
    loads[:, pups3.structure.node("T")] = f
    ours = tensegrity.compliance(pups3, ["C1", "C2", "C3"], rho, params=pups3_params(pups3, 1.0, m), loads=loads)
    e, h = ours.equilibrium, hand.equilibrium
    both = (np.asarray(e.status) == CONVERGED) & (np.asarray(h.status) == CONVERGED)
    assert both.mean() > 0.9
    assert np.mean(np.asarray(e.status) == np.asarray(h.status)) > 0.99
    names = [mb.name for mb in pups3.structure.members]
    legs = [names.index(f"leg{i}") for i in (1, 2, 3)]
    cables = [names.index(f"cable{i}") for i in (1, 2, 3)]
    np.testing.assert_allclose(np.asarray(e.output)[both], np.asarray(h.x)[both], atol=1e-9)
    np.testing.assert_allclose(
        np.asarray(e.member_force)[both][:, cables], np.asarray(h.cable_tension)[both], atol=1e-9
    )
    np.testing.assert_allclose(
        -np.asarray(e.member_force)[both][:, legs], np.asarray(h.actuator_force)[both], atol=1e-9
    )
    np.testing.assert_allclose(np.asarray(ours.blocks)[both], np.asarray(hand.blocks)[both], atol=1e-9)
    sign = np.sign(np.asarray(e.min_reduced_hessian_eig)) == np.sign(np.asarray(h.min_reduced_hessian_eig))
    assert sign[both].all()
    np.testing.assert_array_equal(np.asarray(e.stable), np.asarray(h.stable))


def test_anchored_starts_reach_the_straight_paths_equilibria(pups3):
    """Starting each point from the anchor of its inputs (the default) gives the equilibria of the straight
    path from the reference (``anchor_spacing=None``) under gravity and tripod loads; a point's result does
    not depend on the rest of the batch; a non-finite or unreachable input spoils no other point."""
    rng = np.random.default_rng(2)
    n = 256  # one chunk: a lane that folds sets its time
    rho, f = random_loaded(rng, n)
    rho = np.concatenate([[[np.nan, 2.0, 2.0], [6.0, 1.0, 1.0]], rho[2:]])  # invalid, outside the workspace
    loads = np.zeros((n,) + pups3.loads.shape)
    loads[:, pups3.structure.node("T")] = f
    params = pups3_params(pups3, 1.0, 0.02 / G)
    u0 = np.asarray(tensegrity.starts(pups3, jnp.asarray(rho), tj.Options())[0])
    assert np.all(u0[0] == np.asarray(pups3.inputs)) and len(np.unique(u0, axis=0)) > 10
    ours = tensegrity.solve(pups3, rho, params=params, loads=loads)
    straight = tensegrity.solve(pups3, rho, params=params, loads=loads, anchor_spacing=None)
    status = np.asarray(ours.status)
    np.testing.assert_array_equal(status, np.asarray(straight.status))
    assert status[0] == tj.Status.INVALID_INPUT and status[1] != CONVERGED
    ok = status == CONVERGED
    assert ok.mean() > 0.9
    for a, b in ((ours.output, straight.output), (ours.member_force, straight.member_force)):
        np.testing.assert_allclose(np.asarray(a)[ok], np.asarray(b)[ok], atol=1e-9)
    # the same five points among other ones (in a batch of the same size, so the same chunk program)
    others = np.roll(np.arange(n), 100)
    among = np.concatenate([np.arange(2, 7), others[5:]])
    mixed = tensegrity.solve(pups3, rho[among], params=params, loads=loads[among])
    np.testing.assert_allclose(np.asarray(mixed.output)[:5], np.asarray(ours.output)[2:7], rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="anchor spacing"):
        tensegrity.solve(pups3, rho[2:4], anchor_spacing=-1.0)


def test_pups3_gradients_match_hand_model(pups3):
    """d x / d (rho, K) through the description's solve (implicit differentiation, nodal coordinates) equals
    the fourth-order central differences of the hand model's solves (its own coordinates and solver) under
    gravity, every perturbed point in one batch."""
    rho = jnp.array([[2.0, 2.1, 1.9], [2.3, 1.8, 2.0], [1.9, 1.9, 2.4]])
    m = 0.02 / G

    def ours(rho, K):
        return tensegrity.solve(pups3, rho, params=pups3_params(pups3, K, m)).output

    def hand(u):  # u (k, 4): the three actuator lengths and K of each perturbed copy -> x (k, 3, 3)
        r = np.asarray(rho)[None] + u[:, None, :3] - [2.0, 2.0, 2.0]
        e = tj.solve(r.reshape(-1, 3), tj.Params(K=np.repeat(u[:, 3], 3), m=m))
        assert np.all(np.asarray(e.status) == CONVERGED)
        return np.asarray(e.x).reshape(len(u), 3, 3)

    # the points are independent: the jacobian of the sum over points stacks the per-point jacobians
    j_ours = tj.jit(jax.jacfwd(lambda r, K: ours(r, K).sum(0), argnums=(0, 1)))(rho, 1.0)
    # each point moved by the same du = (d rho1, d rho2, d rho3, dK): d x_p / d rho_j and d x_p / d K
    fd = helpers.central_differences_4(hand, [2.0, 2.0, 2.0, 1.0], 1e-3)  # (3 points, 3, 4)
    np.testing.assert_allclose(np.asarray(j_ours[0]), np.moveaxis(fd[..., :3], 0, 1), atol=1e-9)
    np.testing.assert_allclose(np.asarray(j_ours[1]), fd[..., 3].sum(0), atol=1e-9)


def test_pups3_inverse_matches_closed_form(pups3):
    """Inverse statics by output-path continuation: unloaded, the inputs are Eqs. 26-28's."""
    x = jnp.array([[0.1, -0.2, 2.1], [-0.3, 0.2, 1.8], [0.0, 0.0, 2.0]])
    e = tensegrity.inverse(pups3, x)
    assert np.all(np.asarray(e.status) == CONVERGED)
    closed = jax.vmap(tj.closed.inverse, (0, None))(x, 0.5**0.5)
    np.testing.assert_allclose(np.asarray(e.inputs), np.asarray(closed), atol=1e-9)
    np.testing.assert_allclose(np.asarray(e.output), np.asarray(x), atol=1e-10)


def test_perturbed_drawings_reach_the_same_equilibrium(pups3):
    """Drawings perturbed by up to 20 % of the mean member length reach the reference equilibrium;
    a drawing far from any equilibrium gets a status (not a wrong answer)."""
    s = pups3.structure
    rng = np.random.default_rng(2)
    scale = 0.2 * np.mean([np.linalg.norm(s.positions[mb.j] - s.positions[mb.i]) for mb in s.members])
    d = rng.normal(size=(16,) + s.positions.shape)
    d *= rng.uniform(0, scale, d.shape[:2] + (1,)) / np.linalg.norm(d, axis=-1, keepdims=True)
    e = tensegrity.from_drawings(pups3, s.positions + d)
    assert np.all(np.asarray(e.status) == CONVERGED)
    ref = np.asarray(tensegrity.from_drawings(pups3, s.positions[None]).nodes[0])
    np.testing.assert_allclose(np.asarray(e.nodes), np.broadcast_to(ref, e.nodes.shape), atol=1e-8)


def spring_column():
    """Node F on a vertical line between a fixed node O above (tension-only spring k1, rest l0) and a
    fixed node G below (spring k2, rest 0), with a mass at F."""
    return (
        Builder("column")
        .node("O", [0, 0, 0], support="fixed")
        .node("F", [0, 0, -1.5], support={"line": [0, 0, 1]}, mass=0.1)
        .node("G", [0, 0, -3], support="fixed")
        .spring("O", "F", stiffness=2.0, rest_length=1.0, tension_only=True, name="top")
        .spring("F", "G", stiffness=1.0, rest_length=0.0, name="bottom")
        .output("F")
        .build()
    )


def test_tension_only_spring_closed_form():
    """Taut: k1 (-z - 1) = k2 (z + 3) + m g; pushed up past the rest length the top spring goes slack
    and carries nothing: k2 (z + 3) + m g = F_up. Newton crosses the kink by continuation."""
    t = tensegrity.prepare(spring_column())
    k1, k2, mg = 2.0, 1.0, 0.1 * G
    lift = np.zeros((2, 3, 3))
    lift[1, 1, 2] = 3.0
    e = tensegrity.solve(t, loads=lift)
    assert np.all(np.asarray(e.status) == CONVERGED)
    z = np.asarray(e.output)[:, 2]
    np.testing.assert_allclose(z[0], -(k1 + 3 * k2 + mg) / (k1 + k2), atol=1e-10)
    np.testing.assert_allclose(z[1], (3.0 - mg) / k2 - 3.0, atol=1e-10)
    assert z[1] > -1.0 and np.asarray(e.member_force)[1, 0] == 0.0


def two_bar():
    """A bar of input length 'a' from a fixed node to C (in the plane y = 0), a spring from C to
    another fixed node, a mass and a load at C."""
    return (
        Builder("two-bar")
        .node("A", [0, 0, 0], support="fixed")
        .node("B", [2, 0, 0], support="fixed")
        .node("C", [1, 0, 1], support={"plane": [0, 1, 0]}, mass=0.1, load=[0.3, 0.0, -0.2])
        .bar("A", "C", length="a", name="bar")
        .spring("B", "C", stiffness=1.5, rest_length=0.5, name="spring")
        .input("a", 1.4)
        .output("C")
        .build()
    )


def two_bar_curvature(c, a, h=1e-4):
    """E''(theta) of the two-bar truss's energy along the circle of radius a about A on which the bar
    keeps C (numpy, central differences), at C's position c."""
    theta0 = np.arctan2(c[2], c[0])

    def energy(theta):
        x = a * np.array([np.cos(theta), 0.0, np.sin(theta)])
        return 0.5 * 1.5 * (np.linalg.norm(x - [2, 0, 0]) - 0.5) ** 2 + 0.1 * G * x[2] - np.dot([0.3, 0, -0.2], x)

    return (energy(theta0 + h) - 2 * energy(theta0) + energy(theta0 - h)) / h**2


def test_gradients_of_every_numeric_field_match_central_differences():
    """jacfwd of the output and member forces w.r.t. stiffness, rest length, bar length (an input),
    mass, gravity and the node loads equals central differences of fresh solves."""
    t = tensegrity.prepare(two_bar())
    assert t.status == CONVERGED
    p0, f0 = t.params, t.loads
    flat0 = jnp.concatenate([t.inputs, p0.stiffness, p0.rest_length, p0.mass, p0.gravity, f0[2]])

    def unpack(v):
        p = StructureParams(v[1:2], v[2:3], p0.length, p0.mass.at[2].set(v[3]), v[4:7])
        return v[0:1], p, f0.at[2].set(v[7:10])

    def response(v):
        u, p, f = unpack(v)
        e = tensegrity.solve(t, u[None], params=jax.tree.map(lambda a: a[None], p), loads=f[None])
        return jnp.concatenate([e.output[0], e.member_force[0]])

    jac = np.asarray(jax.jacfwd(response)(flat0))

    def values(vs):
        batch = [unpack(v) for v in vs]
        u = jnp.stack([b[0] for b in batch])
        p = jax.tree.map(lambda *a: jnp.stack(a), *[b[1] for b in batch])
        f = jnp.stack([b[2] for b in batch])
        e = tensegrity.solve(t, u, params=p, loads=f)
        assert np.all(np.asarray(e.status) == CONVERGED)
        return np.concatenate([np.asarray(e.output), np.asarray(e.member_force)], axis=1)

    fd = helpers.central_differences(values, flat0, 1e-5)
    np.testing.assert_allclose(jac, fd, atol=1e-7)
    assert np.all(np.abs(jac[:, [7, 9]]).sum(0) > 0) and np.all(jac[:, 8] == 0)  # y is held by the plane


BAD = {
    "unknown node": ({"members": [{"type": "bar", "nodes": ["A", "Z"]}]}, "'Z'"),
    "duplicate member": ({"members": [{"name": "m", "type": "bar", "nodes": ["A", "B"]}] * 2}, "'m'"),
    "self-joined member": ({"members": [{"name": "m", "type": "bar", "nodes": ["A", "A"]}]}, "'m'"),
    "zero length": ({"members": [{"name": "m", "type": "cable", "nodes": ["A", "B"], "length": 0}]}, "'m'"),
    "negative stiffness": ({"members": [{"name": "s", "type": "spring", "nodes": ["A", "B"], "stiffness": -1}]}, "'s'"),
    "negative mass": ({"masses": {"B": -0.1}}, "masses.B"),
    "negative rest length": (
        {"members": [{"name": "s", "type": "spring", "nodes": ["A", "B"], "stiffness": 1, "rest_length": -1}]},
        "'s'",
    ),
    "non-finite number": ({"nodes": {"A": [0, 0, 0], "B": [1, 0, float("nan")]}}, "nodes.B"),
    "unknown member type": ({"members": [{"name": "m", "type": "rope", "nodes": ["A", "B"]}]}, "'m'"),
    "unknown support": ({"supports": {"A": "welded"}}, "supports.A"),
    "zero support direction": ({"supports": {"A": {"line": [0, 0, 0]}}}, "supports.A"),
    "input not given": ({"members": [{"name": "m", "type": "bar", "nodes": ["A", "B"], "length": "r"}]}, "'r'"),
    "output not a list": ({"output": "A"}, "'output'"),
    "elastic bar with a length": (
        {"members": [{"name": "m", "type": "bar", "nodes": ["A", "B"], "EA": 10, "length": 1}]},
        "'m'",
    ),
    "rest length of a rigid bar": (
        {"members": [{"name": "m", "type": "bar", "nodes": ["A", "B"], "rest_length": 1}]},
        "'m'",
    ),
    "rest length and prestress": (
        {"members": [{"name": "m", "type": "cable", "nodes": ["A", "B"], "EA": 1, "rest_length": 1, "prestress": 1}]},
        "'m'",
    ),
    "prestress beyond EA": (
        {"members": [{"name": "m", "type": "cable", "nodes": ["A", "B"], "EA": 1, "prestress": -2}]},
        "'m'",
    ),
}


def base_description():
    return {
        "name": "bad",
        "nodes": {"A": [0, 0, 0], "B": [1, 0, 0]},
        "supports": {"A": "fixed"},
        "members": [{"name": "m", "type": "bar", "nodes": ["A", "B"]}],
        "output": ["B"],
    }


@pytest.mark.parametrize("case", sorted(BAD), ids=lambda c: c.replace(" ", "-"))
def test_bad_descriptions_name_the_entry(case, tmp_path, capsys):
    """Each bad description of the issue's item 2: ValueError naming the entry; the CLI exits 2 with
    one line and no traceback."""
    change, needle = BAD[case]
    d = {**base_description(), **change}
    with pytest.raises(ValueError, match=needle.replace("[", r"\[")):
        from_dict(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d).replace("NaN", "NaN"))
    assert run(["solve", "--structure", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0]


def test_cli_solve_and_stiffness_structure_keys(tmp_path, capsys):
    """`tensejax solve --structure` and `stiffness --structure --node` print the issue's keys, the
    input reaches the bar, and the compliance is that of a node on a circle: zero across the plane and
    along the bar, a^2 / E''(theta) along the circle (the energy's curvature, numpy); bad options exit 2."""
    path = tmp_path / "two_bar.json"
    path.write_text(json.dumps(two_bar().to_dict()))
    assert run(["solve", "--structure", str(path), "--input", "a=1.5", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"status", "message", "nodes", "members", "output", "residual", "min_reduced_hessian_eig", "stable",
            "load_factor"} <= set(d)  # fmt: skip
    assert [mb["name"] for mb in d["members"]] == ["bar", "spring"]
    assert set(d["members"][0]) == {"name", "type", "length", "force"}
    assert d["members"][0]["length"] == pytest.approx(1.5, abs=1e-10)
    assert run(["stiffness", "--structure", str(path), "--node", "C", "--json"]) == 0
    k = json.loads(capsys.readouterr().out)
    assert {"axis_stiffness", "principal", "compliance"} <= set(k)
    c, x = np.asarray(k["compliance"]), np.asarray(k["x"])
    np.testing.assert_allclose(c, c.T, atol=1e-12)
    assert np.all(c[1] == 0.0)  # y is held by the plane
    radial = x / np.linalg.norm(x)  # the bar from A = 0 holds C radially: C moves along the circle only
    np.testing.assert_allclose(c @ radial, 0.0, atol=1e-12)
    tangent = np.array([-radial[2], 0.0, radial[0]])
    a = np.linalg.norm(x)  # the described bar length: stiffness ran at the described input
    np.testing.assert_allclose(tangent @ c @ tangent, a**2 / two_bar_curvature(x, a), rtol=1e-6)
    assert run(["solve", "--structure", str(path), "--input", "b=1"]) == 2
    assert run(["stiffness", "--structure", str(path), "--node", "Q"]) == 2
    assert run(["solve", "--structure", str(path), "--rho", "2", "2", "2"]) == 2


def test_tripod_forces_are_the_struts_axial_forces():
    """Sec. 3.3: the struts are joined by spherical joints, so the forces f_T puts on C1..C3 (the
    gradient of f_T . T(c)) lie along the struts and sum to f_T, also off the equilateral triangle."""
    from tensejax.models import pups3

    rng = np.random.default_rng(3)
    L = 0.5**0.5
    c = jnp.asarray(np.array([[-0.5, -0.3, 2.0], [0.5, -0.3, 2.1], [0.0, 0.55, 1.9]]) * L + rng.normal(0, 0.02, (3, 3)))
    f = jnp.array([0.3, -0.2, -0.5])
    T = pups3.tripod_apex(c, L)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(T - c), axis=1), L, rtol=1e-12)
    g = np.asarray(jax.grad(lambda c: f @ pups3.tripod_apex(c, L))(c))
    np.testing.assert_allclose(np.cross(g, np.asarray(T - c)), 0.0, atol=1e-12)
    np.testing.assert_allclose(g.sum(0), np.asarray(f), atol=1e-12)


def test_workspace_map_is_the_actuator_workspace(pups3):
    """Unloaded, the description's workspace over (rho1, rho2) at rho3 = 2 is the closed-form actuator
    workspace S1 > 0 (Eq. 25): the input path leaves it where the equilibrium ceases to exist."""
    r = np.array([1.0, 1.4, 1.8, 2.2, 2.6, 3.0])
    w = analyses.workspace_map(pups3, {"rho1": r, "rho2": r})
    rho = np.stack([*np.meshgrid(r, r, indexing="ij"), np.full((6, 6), 2.0)], axis=-1)
    s1 = np.asarray(jax.vmap(jax.vmap(tj.closed.S1, (0, None)), (0, None))(jnp.asarray(rho), 0.5**0.5))
    assert np.abs(s1).min() > 0.05  # no grid point on the boundary
    np.testing.assert_array_equal(w.inside, s1 > 0)
    assert w.inside.any() and not w.inside.all()
    x = np.asarray(w.equilibrium.output)[w.inside]
    closed = np.asarray(jax.vmap(tj.closed.direct, (0, None))(jnp.asarray(rho[w.inside]), 0.5**0.5))
    np.testing.assert_allclose(x, closed, atol=1e-9)


def test_structure_modes_against_independent_models():
    """Small vibrations of structures: the spring column's one frequency is sqrt((k1 + k2) / m); the
    two-bar truss's (C on a circle about A) is E''(theta) / (m a^2) of its energy along the circle,
    by central differences in numpy."""
    col = analyses.modes(tensegrity.prepare(spring_column()))
    assert int(col.status) == CONVERGED
    np.testing.assert_allclose(np.asarray(col.omega), [np.sqrt(3.0 / 0.1)], rtol=1e-10)
    t = tensegrity.prepare(two_bar())
    r = analyses.modes(t)
    e = tensegrity.solve(t)
    c = np.asarray(e.nodes)[2]
    np.testing.assert_allclose(np.asarray(r.omega2), [two_bar_curvature(c, 1.4) / (0.1 * 1.4**2)], rtol=1e-6)


def test_allowable_forces_at_the_tripod_apex_match_hand_model(pups3):
    """The allowable set at node T of the description equals the hand model's (Sec. 3.3, Fig. 5) on a
    coarse grid of directions, to the bracketing resolution, with the same limiting condition."""
    from tensejax import loads

    v1, v2 = loads.default_grid(6, 3)
    hand = loads.allowable_forces((2.0, 2.0, 2.0), v1=v1, v2=v2, f_max=5.0, resolution=1e-3)
    ours = analyses.allowable_forces(pups3, "T", v1=v1, v2=v2, f_max=5.0, resolution=1e-3)
    np.testing.assert_allclose(ours.max_force, hand.max_force, atol=2e-3)
    np.testing.assert_array_equal(ours.reason, hand.reason)


def test_cli_modes_structure(tmp_path, capsys):
    """`tensejax modes --structure` prints the 3-PUPS command's keys; the column's frequency is
    sqrt((k1 + k2) / m) / 2 pi."""
    path = tmp_path / "column.json"
    path.write_text(json.dumps(spring_column().to_dict()))
    assert run(["modes", "--structure", str(path), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"status", "frequencies_hz", "omega", "modes"} <= set(d)
    np.testing.assert_allclose(d["frequencies_hz"], [np.sqrt(30.0) / (2 * np.pi)], rtol=1e-10)


def test_cli_modes_of_a_massless_structure_exits_2(tmp_path, capsys):
    """A structure whose moving node carries no mass has no vibrations (the mass matrix is singular on the
    tangent space): one line naming the masses, exit 2."""
    d = spring_column().to_dict()
    d["masses"] = {}
    path = tmp_path / "massless.json"
    path.write_text(json.dumps(d))
    assert run(["modes", "--structure", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "masses" in err[0]


def test_no_equilibrium_near_gives_a_status(tmp_path, capsys):
    """A node on a line held by a bar perpendicular to it, loaded along the line: the bar resists only at second
    order, no multiplier balances the load, and the relaxation reports a status instead of a point; every
    analysis then refuses, and the command line exits 2 with one line."""
    s = (
        Builder("runaway")
        .node("F", [0, 1, 0], support="fixed")
        .node("G", [0, 0, 0], support={"line": [1, 0, 0]}, load=[1.0, 0, 0])
        .bar("F", "G")
        .output("G")
        .build()
    )
    t = tensegrity.prepare(s)
    assert t.status != CONVERGED
    with pytest.raises(ValueError, match="no stable equilibrium"):
        tensegrity.solve(t)
    path = tmp_path / "runaway.json"
    path.write_text(json.dumps(s.to_dict()))
    assert run(["solve", "--structure", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no stable equilibrium" in err[0]


def test_a_load_along_a_free_translation_is_refused():
    """Two nodes on parallel lines joined by a bar may translate along the lines: a load along them is refused
    before any solve, naming its resultant (nothing could hold it)."""
    s = (
        Builder("runaway")
        .node("F", [0, 0, 0], support={"line": [1, 0, 0]}, load=[1.0, 0, 0])
        .node("G", [0, 1, 0], support={"line": [1, 0, 0]})
        .bar("F", "G")
        .build()
    )
    with pytest.raises(ValueError, match=r"not self-balanced: their resultant \[1\.0, 0\.0, 0\.0\]"):
        tensegrity.prepare(s)


@pytest.mark.parametrize("name", ["kenner3", "snelson_x", "pups3_reinforced"])
def test_perturbed_drawings_of_the_examples(name):
    """The shipped examples from drawings perturbed by up to 20 % of the mean member length (projected
    on their supports) reach one equilibrium; for the prism, Kenner's twist 90 + 180/n degrees."""
    t = tensegrity.prepare(name)
    s = t.structure
    rng = np.random.default_rng(4)
    scale = 0.2 * np.mean([np.linalg.norm(s.positions[mb.j] - s.positions[mb.i]) for mb in s.members])
    d = rng.normal(size=(8,) + s.positions.shape)
    d *= rng.uniform(0, scale, d.shape[:2] + (1,)) / np.linalg.norm(d, axis=-1, keepdims=True)
    e = tensegrity.from_drawings(t, np.concatenate([s.positions[None], s.positions + d]))
    assert np.all(np.asarray(e.status) == CONVERGED)
    nodes = np.asarray(e.nodes)
    np.testing.assert_allclose(nodes, np.broadcast_to(nodes[0], nodes.shape), atol=1e-8)
    if name == "kenner3":
        top = nodes[0, 3:]
        twist = np.degrees(np.arctan2(top[:, 1], top[:, 0]) - 2 * np.pi * np.arange(3) / 3) % 360
        np.testing.assert_allclose(twist, 150.0, atol=1e-8)
