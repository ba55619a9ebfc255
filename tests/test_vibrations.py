"""Small vibrations (``tensejax.vibrations``): the frequencies against matrices assembled by another route
(finite differences of the energy and of points on the rods, SciPy's generalised ``eigh``), against the
period of a small oscillation integrated in time, the 120 deg symmetry and the sqrt(K/m) scaling.

Every equilibrium is one configuration (rho shape (3,)), so the solver and the modes compile once.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from tensejax import Params, Status, jit, plot
from tensejax.cli import run
from tensejax.models import pups3
from tensejax.models.pups3 import MODEL, Loads
from tensejax.vibrations import frequency_map, modes, pups3_mass_matrix

import helpers

RHO = np.array([2.1, 1.9, 2.3])  # no symmetry: six distinct frequencies
LOADED = Params(m=0.002, g=9.81)  # gravity m g = 0.0196 K on each rod
PAYLOAD = 0.005


@pytest.fixture(scope="module")
def loaded():
    return modes(RHO, LOADED, payload=PAYLOAD)


def _fd_hessian(f, x, h):
    """Central second differences of the scalar f at x (n,): error O(h^2) + O(eps f / h^2)."""
    n = len(x)
    H = np.zeros((n, n))
    E = np.eye(n) * h
    for i in range(n):
        for j in range(i, n):
            H[i, j] = H[j, i] = (f(x + E[i] + E[j]) - f(x + E[i] - E[j]) - f(x - E[i] + E[j]) + f(x - E[i] - E[j])) / (
                4 * h * h
            )
    return H


def jacobian(f, x, h=1e-6):
    """Central differences of the single-point f, one point at a time."""
    return helpers.central_differences(lambda pts: np.stack([np.asarray(f(p)) for p in pts]), x, h)


def _rod_points(q, rho, p):
    """Points of every rod at the two Gauss-Legendre abscissae (exact for the rod's kinetic energy,
    quadratic along the rod), each carrying half the rod's mass; then the apex."""
    a, c = (np.asarray(v) for v in pups3.nodes(jnp.asarray(q), jnp.asarray(rho)))
    e = (c - a) / rho[:, None]
    g = np.array([-1.0, 1.0]) / np.sqrt(3.0) * p.Lp / 2
    sleeve = [a + (p.Lp / 2 + s) * e for s in g]
    core = [c - (p.Lp / 2 + s) * e for s in g]
    apex = np.asarray(pups3.tripod_apex(jnp.asarray(c), p.L))
    return np.concatenate([np.concatenate(sleeve + core).ravel(), apex])


def test_against_scipy_on_matrices_assembled_by_finite_differences(loaded):
    """H by second differences of eta = U - work + lambda phi (Eq. 13), Z = scipy null_space of the
    finite-difference constraint Jacobian, M from finite-difference velocities of points on the rods;
    then scipy.linalg.eigh(Z^T H Z, Z^T M Z). Tolerance: FD error ~1e-8 relative on H and M."""
    e = loaded.equilibrium
    q, lam = np.asarray(e.q), np.asarray(e.lam)
    loads = Loads(jnp.zeros((3, 3)), jnp.array([0.0, 0.0, -PAYLOAD * LOADED.g]))
    eta = lambda x: float(MODEL.energy(x, RHO, LOADED, loads) + lam @ MODEL.constraints(x, RHO, LOADED))  # noqa: E731
    H = _fd_hessian(eta, q, 1e-4)
    Z = scipy.linalg.null_space(jacobian(lambda x: MODEL.constraints(x, RHO, LOADED), q))
    Jr = jacobian(lambda x: _rod_points(x, RHO, LOADED), q)
    w = np.concatenate([np.full(12 * 3, LOADED.m / 2), np.full(3, PAYLOAD)])  # 12 Gauss points, the apex
    M = Jr.T @ (w[:, None] * Jr)
    w2, V = scipy.linalg.eigh(Z.T @ H @ Z, Z.T @ M @ Z)
    np.testing.assert_allclose(np.asarray(loaded.omega2), w2, rtol=1e-6)
    np.testing.assert_allclose(M, np.asarray(pups3_mass_matrix(e.q, e.rho, LOADED, PAYLOAD)), rtol=1e-7, atol=1e-9)
    # mode shapes: the same M-normalised vectors up to sign
    ours = np.asarray(loaded.modes)
    overlap = np.abs(np.einsum("ki,ij,jk->k", ours, M, Z @ V))
    np.testing.assert_allclose(overlap, 1.0, atol=1e-5)


