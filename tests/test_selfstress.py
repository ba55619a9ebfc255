"""Self-stress states and mechanisms (equilibrium matrix, Maxwell-Calladine) against closed forms: the
Kenner prism's twist and self-stress (Kenner 1976; Tibert & Pellegrino 2003), simple trusses, the
equilibrium matrix as the Jacobian of the squared member lengths; the shipped Kenner and Snelson examples
reach their classical equilibria."""

import contextlib
import io
import json
import math
from importlib.resources import files

import numpy as np
import pytest

from tensejax import Status, tensegrity
from tensejax.cli.app import run
from tensejax.models import nodal
from tensejax.selfstress import selfstress
from tensejax.structure import Builder, load

EXAMPLES = files("tensejax") / "structures" / "examples"
PLANE = {"plane": [0.0, 0.0, 1.0]}


def prism(n: int, twist: float, *, radius: float = 1.0, height: float = 1.0, bottom: bool = True, supports=None):
    """Kenner's n-prism: bottom B_i on the unit circle at 2 pi i / n, top T_i at 2 pi i / n + twist with
    ``radius`` and ``height``; members in the order bars B_i-T_i, top T_i-T_(i+1), (bottom B_i-B_(i+1)),
    verticals B_(i+1)-T_i."""
    b = Builder(f"prism {n}")
    for i in range(n):
        a = 2 * math.pi * i / n
        b.node(f"B{i}", [math.cos(a), math.sin(a), 0.0], support=(supports or {}).get(f"B{i}"))
    for i in range(n):
        a = 2 * math.pi * i / n + twist
        b.node(f"T{i}", [radius * math.cos(a), radius * math.sin(a), height])
    for i in range(n):
        b.bar(f"B{i}", f"T{i}")
    for i in range(n):
        b.cable(f"T{i}", f"T{(i + 1) % n}")
    if bottom:
        for i in range(n):
            b.spring(f"B{i}", f"B{(i + 1) % n}", stiffness=1.0, tension_only=True)
    for i in range(n):
        b.cable(f"B{(i + 1) % n}", f"T{i}")
    return b.output("T0").build()


def kenner_state(n: int, radius: float = 1.0) -> np.ndarray:
    """The closed-form self-stress (force densities) at twist pi/2 + pi/n, from the equilibrium of a top
    and a bottom node: vertical = -bar, top = -bar / (2 R sin(pi/n)), bottom = -bar R / (2 sin(pi/n));
    bars -1, scaled to a largest absolute value of 1."""
    sn = math.sin(math.pi / n)
    q = np.repeat([-1.0, 1 / (2 * radius * sn), radius / (2 * sn), 1.0], n)
    return q / np.max(np.abs(q))


def polygon(points, edges, supports=None):
    b = Builder("truss")
    for k, p in enumerate(points):
        b.node(f"N{k}", [*p, 0.0], support=(supports or {}).get(k))
    for i, j in edges:
        b.bar(f"N{i}", f"N{j}")
    return b.output("N0").build()


SQUARE = [(0, 0), (1, 0), (1, 1), (0, 1)]
SIDES = [(0, 1), (1, 2), (2, 3), (3, 0)]


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_kenner_free_standing_self_stress(n):
    r = selfstress(prism(n, math.pi / 2 + math.pi / n))
    assert (r.self_stress_states, r.rigid_motions) == (1, 6)
    assert r.mechanisms == 6 * n - r.rank - 6 == 2 * n - 5  # n = 3: exactly 1
    np.testing.assert_allclose(r.states[0], kenner_state(n), atol=1e-12)
    np.testing.assert_allclose(r.matrix @ r.states[0], 0.0, atol=1e-12)


@pytest.mark.parametrize(("n", "radius", "height"), [(3, 0.6, 1.7), (5, 1.4, 0.8)])
def test_kenner_unequal_radii(n, radius, height):
    r = selfstress(prism(n, math.pi / 2 + math.pi / n, radius=radius, height=height))
    assert r.self_stress_states == 1
    np.testing.assert_allclose(r.states[0], kenner_state(n, radius), atol=1e-12)


