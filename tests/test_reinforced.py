"""The 3-PUPS reinforced by Knight's diagonal cables (tensejax/structures/examples/pups3_reinforced.json) against
an independent model of the same description: its energy, constraints and mass matrix written here in
NumPy over all node coordinates (supports as linear constraints), the multipliers by least squares, the
Hessian of the Lagrangian by central differences of the analytic gradient, the tangent space by SciPy's
``null_space`` and the frequencies by SciPy's generalised ``eigh``; the stiffness by central differences
of solves under small forces. The analyses are the ones notebook 06 and ``tensejax reproduce`` run
(:func:`tensejax.comparison.analyse`, same grid), so their compiled programs are shared.
"""

import numpy as np
import pytest
import scipy.linalg

import tensejax as tj
from tensejax import comparison, tensegrity

CONVERGED = tj.Status.CONVERGED
GRID = np.linspace(1.5, 3.0, 7)
AXES = {"rho1": GRID, "rho2": GRID, "rho3": GRID}
RODS = {f"leg{i}": 0.2 for i in (1, 2, 3)}


@pytest.fixture(scope="module")
def analyses():
    out = {}
    for name in ("pups3", "pups3_reinforced"):
        t = tensegrity.prepare(name)
        assert t.status == CONVERGED
        out[name] = (t, comparison.analyse(t, node="C1", load_node="T", axes=AXES, rod_masses=RODS))
    return out


class Independent:
    """The description's statics in NumPy: x (N, 3) all nodes; energy of the springs (tension-only ones
    without force below their rest length), constraints of bars, cables and supports."""

    def __init__(self, s, inputs):
        val = lambda v: float(inputs[v]) if isinstance(v, str) else float(v)  # noqa: E731
        self.s = s
        springs = [m for m in s.members if m.type == "spring"]
        self.springs = [(m.i, m.j, val(m.stiffness), val(m.rest_length), m.tension_only) for m in springs]
        self.lengths = [(m.i, m.j, val(m.length)) for m in s.members if m.type in ("bar", "cable")]
        rows = []  # supports: a line keeps the two components normal to it, a fixed node all three
        for k, (kind, d) in enumerate(s.supports):
            if kind == "fixed":
                basis = np.eye(3)
            elif kind == "line":
                basis = scipy.linalg.null_space(np.atleast_2d(d)).T
            else:
                basis = np.atleast_2d(d) if kind == "plane" else np.zeros((0, 3))
            for b in basis:
                r = np.zeros((len(s.node_names), 3))
                r[k] = b
                rows.append(r.ravel())
        self.support_rows = np.array(rows)

    def gradient(self, x):
        g = np.zeros_like(x)
        for i, j, k, l0, tension_only in self.springs:
            d = x[i] - x[j]
            stretch = np.linalg.norm(d) - l0
            if tension_only:
                stretch = max(stretch, 0.0)
            g[i] += k * stretch * d / np.linalg.norm(d)
            g[j] -= k * stretch * d / np.linalg.norm(d)
        return g.ravel()

    def constraint_jacobian(self, x):
        rows = []
        for i, j, _ in self.lengths:  # phi = |x_i - x_j| - l
            r = np.zeros_like(x)
            u = (x[i] - x[j]) / np.linalg.norm(x[i] - x[j])
            r[i], r[j] = u, -u
            rows.append(r.ravel())
        return np.vstack([rows, self.support_rows])

    def length_errors(self, x):
        return np.array([np.linalg.norm(x[i] - x[j]) - l for i, j, l in self.lengths])

    def multipliers(self, x):
        """lambda of grad E + A^T lambda = 0 (least squares) and the relative residual of that equation."""
        g, A = self.gradient(x), self.constraint_jacobian(x)
        lam = np.linalg.lstsq(A.T, -g, rcond=None)[0]
        return lam, np.linalg.norm(g + A.T @ lam) / np.linalg.norm(g)

    def reduced(self, x, rod_masses):
        """Z^T H Z and Z^T M Z on the tangent space of every constraint (Z orthonormal)."""
        lam, _ = self.multipliers(x)
        n = x.size
        grad_l = lambda y: self.gradient(y.reshape(x.shape)) + self.constraint_jacobian(y.reshape(x.shape)).T @ lam  # noqa: E731
        h = 1e-6
        H = np.column_stack([(grad_l(x.ravel() + h * e) - grad_l(x.ravel() - h * e)) / (2 * h) for e in np.eye(n)])
        H = 0.5 * (H + H.T)
        W = np.zeros((len(x), len(x)))
        for name, m in rod_masses.items():
            mb = self.s.members[[b.name for b in self.s.members].index(name)]
            W[[mb.i, mb.j], [mb.i, mb.j]] += m / 3.0
            W[mb.i, mb.j] += m / 6.0
            W[mb.j, mb.i] += m / 6.0
        Z = scipy.linalg.null_space(self.constraint_jacobian(x))
        return Z.T @ H @ Z, Z.T @ np.kron(W, np.eye(3)) @ Z