def test_period_of_a_small_oscillation(loaded):
    """Lagrange's equations of the constrained mechanism, M(q) q'' + (dM/dt) q' - 1/2 d(q'^T M q')/dq +
    dU/dq + A^T lambda = 0 with A q'' = -(dA/dt) q' (Baumgarte-stabilised), integrated by SciPy from the
    equilibrium displaced along the lowest mode: the measured period is 2 pi / omega.
    Amplitude 1e-4 (relative) so the nonlinear shift, O(amplitude^2), is far below the tolerance."""
    e = loaded.equilibrium
    q0 = jnp.asarray(e.q)
    loads = Loads(jnp.zeros((3, 3)), jnp.array([0.0, 0.0, -PAYLOAD * LOADED.g]))
    mass = lambda q: pups3_mass_matrix(q, e.rho, LOADED, PAYLOAD)  # noqa: E731
    phi = lambda q: MODEL.constraints(q, e.rho, LOADED)  # noqa: E731

    @jax.jit
    def rhs(y):
        q, v = y[:9], y[9:]
        M = mass(q)
        Mdot_v = jax.jvp(mass, (q,), (v,))[1] @ v
        dT = jax.grad(lambda x: 0.5 * v @ mass(x) @ v)(q)
        dU = jax.grad(lambda x: MODEL.energy(x, e.rho, LOADED, loads))(q)
        A = jax.jacfwd(phi)(q)
        Adot_v = jax.jvp(lambda x: jax.jacfwd(phi)(x) @ v, (q,), (v,))[1]
        alpha = 50.0
        rhs_c = -Adot_v - 2 * alpha * (A @ v) - alpha**2 * phi(q)
        kkt = jnp.block([[M, A.T], [A, jnp.zeros((3, 3))]])
        acc = jnp.linalg.solve(kkt, jnp.concatenate([-(Mdot_v - dT + dU), rhs_c]))[:9]
        return jnp.concatenate([v, acc])

    for k in (0,):  # the lowest mode (each integration costs seconds)
        mode, omega = np.asarray(loaded.modes[k]), float(loaded.omega[k])
        amp = 1e-4 / np.max(np.abs(mode))
        # start on the constraint manifold: project the displaced q back onto phi = 0 (Gauss-Newton)
        q = np.asarray(q0) + amp * mode
        for _ in range(5):
            A = np.asarray(jax.jacfwd(phi)(jnp.asarray(q)))
            q = q - A.T @ np.linalg.solve(A @ A.T, np.asarray(phi(jnp.asarray(q))))
        period = 2 * np.pi / omega
        sol = scipy.integrate.solve_ivp(
            lambda t, y: np.asarray(rhs(jnp.asarray(y))), (0, 2.2 * period), np.concatenate([q, np.zeros(9)]),
            method="DOP853", rtol=1e-10, atol=1e-14, dense_output=True,
        )  # fmt: skip
        t = np.linspace(0, 2.2 * period, 4001)
        s = mode @ np.asarray(mass(q0)) @ (sol.sol(t)[:9] - np.asarray(q0)[:, None])  # modal coordinate
        up = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
        crossings = t[up] - s[up] * (t[up + 1] - t[up]) / (s[up + 1] - s[up])
        assert len(crossings) == 2
        assert crossings[1] - crossings[0] == pytest.approx(period, rel=1e-4)


def test_degenerate_pairs_at_the_symmetric_configuration():
    """At rho = (2, 2, 2) the 120 deg rotation maps the mechanism onto itself: its two-dimensional
    representations make pairs of equal frequencies; breaking the symmetry splits them."""
    sym = np.asarray(modes(np.full(3, 2.0), Params(m=0.1, g=0.0)).omega)
    gaps = np.diff(sym) / sym[1:]
    pairs = gaps < 1e-8
    assert pairs.sum() == 2 and not np.any(pairs[:-1] & pairs[1:])  # two pairs, no triple
    split = np.asarray(modes(RHO, Params(m=0.1, g=0.0)).omega)
    assert np.all(np.diff(split) / split[1:] > 1e-3)