@pytest.mark.parametrize("offset", [-10.0, 10.0, 30.0])
def test_kenner3_other_twists(offset):
    """Away from the classical twist the free-standing 3-prism is statically and kinematically
    determinate: no self-stress, no mechanism (Maxwell: 3 j - b - 6 = 0 = s - m)."""
    r = selfstress(prism(3, math.radians(150.0 + offset)))
    assert (r.rank, r.self_stress_states, r.mechanisms, r.states.shape) == (12, 0, 0, (0, 12))
    assert r.singular_values[-1] > 1e-2 * r.singular_values[0]


def test_matrix_is_jacobian_of_squared_lengths():
    """A^T = d(l^2 / 2)/du, u the free coordinates of the nodal model (line supports here), by central
    differences (exact for a quadratic): the sign convention (x_i - x_j at node i) and the support bases."""
    s = load(EXAMPLES / "pups3.json")
    bases = [nodal.support_basis(kind, d) for kind, d in s.supports]
    T = np.zeros((3 * len(bases), sum(b.shape[1] for b in bases)))  # x = p + T u
    col = 0
    for k, b in enumerate(bases):
        T[3 * k : 3 * k + 3, col : col + b.shape[1]] = b
        col += b.shape[1]
    ends = np.array([[m.i, m.j] for m in s.members])

    def half_squares(u):
        x = s.positions + (T @ u).reshape(-1, 3)
        return 0.5 * np.sum((x[ends[:, 1]] - x[ends[:, 0]]) ** 2, axis=1)

    u = np.random.default_rng(0).normal(size=T.shape[1]) * 0.1
    jac = np.stack([(half_squares(u + e) - half_squares(u - e)) / 2 for e in np.eye(T.shape[1])], axis=1)
    r = selfstress(s, s.positions + (T @ u).reshape(-1, 3))
    assert r.matrix.shape == (T.shape[1], len(s.members)) == (15, 15)
    np.testing.assert_allclose(r.matrix, jac.T, atol=1e-12)


@pytest.mark.parametrize(
    ("points", "edges", "supports", "expected"),
    [
        # (rank, self-stress states, mechanisms, rigid motions)
        ([(0, 0), (1, 0), (0.3, 0.8)], [(0, 1), (1, 2), (2, 0)], None, (3, 0, 0, 6)),
        ([(0, 0), (1, 0), (0.3, 0.8)], [(0, 1), (1, 2), (2, 0)], {0: "fixed", 1: {"line": [1, 0, 0]}, 2: PLANE},
         (3, 0, 0, 0)),
        (SQUARE, SIDES, None, (4, 0, 2, 6)),  # in-plane shear and out-of-plane folding
        (SQUARE, SIDES, dict.fromkeys(range(4), PLANE), (4, 0, 1, 3)),  # planar: shear only
        (SQUARE, SIDES + [(0, 2), (1, 3)], None, (5, 1, 1, 6)),  # flat: the out-of-plane flex
        (SQUARE, SIDES + [(0, 2), (1, 3)], dict.fromkeys(range(4), PLANE), (5, 1, 0, 3)),
        ([(0, 0), (1, 0), (2, 0)], [(0, 1), (1, 2)], None, (2, 0, 2, 5)),  # collinear: 5 rigid motions
        ([(0, 0), (1, 0), (0, 1)], [(0, 1), (1, 2)], dict.fromkeys(range(3), "fixed"), (0, 2, 0, 0)),
    ],
)  # fmt: skip
def test_trusses(points, edges, supports, expected):
    r = selfstress(polygon(points, edges, supports))
    assert (r.rank, r.self_stress_states, r.mechanisms, r.rigid_motions) == expected