def _inputs(rho):
    return {f"rho{i + 1}": r for i, r in enumerate(rho)}


def test_reinforced_equilibrium_stability_and_frequencies_against_an_independent_model(analyses):
    """At rho = (2, 2, 2): the reinforced equilibrium satisfies the independent model's constraints and
    equilibrium equations, its smallest reduced-Hessian eigenvalue and its frequencies (legs as uniform
    rods of 0.2) are SciPy's, and the 120 deg symmetry shows as two degenerate pairs."""
    t, a = analyses["pups3_reinforced"]
    e = tensegrity.solve(t)
    x = np.asarray(e.nodes)
    ind = Independent(t.structure, _inputs([2.0, 2.0, 2.0]))
    assert np.abs(ind.length_errors(x)).max() < 1e-10
    assert ind.multipliers(x)[1] < 1e-9
    S, M = ind.reduced(x, RODS)
    np.testing.assert_allclose(float(e.min_reduced_hessian_eig), np.linalg.eigvalsh(S).min(), rtol=1e-6)
    w2 = scipy.linalg.eigh(S, M, eigvals_only=True)
    np.testing.assert_allclose(np.asarray(a.modes.omega2), w2, rtol=1e-6)
    f = np.asarray(a.modes.frequencies_hz)
    assert int(a.modes.status) == CONVERGED and np.sum(np.diff(f) / f[1:] < 1e-8) == 2
    # the diagonals carry tension: they change the equilibrium, not only its stiffness
    forces = np.asarray(e.member_force)[[m.name.startswith("reinforcement") for m in t.structure.members]]
    assert np.all(forces > 0)


def test_reinforced_stiffness_at_c1_is_the_central_difference_of_loaded_solves(analyses):
    """The principal stiffness at C1 of the reinforced 3-PUPS (exact linearisation) equals that of the
    compliance assembled column by column from solves under forces +-delta along x, y, z at C1."""
    t, a = analyses["pups3_reinforced"]
    delta = 1e-4
    f = np.broadcast_to(np.asarray(t.loads), (6,) + t.loads.shape).copy()
    c1 = t.structure.node("C1")
    for k in range(3):
        f[2 * k, c1, k] += delta
        f[2 * k + 1, c1, k] -= delta
    e = tensegrity.solve(t, np.broadcast_to(np.asarray(t.inputs), (6, 3)), loads=f)
    assert np.all(np.asarray(e.status) == CONVERGED)
    x = np.asarray(e.nodes)[:, c1]
    C = np.column_stack([(x[2 * k] - x[2 * k + 1]) / (2 * delta) for k in range(3)])
    k_fd = np.sort(1.0 / np.linalg.eigvalsh(0.5 * (C + C.T)))[::-1]
    np.testing.assert_allclose(a.principal_stiffness, k_fd, rtol=1e-6)


def test_reinforcement_keeps_the_workspace_and_stabilises_flat_poses(analyses):
    """Over the 7^3 grid of rho in [1.5, 3]: no point of the plain workspace is lost. The points gained
    where the plain mechanism folds (S1 < 0, Eq. 25) are mostly flat, the legs in the base plane z = 0:
    the mirror-symmetric equilibrium, which the diagonals' tension makes stable; the independent model
    confirms one such point as an equilibrium with a positive definite reduced Hessian."""
    t, a = analyses["pups3_reinforced"]
    plain = analyses["pups3"][1]
    change = comparison.workspace_change(plain.workspace, a.workspace)
    assert change.lost.sum() == 0 and change.gained.sum() > 0
    nodes = np.asarray(a.workspace.equilibrium.nodes)
    legs = [t.structure.node(n) for n in ("A1", "A2", "A3", "C1", "C2", "C3")]  # the tripod's apex may stand off
    flat = change.gained & np.all(np.abs(nodes[..., legs, 2]) < 1e-9, axis=-1)
    assert flat.sum() > change.gained.sum() / 2
    i = tuple(np.argwhere(flat)[0])
    x = nodes[i]
    ind = Independent(t.structure, _inputs(GRID[list(i)]))
    assert np.abs(ind.length_errors(x)).max() < 1e-10 and ind.multipliers(x)[1] < 1e-9
    S, _ = ind.reduced(x, RODS)
    eig = np.linalg.eigvalsh(S).min()
    assert eig > 0
    np.testing.assert_allclose(float(a.workspace.equilibrium.min_reduced_hessian_eig[i]), eig, rtol=1e-6)


def test_workspace_change_refuses_different_grids(analyses):
    plain = analyses["pups3"][1].workspace
    other = plain._replace(axes={**plain.axes, "rho1": plain.axes["rho1"] + 0.1})
    with pytest.raises(ValueError, match="same grid"):
        comparison.workspace_change(plain, other)