def test_frequencies_scale_as_sqrt_K_over_m():
    """Without gravity the equilibrium does not depend on K or m, H scales with K and M with m."""
    base = np.asarray(modes(RHO, Params(K=1.0, m=0.1, g=0.0)).omega)
    stiff = np.asarray(modes(RHO, Params(K=4.0, m=0.1, g=0.0)).omega)
    heavy = np.asarray(modes(RHO, Params(K=1.0, m=0.4, g=0.0)).omega)
    np.testing.assert_allclose(stiff, 2.0 * base, rtol=1e-10)
    np.testing.assert_allclose(heavy, 0.5 * base, rtol=1e-10)


def test_frequency_derivative_matches_central_differences():
    """d omega / dL through the equilibrium (implicit derivatives) and the eigenproblem, forward mode,
    against central differences with h = 1e-5 (truncation ~h^2, rounding ~1e-16 / h)."""
    f = lambda L: modes(RHO, Params(m=0.1, g=0.0, L=L)).omega  # noqa: E731
    L0, h = 0.5**0.5, 1e-5
    exact = np.asarray(jit(jax.jacfwd(f))(L0))
    fd = (np.asarray(f(L0 + h)) - np.asarray(f(L0 - h))) / (2 * h)
    np.testing.assert_allclose(exact, fd, rtol=1e-6, atol=1e-8)


def test_frequency_map_equals_modes_at_each_pose(tmp_path):
    """Over a slice (inverse statics at each pose), each pose's frequencies equal those of the direct
    problem at that pose's rho; outside the workspace they are NaN."""
    p = Params(m=0.1, g=0.0)
    fm = frequency_map(2.0, 3, p)
    f = fm.frequencies_hz
    assert 2 <= fm.inside.sum() < fm.inside.size
    assert np.all(np.isnan(f[~fm.inside])) and np.all(np.isfinite(f[fm.inside]))
    rho = np.asarray(fm.modes.equilibrium.rho)
    for iy, ix in list(zip(*np.nonzero(fm.inside), strict=True))[:2]:
        np.testing.assert_allclose(f[iy, ix], np.asarray(modes(rho[iy, ix], p).frequencies_hz), rtol=1e-9)
    plot.save(plot.frequency_map(fm), tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 0


def test_cli_modes_json_matches_api(capsys, tmp_path):
    fig = tmp_path / "modes.png"
    argv = ["modes", "--rho", *map(str, RHO), "--m", "0.002", "--payload", str(PAYLOAD), "--json"]
    assert run([*argv, "--plot", str(fig)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"status", "frequencies_hz", "omega", "modes"} <= set(d) and d["status"] == "converged"
    r = modes(RHO, LOADED, payload=PAYLOAD)
    np.testing.assert_allclose(d["omega"], r.omega, rtol=1e-12)
    np.testing.assert_allclose(d["frequencies_hz"], np.asarray(r.omega) / (2 * np.pi), rtol=1e-12)
    assert np.all(np.diff(d["frequencies_hz"]) > 0) and np.shape(d["modes"]) == (6, 9)
    assert fig.stat().st_size > 0


@pytest.mark.parametrize(
    "argv",
    [
        ["modes", "--rho", "2", "2", "2"],  # m = 0: singular mass matrix
        ["modes", "--rho", "2", "2", "2", "--payload", "1"],  # a payload alone does not help
        ["modes", "--rho", "2", "2", "2", "--m", "0.1", "--payload", "-1"],
        ["modes", "--rho", "2", "2"],
    ],
)
def test_cli_invalid_input_exits_2(argv, capsys):
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and len(err.strip().splitlines()) == 1


def test_api_rejects_massless_actuators():
    with pytest.raises(ValueError, match="m > 0"):
        modes(RHO, Params(), payload=1.0)


def test_unstable_equilibrium_has_no_frequencies():
    """Heavy actuators collapse the mechanism (m g ~ K): the status says so and nothing is reported."""
    r = modes(RHO, Params(m=0.1, g=9.81), payload=PAYLOAD)
    assert int(r.status) != Status.CONVERGED and np.all(np.isnan(np.asarray(r.omega)))