def test_braced_square_state_and_sign():
    """Sides and diagonals of a braced square: q_diagonal = -q_side (corner equilibrium). All bars: the
    sign puts the bars in compression on balance (sum q < 0), i.e. the sides."""
    r = selfstress(polygon(SQUARE, SIDES + [(0, 2), (1, 3)], dict.fromkeys(range(4), PLANE)))
    np.testing.assert_allclose(r.states[0], [-1, -1, -1, -1, 1, 1], atol=1e-12)


def test_several_states_span_the_null_space():
    """Two members on the same diagonal: 2 states; any basis of null(A) is valid, so test the space."""
    s = polygon(SQUARE, SIDES + [(0, 2), (1, 3), (0, 2)], dict.fromkeys(range(4), PLANE))
    r = selfstress(s)
    assert (r.self_stress_states, r.states.shape) == (2, (2, 7))
    np.testing.assert_allclose(r.matrix @ r.states.T, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.max(np.abs(r.states), axis=1), 1.0)
    assert np.linalg.matrix_rank(r.states) == 2
    for q in ([-1, -1, -1, -1, 1, 1, 0], [0, 0, 0, 0, 1, 0, -1]):  # braced square; the two diagonals
        coef = np.linalg.lstsq(r.states.T, np.array(q, float), rcond=None)[0]
        np.testing.assert_allclose(r.states.T @ coef, q, atol=1e-12)


def test_positions_argument():
    s = prism(3, math.radians(120.0))
    x = prism(3, math.radians(150.0)).positions
    assert selfstress(s).self_stress_states == 0
    assert selfstress(s, x).self_stress_states == 1
    with pytest.raises(ValueError, match="shape"):
        selfstress(s, np.stack([x, x]))


def _cli(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run(args)
    return code, out.getvalue(), err.getvalue()


def test_cli_json(tmp_path):
    path = tmp_path / "prism.json"
    path.write_text(json.dumps(prism(3, math.radians(150.0)).to_dict()))
    code, out, _ = _cli(["selfstress", "--structure", str(path), "--json"])
    d = json.loads(out)
    assert code == 0
    assert (d["rank"], d["self_stress_states"], d["mechanisms"]) == (11, 1, 1)
    np.testing.assert_allclose(d["states"], [kenner_state(3)], atol=1e-12)


def test_cli_invalid_file(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"nodes": {"A": [0, 0, 0]}, "members": [{"type": "bar", "nodes": ["A", "Z"]}]}))
    code, out, err = _cli(["selfstress", "--structure", str(path)])
    assert (code, out) == (2, "")
    assert err.count("\n") == 1 and "unknown node 'Z'" in err


def _twist(x: np.ndarray, n: int) -> np.ndarray:
    """Angle from B_i to T_i about the axis through the top's centre (nodes B1..Bn, T1..Tn)."""
    top = x[n:] - x[n:].mean(axis=0)
    return (np.arctan2(top[:, 1], top[:, 0]) - np.arctan2(x[:n, 1], x[:n, 0])) % (2 * math.pi)


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_kenner_examples_reach_kenner_twist(n):
    """The shipped examples (drawn at 120 degrees) relax to the twist pi/2 + pi/n (one prepare each,
    ~10 s of compile); there the equilibrium's force densities are the structure's one self-stress."""
    t = tensegrity.prepare(EXAMPLES / f"kenner{n}.json")
    assert t.status == Status.CONVERGED
    e = tensegrity.solve(t)  # at the described inputs: the reference equilibrium
    x = np.asarray(e.nodes)
    np.testing.assert_allclose(x, t.nodes_ref, atol=1e-12)
    np.testing.assert_allclose(_twist(x, n), math.pi / 2 + math.pi / n, atol=1e-8)
    density = np.asarray(e.member_force) / np.asarray(e.member_length)
    r = selfstress(t, x)  # a Tensegrity: its structure
    assert (r.self_stress_states, r.mechanisms) == (1, 1)
    np.testing.assert_allclose(r.states[0], density / np.max(np.abs(density)), atol=1e-8)


def test_snelson_x_example():
    """Snelson's X (planar, supports remove the rigid motions): one self-stress at the drawn square and
    no mechanism; with the bar N1-N3 of length a the equilibrium is the rhombus of diagonals a and
    sqrt 2 (perimeter springs k = 1, rest length 0.5: sides sqrt(a^2 + 2) / 2), the bars pushing with
    T a / l and T sqrt 2 / l, T = l - 0.5 the springs' tension. Two prepares (no solve: a cheaper
    compile), the second one relaxing the square drawing with a = 1.2."""
    t = tensegrity.prepare(EXAMPLES / "snelson_x.json")
    assert t.status == Status.CONVERGED
    r = selfstress(t, t.structure.positions)
    assert (r.self_stress_states, r.mechanisms, r.rigid_motions) == (1, 0, 0)
    np.testing.assert_allclose(r.states[0], [-1, -1, 1, 1, 1, 1], atol=1e-12)
    d = t.structure.to_dict()
    d["inputs"]["ell"] = a = 1.2
    t = tensegrity.prepare(d)
    assert t.status == Status.CONVERGED
    e = tensegrity.solve(t)
    side = math.sqrt(a**2 + 2) / 2
    tension = side - 0.5
    np.testing.assert_allclose(e.member_length[2:], side, atol=1e-9)
    force = e.member_force
    expected = [-tension * a / side, -tension * math.sqrt(2) / side, *[tension] * 4]
    np.testing.assert_allclose(force, expected, atol=1e-9)


@pytest.mark.parametrize("name", ["kenner3", "snelson_x", "tower", "dome", "net"])
def test_sparse_analysis_equals_the_svd(name):
    """The sparse analysis (an inertia count of [[0, A], [A^T, 0]] for the rank, Lanczos for the null vectors) gives
    the SVD's rank, counts and self-stress space, at the drawing and at the equilibrium."""
    from tensejax import structure, tensegrity

    s = {"tower": lambda: structure.tower(5, 3), "dome": lambda: structure.dome(6, 2),
         "net": lambda: structure.net(6, 6)}.get(name, lambda: structure.load(name))()  # fmt: skip
    for positions in (None, tensegrity.prepare(s).nodes_ref):
        dense, sparse = selfstress(s, positions, solver="dense"), selfstress(s, positions, solver="sparse")
        assert (sparse.rank, sparse.self_stress_states, sparse.mechanisms) == (
            dense.rank, dense.self_stress_states, dense.mechanisms)  # fmt: skip
        if dense.self_stress_states:
            project = lambda S: S.T @ np.linalg.pinv(S.T)  # noqa: E731
            np.testing.assert_allclose(project(sparse.states), project(dense.states), atol=1e-8)
        np.testing.assert_allclose(sparse.singular_values[0], dense.singular_values[0], rtol=1e-10)


def test_sparse_counts_at_scale(capsys, tmp_path):
    """A 300-stage tower (2,700 members) at its equilibrium: one self-stress state and one mechanism per stage, as the
    SVD finds for 40 stages; the command line counts them with --no-states."""
    from tensejax import structure, tensegrity

    small = structure.tower(40, 3)
    dense = selfstress(small, tensegrity.prepare(small).nodes_ref, solver="dense")
    assert dense.self_stress_states == dense.mechanisms == 40
    s = structure.tower(300, 3)
    r = selfstress(s, tensegrity.prepare(s).nodes_ref, states=False)
    assert r.self_stress_states == r.mechanisms == 300 and r.states.shape == (0, 2700)
    with pytest.raises(ValueError, match="states=False"):
        selfstress(s, tensegrity.prepare(s).nodes_ref)
    path = tmp_path / "tower.json"
    path.write_text(json.dumps(s.to_dict()))
    assert run(["selfstress", "--structure", str(path), "--at-equilibrium", "--no-states", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["self_stress_states"] == d["mechanisms"] == 300
