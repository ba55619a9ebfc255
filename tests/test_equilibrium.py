"""Direct and inverse statics of the 3-PUPS (tensejax.solve / tensejax.inverse) against independent truth:
the closed forms of Sec. 4, SciPy's constrained minimiser, finite differences and the physics of folds.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

import tensejax as tj
from tensejax import closed
from tensejax.models import pups3

import helpers

N = 1024
K, L = 1.0, 0.5**0.5
MG = 0.02 * K  # the loaded case of the issue: m g = 0.02 K
G = 9.81
SQRT3 = 3.0**0.5
CONVERGED = tj.Status.CONVERGED


def cartesian_rho(rng, n, z=(1.8, 2.2)):
    """Actuator lengths of random poses |x|, |y| < 0.5, z in the given range (Fig. 6 region), Eqs. 26-28."""
    x = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n), rng.uniform(*z, n)])
    return np.asarray(jax.vmap(closed.inverse, (0, None))(jnp.array(x), L))


# --- an independent model of the constrained minimisation (SciPy, numpy) ---------------------------

_energy = jax.jit(pups3.energy)
_energy_grad = jax.jit(jax.grad(pups3.energy))
_phi = jax.jit(pups3.constraints)
_phi_jac = jax.jit(jax.jacfwd(pups3.constraints))
_lagr_hess = jax.jit(
    jax.hessian(lambda q, lam, rho, p, l: pups3.energy(q, rho, p, l) + lam @ pups3.constraints(q, rho, p))
)


def point(i, rho, params, forces, tripod):
    """The inputs of point i of a batch as single-point model arguments."""
    p = pups3.Params(*(float(np.broadcast_to(v, (N,))[i]) for v in params))
    return jnp.array(rho[i]), p, pups3.Loads(jnp.array(forces[i]), jnp.array(tripod[i]))


def scipy_minimum(q0, rho, p, loads):
    """argmin_q U(q) subject to phi(q) = 0 (Eqs. 10-13) by SLSQP with exact first derivatives."""
    res = scipy.optimize.minimize(
        lambda q: float(_energy(q, rho, p, loads)),
        np.asarray(q0),
        jac=lambda q: np.asarray(_energy_grad(q, rho, p, loads)),
        constraints=[{"type": "eq", "fun": lambda q: _phi(q, rho, p), "jac": lambda q: _phi_jac(q, rho, p)}],
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    return res.x


def reduced_hessian(q, rho, p, loads):
    """Smallest eigenvalue of the Lagrangian Hessian on null(d phi/dq), lambda by least squares."""
    A = np.asarray(_phi_jac(q, rho, p))
    lam = np.linalg.lstsq(A.T, -np.asarray(_energy_grad(q, rho, p, loads)), rcond=None)[0]
    Z = scipy.linalg.null_space(A)
    return np.linalg.eigvalsh(Z.T @ np.asarray(_lagr_hess(q, jnp.array(lam), rho, p, loads)) @ Z)[0]


def project(q, rho, p):
    """Pull q back onto the constraint manifold phi = 0 by minimum-norm Gauss-Newton steps."""
    for _ in range(50):
        A = np.asarray(_phi_jac(q, rho, p))
        q = q - A.T @ np.linalg.solve(A @ A.T, np.asarray(_phi(q, rho, p)))
    return q


# --- fixtures: few large batches, one compiled shape -----------------------------------------------


@pytest.fixture(scope="module")
def unloaded():
    rng = np.random.default_rng(0)
    rho = rng.uniform(1.5, 3.0, (4 * N, 3))
    rho = rho[np.asarray(jax.vmap(closed.S1, (0, None))(rho, L)) > 0][:N]
    assert len(rho) == N
    # by the paper's actuator-path continuation from psi_0 = (2, 2, 2) (Sec. 3.1), not from the closed form
    # the checks below compare with: they would pass even if Newton never moved
    return rho, tj.solve(rho, tj.Params(K=K, L=L), start=[2.0, 2.0, 2.0])


@pytest.fixture(scope="module")
def loaded():
    rng = np.random.default_rng(1)
    rho = cartesian_rho(rng, N)
    forces = rng.uniform(-0.01, 0.01, (N, 3, 3)) * K
    tripod = rng.uniform(-0.01, 0.01, (N, 3)) * K
    params = tj.Params(K=K, L=L, m=MG / G, g=G)
    return rho, params, forces, tripod, tj.solve(rho, params, forces=forces, tripod=tripod)


# --- unloaded: the closed forms of Sec. 4 ----------------------------------------------------------


def test_unloaded_equals_closed_form(unloaded):
    rho, e = unloaded
    assert np.all(np.asarray(e.status) == CONVERGED) and np.all(e.stable)
    assert np.max(e.residual) <= 1e-10
    np.testing.assert_allclose(e.x, jax.vmap(closed.direct, (0, None))(jnp.array(rho), L), atol=1e-10)
    np.testing.assert_allclose(e.q[:, :3], SQRT3 * L / 3, atol=1e-10)  # xi_i (Sec. 4.1)
    np.testing.assert_allclose(e.cable_tension, SQRT3 * K * L / 3, atol=1e-10)  # Eq. 40
    np.testing.assert_allclose(e.actuator_force, K * rho, atol=1e-10)  # Eq. 39
    # a pure translation: C_i - centroid = Q_e s'_i (Eqs. 19-21)
    C = np.asarray(e.nodes["C"])
    s_rot = np.asarray(closed.effector_points(L) @ closed.rotation().T)
    np.testing.assert_allclose(C - C.mean(axis=1, keepdims=True), np.broadcast_to(s_rot, C.shape), atol=1e-10)
    # the ends of the cables are L apart and the springs obey Eq. 12 at these nodes
    np.testing.assert_allclose(np.linalg.norm(C - np.roll(C, -1, axis=1), axis=-1), L, atol=1e-10)


def test_unloaded_closed_form_is_the_constrained_minimum(unloaded):
    """Independently of the engine: the closed-form configuration satisfies the KKT conditions of
    Eqs. 10-14 (multipliers by least squares), and SLSQP started 0.05 away in every coordinate
    returns to it."""
    rho, e = unloaded
    p, loads = pups3.Params(K=K, L=L), pups3.zero_loads()
    rng = np.random.default_rng(5)
    for i in range(4):
        r = jnp.array(rho[i])
        q = np.asarray(pups3.closed_form_q(r, L))
        A = np.asarray(_phi_jac(q, r, p))
        g = np.asarray(_energy_grad(q, r, p, loads))
        lam = np.linalg.lstsq(A.T, -g, rcond=None)[0]
        assert np.max(np.abs(g + A.T @ lam)) < 1e-12 and np.max(np.abs(_phi(q, r, p))) < 1e-12
        assert reduced_hessian(q, r, p, loads) > 0
        q_sp = scipy_minimum(q + 0.05 * rng.choice([-1, 1], 9), r, p, loads)
        np.testing.assert_allclose(pups3.output(jnp.array(q_sp), r), e.x[i], atol=1e-6)  # SLSQP: ~sqrt(ftol)


# --- loaded: SciPy's constrained minimiser ---------------------------------------------------------


def test_loaded_agrees_with_scipy(loaded):
    """Same branch: SLSQP starts from the unloaded equilibrium at the same rho (the closed form of
    Sec. 4.1, above the base), as tensejax's continuation does; a result below the base plane (z < 0)
    or with a non-positive reduced Hessian would be another branch and fails the test."""
    rho, params, forces, tripod, e = loaded
    ok = np.flatnonzero(np.asarray(e.status) == CONVERGED)
    assert len(ok) > N // 2
    for i in ok[:4]:
        r, p, loads = point(i, rho, params, forces, tripod)
        q = scipy_minimum(pups3.closed_form_q(r, L), r, p, loads)
        x = np.asarray(pups3.output(jnp.array(q), r))
        assert x[2] > 0 and reduced_hessian(q, r, p, loads) > 0
        # SLSQP stops at ftol 1e-15 on the energy: positions agree to ~sqrt(ftol)
        np.testing.assert_allclose(x, e.x[i], atol=1e-6)
        np.testing.assert_allclose(q, e.q[i], atol=1e-6)


def test_loaded_is_a_constrained_minimum(loaded):
    """Energy at random feasible perturbations (projected onto phi = 0) exceeds the equilibrium energy."""
    rho, params, forces, tripod, e = loaded
    rng = np.random.default_rng(3)
    i = int(np.flatnonzero(np.asarray(e.status) == CONVERGED)[0])
    r, p, loads = point(i, rho, params, forces, tripod)
    q = np.asarray(e.q[i])
    assert np.max(np.abs(_phi(q, r, p))) < 1e-10
    u0 = float(_energy(q, r, p, loads))
    for _ in range(20):
        qp = project(q + 1e-3 * rng.standard_normal(9), r, p)
        assert np.max(np.abs(_phi(qp, r, p))) < 1e-13
        # second-order rise ~ 0.5 eig |dq|^2 ~ 1e-7, far above rounding of U ~ 1e-15
        assert float(_energy(qp, r, p, loads)) > u0 + 1e-9
    assert e.min_reduced_hessian_eig[i] > 0
    np.testing.assert_allclose(e.min_reduced_hessian_eig[i], reduced_hessian(q, r, p, loads), rtol=1e-8)


def test_loaded_status_and_fields(loaded):
    rho, params, forces, tripod, e = loaded
    status = np.asarray(e.status)
    ok = status == CONVERGED
    assert np.max(np.asarray(e.residual)[ok]) <= 1e-10
    assert np.all(np.asarray(e.load_factor)[ok] == 1.0) and np.all(np.asarray(e.stable)[ok])
    assert np.all(np.asarray(e.cable_tension)[ok] > 0) and np.all(np.asarray(e.actuator_force)[ok] > 0)
    assert np.all(np.asarray(e.load_factor)[~ok] < 1) and not np.any(np.asarray(e.stable)[~ok])
    np.testing.assert_allclose(np.asarray(e.rho), rho)


def test_inverse_of_solve_under_loads(loaded):
    rho, params, forces, tripod, e = loaded
    ok = np.asarray(e.status) == CONVERGED
    x = np.where(ok[:, None], np.asarray(e.x), [0.0, 0.0, 2.0])
    inv = tj.inverse(x, params, forces=forces, tripod=tripod)
    assert np.all(np.asarray(inv.status)[ok] == CONVERGED)
    np.testing.assert_allclose(np.asarray(inv.rho)[ok], rho[ok], atol=1e-9)
    np.testing.assert_allclose(np.asarray(inv.q)[ok], np.asarray(e.q)[ok], atol=1e-9)
    np.testing.assert_allclose(np.asarray(inv.x)[ok], x[ok], atol=1e-10)


# --- derivatives ------------------------------------------------------------------------------------

THETA = np.concatenate(
    [[2.0, 2.1, 1.9, K, L, MG / G], np.random.default_rng(4).uniform(-0.02, 0.02, 9), [0.01, -0.01, -0.05]]
)
EPS = 1e-6  # central differences: truncation ~ EPS^2 |x'''|, rounding ~ 1e-15 / EPS = 1e-9


def unpack(th):
    """theta = [rho (3), K, L, m, forces (9), tripod (3)] -> solve arguments; any leading shape."""
    th = jnp.asarray(th)
    params = tj.Params(K=th[..., 3], L=th[..., 4], m=th[..., 5], g=G)
    return th[..., :3], params, th[..., 6:15].reshape(th.shape[:-1] + (3, 3)), th[..., 15:18]


def effector(th):
    rho, params, forces, tripod = unpack(th)
    return tj.solve(rho, params, forces=forces, tripod=tripod).x


def central_differences(theta, solver, out):
    """d out / d theta by central differences, all 2 * len(theta) solves in one batch."""

    def values(pts):
        rho, params, forces, tripod = unpack(np.asarray(pts))
        e = solver(rho, params, forces=forces, tripod=tripod)
        assert np.all(np.asarray(e.status) == CONVERGED)
        # the premise of EPS = 1e-6: solutions accurate far below EPS * rtol
        assert np.max(np.asarray(e.residual)) < 1e-13
        return np.asarray(out(e))

    return helpers.central_differences(values, theta, EPS)


@pytest.fixture(scope="module")
def jac():
    return tj.jit(jax.jacfwd(effector))


def test_jacfwd_and_grad_match_finite_differences(jac):
    """d x / d (rho, K, L, m, forces, tripod) under gravity and loads, forward and reverse mode."""
    J = np.asarray(jac(jnp.array(THETA)))
    fd = central_differences(THETA, tj.solve, lambda e: e.x)
    # rtol 1e-6 of the largest entry: FD truncation and rounding are ~1e-9 (see EPS)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(fd)))
    w = np.array([0.3, -0.5, 1.0])
    g = tj.jit(jax.grad(lambda th: effector(th) @ w))(jnp.array(THETA))
    np.testing.assert_allclose(g, w @ J, rtol=1e-10, atol=1e-12)


def test_unloaded_jacobian_is_closed_form(jac):
    theta = THETA.copy()
    theta[5:] = 0.0  # m = 0, no loads
    J = np.asarray(jac(jnp.array(theta)))
    np.testing.assert_allclose(J[:, :3], closed.jacobian_direct(jnp.array(theta[:3]), L), atol=1e-10)
    # unloaded x depends on L through Eqs. 22-24 and not on K
    dxdL = jax.jacfwd(closed.direct, argnums=1)(jnp.array(theta[:3]), L)
    np.testing.assert_allclose(J[:, 4], dxdL, atol=1e-10)
    np.testing.assert_allclose(J[:, 3], 0.0, atol=1e-10)


def test_hessian_matches_finite_differences_of_the_gradient(jac):
    """jax.hessian of z(rho) under loads equals central differences of the (jacfwd) gradient."""

    def z(r):
        return effector(jnp.concatenate([r, jnp.array(THETA[3:])]))[2]

    H = np.asarray(tj.jit(jax.hessian(z))(jnp.array(THETA[:3])))
    fd = np.stack(
        [
            (np.asarray(jac(jnp.array(THETA + EPS * e)))[2, :3] - np.asarray(jac(jnp.array(THETA - EPS * e)))[2, :3])
            / (2 * EPS)
            for e in np.eye(18)[:3]
        ],
        axis=1,
    )
    np.testing.assert_allclose(H, H.T, atol=1e-10)
    np.testing.assert_allclose(H, fd, rtol=1e-5, atol=1e-5 * np.max(np.abs(fd)))


def test_inverse_gradients():
    """d rho / d (x, K, L, m, forces, tripod) of the inverse problem: FD under loads, J_I unloaded."""

    def actuators(th):  # the rho slot of theta carries the target x here
        x, params, forces, tripod = unpack(th)
        return tj.inverse(x, params, forces=forces, tripod=tripod).rho

    theta = THETA.copy()
    theta[:3] = [0.1, -0.2, 2.0]
    J = tj.jit(jax.jacfwd(actuators))
    fd = central_differences(theta, tj.inverse, lambda e: e.rho)
    Jl = np.asarray(J(jnp.array(theta)))
    np.testing.assert_allclose(Jl, fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(fd)))
    theta[5:] = 0.0
    J0 = np.asarray(J(jnp.array(theta)))
    np.testing.assert_allclose(J0[:, :3], closed.jacobian_inverse(jnp.array(theta[:3]), L), atol=1e-10)


def test_differentiable_reattaches_the_implicit_derivatives():
    """Equilibria solved eagerly, made differentiable afterwards (statics.differentiable): d(q, lam)/d(rho, K)
    and, for the inverse problem, d rho/d x, against central differences of fresh solves; a failed point
    of the batch keeps every derivative finite (zero) and the others unchanged."""
    from tensejax.analyses import statics

    m = 0.02 / 9.81
    rho = np.array([2.0, 2.1, 1.9])
    eq = tj.solve(np.stack([rho, [9.0, 9.0, 0.1]]), tj.Params(m=m))  # the second point has no equilibrium
    assert [tj.Status(int(s)) for s in eq.status] == [tj.Status.CONVERGED, tj.Status.OUTSIDE_WORKSPACE]

    def qlam(theta):  # (rho, K) -> (q, lam) of the first point
        r = jnp.stack([theta[:3], jnp.array([9.0, 9.0, 0.1])])
        e = statics.differentiable(eq, r, tj.Params(K=theta[3], m=m))
        return jnp.concatenate([e.q[0], e.lam[0]]), jnp.concatenate([e.q[1], e.lam[1]])

    theta = np.append(rho, 1.0)
    J, J_failed = tj.jit(jax.jacfwd(qlam))(jnp.asarray(theta))
    fresh = lambda th: tj.solve(th[:, :3], tj.Params(K=th[:, 3], m=m))  # noqa: E731
    fd = helpers.central_differences(lambda b: np.concatenate([fresh(b).q, fresh(b).lam], axis=1), theta, 1e-6)
    np.testing.assert_allclose(np.asarray(J), fd, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(np.asarray(J_failed), 0.0)

    x = np.array([0.1, -0.2, 2.0])
    inv = tj.inverse(x, tj.Params(m=m))
    J_inv = tj.jit(jax.jacfwd(lambda x: statics.differentiable(inv, x, tj.Params(m=m), inverse=True).rho))(x)
    fd_inv = helpers.central_differences(lambda b: tj.inverse(b, tj.Params(m=m)).rho, x, 1e-6)
    np.testing.assert_allclose(np.asarray(J_inv), fd_inv, rtol=1e-6, atol=1e-7)


# --- batches with bad points, folds, validation -----------------------------------------------------


def test_mixed_batch_keeps_good_points_and_shape():
    rho = np.full((2, 3, 3), 2.0)
    rho[0, 0] = [2.0, 2.2, 1.9]
    rho[0, 1] = [0.3, 0.3, 0.3]  # S1 < 0: below the workspace tube
    rho[0, 2] = [1.0, 1.0, 4.0]  # S1 < 0
    rho[1, 0] = [np.nan, 2.0, 2.0]
    rho[1, 1] = [2.1, 2.0, np.inf]
    s1 = np.asarray(jax.vmap(closed.S1, (0, None))(jnp.array(rho[0, 1:]), L))
    assert np.all(s1 <= 0)
    e = tj.solve(rho, tj.Params(K=K, L=L, m=MG / G))
    assert e.x.shape == (2, 3, 3) and e.status.shape == (2, 3) and e.nodes["C"].shape == (2, 3, 3, 3)
    status = np.asarray(e.status)
    assert status[0, 1] == status[0, 2] == tj.Status.OUTSIDE_WORKSPACE
    assert status[1, 0] == status[1, 1] == tj.Status.INVALID_INPUT
    good = [(0, 0), (1, 2)]
    for i in good:
        assert status[i] == CONVERGED and np.all(np.isfinite(e.x[i])) and np.all(np.isfinite(e.q[i]))
    alone = tj.solve(rho[0, :1], tj.Params(K=K, L=L, m=MG / G))  # the same point alone
    np.testing.assert_allclose(e.x[0, 0], alone.x[0], atol=1e-14)
    bad = status != CONVERGED
    assert not np.any(np.asarray(e.stable)[bad])


def test_traced_solves_equal_the_eager_ones_statuses_included():
    """Under jit and vmap of the caller's code the continuation is traced into the caller's program. Same
    statuses and values as the eager solve (the engine's compiled chunks), failed points included, for the
    direct and the inverse problem, a batch axis added by the caller's vmap, and one point at a time."""
    rho = np.full((2, 3, 3), 2.0)
    rho[0, 0] = [2.0, 2.2, 1.9]
    rho[0, 1] = [0.3, 0.3, 0.3]  # below the workspace tube
    rho[1, 0] = [np.nan, 2.0, 2.0]
    rho[1, 1] = [2.11182162, 2.5504637, 1.74415961]  # folds under its tripod force (status FOLD, t = 0.18)
    params, tripod = tj.Params(K=K, L=L, m=MG / G), np.broadcast_to([0.0, 0.0, -0.1], (2, 3, 3)).copy()
    tripod[1, 1] = [-0.13730314, -0.48016585, -0.63088124]
    eager = tj.solve(rho, params, tripod=tripod)
    status = np.asarray(eager.status)
    assert {CONVERGED, tj.Status.OUTSIDE_WORKSPACE, tj.Status.INVALID_INPUT} <= set(status.ravel().tolist())
    assert np.any((status != CONVERGED) & np.isfinite(np.asarray(eager.load_factor)))  # a point stopped short
    under_jit = jax.jit(lambda r, p: tj.solve(r, p, tripod=tripod))(rho, params)
    under_vmap = jax.vmap(lambda r, f: tj.solve(r, params, tripod=f))(rho, tripod)  # the caller's batch axis
    good = status == CONVERGED
    x, f = np.asarray(eager.x)[good], tripod[good]
    inverse = tj.inverse(x, params, tripod=f)
    inverse_jit = jax.jit(lambda x: tj.inverse(x, params, tripod=f))(x)
    # one point at a time: a batch of one runs alone and is not vmapped (its branches run one side only)
    points = [tj.solve(rho[i, j][None], params, tripod=tripod[i, j][None]) for i in range(2) for j in range(3)]
    one_by_one = jax.tree.map(lambda *a: np.concatenate(a).reshape((2, 3) + a[0].shape[1:]), *points)
    for traced, ref in ((under_jit, eager), (under_vmap, eager), (inverse_jit, inverse), (one_by_one, eager)):
        np.testing.assert_array_equal(np.asarray(traced.status), np.asarray(ref.status))
        np.testing.assert_array_equal(np.asarray(traced.iterations), np.asarray(ref.iterations))
        for field in ("x", "q", "lam", "rho", "load_factor", "min_reduced_hessian_eig", "cable_tension"):
            a, b = np.asarray(getattr(traced, field)), np.asarray(getattr(ref, field))
            assert np.array_equal(np.isnan(a), np.isnan(b)), field
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=field)


def test_a_traced_solve_is_self_contained():
    """A solve under the caller's jit is one program with its continuation inside: no host callback (a program
    executed from a running one waited forever for the devices its caller held), so jax.export takes it."""
    f = jax.jit(lambda r: tj.solve(r, tj.Params(m=MG / G), tripod=[0.0, 0.0, -0.1]).x)
    rho = np.full((4, 3), 2.0)
    text = f.lower(rho).as_text()
    assert "callback" not in text and text.count("stablehlo.while") >= 2  # Broyden's and the continuation's loops
    exported = jax.export.export(f)(jax.ShapeDtypeStruct(rho.shape, rho.dtype))
    assert exported.out_avals[0].shape == (4, 3)


@pytest.fixture(scope="module")
def sweeps():
    """Load sweeps at fixed rho: a downward tripod force 0..K at rho = [2, 2, 2] (first half) and
    gravity m g = 0..0.02 K at rho = [1.6, 2.8, 2.2] (second half)."""
    h = N // 2
    level = np.linspace(0.0, 1.0, h)
    rho = np.concatenate([np.tile([2.0, 2.0, 2.0], (h, 1)), np.tile([1.6, 2.8, 2.2], (h, 1))])
    tripod = np.zeros((N, 3))
    tripod[:h, 2] = -K * level
    mg = np.concatenate([np.zeros(h), 0.02 * K * level])
    params = tj.Params(K=K, L=L, m=mg / G, g=G)
    return level, rho, params, tripod, tj.solve(rho, params, tripod=tripod)


@pytest.mark.parametrize("half", [0, 1])
def test_load_beyond_the_limit_is_reported(sweeps, half):
    level, rho, params, tripod, e = sweeps
    h = len(level)
    part = slice(half * h, (half + 1) * h)
    status, t = np.asarray(e.status)[part], np.asarray(e.load_factor)[part]
    stable = np.asarray(e.stable)[part]
    fail = status != CONVERGED
    assert fail[-1] and not fail[0]
    # a single threshold: every load below it succeeds, every load above it fails
    first = np.argmax(fail)
    assert np.all(fail[first:]) and not np.any(fail[:first])
    assert set(status[fail]) <= {tj.Status.FOLD, tj.Status.UNSTABLE, tj.Status.JUMP}
    assert np.all(t[fail] < 1) and not np.any(stable[fail])
    # the load actually reached is the same for every failing point (within the increment resolution)
    reached = (level * t)[fail]
    assert np.ptp(reached) < 1e-3
    assert level[first - 1] <= reached.max() + 1e-3 and reached.min() <= level[first] + 1e-3


@pytest.mark.parametrize("half", [0, 1])
def test_the_limit_is_genuine(sweeps, half):
    """At the last equilibrium reported for the first failing load, the smallest reduced-Hessian
    eigenvalue (recomputed independently) is nearly 0; 1 % beyond that load SciPy's minimiser started
    there leaves for a distant configuration, while 1 % below it stays close (a fold moves ~sqrt)."""
    level, rho, params, tripod, e = sweeps
    h = len(level)
    idx = half * h + np.arange(h)
    fail = np.asarray(e.status)[idx] != CONVERGED
    i, i0 = int(idx[np.argmax(fail)]), int(idx[0])
    t = float(e.load_factor[i])
    r, p, loads = point(i, rho, params, np.zeros((N, 3, 3)), tripod)

    def scaled(f):  # the loads of point i times f
        return p._replace(m=p.m * f), pups3.Loads(loads.forces * f, loads.tripod * f)

    q = np.asarray(e.q[i])
    eig0 = reduced_hessian(np.asarray(e.q[i0]), *point(i0, rho, params, np.zeros((N, 3, 3)), tripod))
    eig = reduced_hessian(q, r, *scaled(t))
    assert 0 < eig < 0.01 * eig0
    np.testing.assert_allclose(e.min_reduced_hessian_eig[i], eig, rtol=1e-6)
    x_last = np.asarray(e.x[i])
    near, far = (
        np.linalg.norm(np.asarray(pups3.output(jnp.array(scipy_minimum(q, r, *scaled(t * f))), r)) - x_last)
        for f in (0.99, 1.01)
    )
    assert near < 0.1 and far > 0.5 and far > 10 * near


@pytest.mark.parametrize("max_trips", [400, 3])
def test_the_eigenvalue_is_the_one_at_the_point_returned(sweeps, max_trips):
    """Wherever continuation stops (converged, at a limit, at the trip cap), the smallest reduced-Hessian
    eigenvalue reported is the one at the q and load factor returned, recomputed independently: the
    KKT matrix the solver reads it from is computed at that point, after any Newton polish."""
    level, rho, params, tripod, e = sweeps
    if max_trips != 400:
        e = tj.solve(rho, params, tripod=tripod, options=tj.Options(max_trips=max_trips))
    status = np.asarray(e.status)
    assert np.any(status == CONVERGED) and np.any(status == (tj.Status.MAX_TRIPS if max_trips == 3 else tj.Status.FOLD))
    for i in np.flatnonzero(np.isfinite(np.asarray(e.min_reduced_hessian_eig))):
        r, p, loads = point(i, rho, params, np.zeros((N, 3, 3)), tripod)
        t = float(e.load_factor[i])
        eig = reduced_hessian(np.asarray(e.q[i]), r, p._replace(m=p.m * t), pups3.Loads(loads.forces, loads.tripod * t))
        # the two computations round differently by ~1e-11 of the Hessian's O(K) entries (point 597: 1.7e-11)
        np.testing.assert_allclose(e.min_reduced_hessian_eig[i], eig, rtol=1e-7, atol=1e-10, err_msg=f"point {i}")


@pytest.mark.parametrize(
    "params, word",
    [
        (tj.Params(L=0.0), "L"),
        (tj.Params(L=-1.0), "L"),
        (tj.Params(K=0.0), "K"),
        (tj.Params(K=-2.0), "K"),
        (tj.Params(K=float("nan")), "K"),
        (tj.Params(m=float("nan")), "m"),
        (tj.Params(L=np.array([0.7, -0.1])), "L"),
    ],
)
def test_params_validation(params, word):
    with pytest.raises(ValueError, match=rf"parameter {word} must be"):
        tj.solve(np.array([2.0, 2.0, 2.0]), params)
    with pytest.raises(ValueError, match=rf"parameter {word} must be"):
        tj.inverse(np.array([0.0, 0.0, 2.0]), params)


def test_actuator_path_continuation_reaches_the_closed_form():
    """The paper's Sec. 3.1 procedure (solve(..., start=psi_0)) does not start from the closed form at the
    target, yet lands on it: the unloaded equilibrium is unique on the branch of psi_0 = [2, 2, 2]."""
    rng = np.random.default_rng(7)
    rho = rng.uniform(1.6, 2.8, (64, 3))
    rho = rho[np.asarray(jax.vmap(closed.S1, (0, None))(rho, tj.Params().L)) > 0.5]
    e = tj.solve(rho, tj.Params(), start=[2.0, 2.0, 2.0])
    assert np.all(np.asarray(e.status) == tj.Status.CONVERGED)
    x_closed = jax.vmap(closed.direct, (0, None))(jnp.asarray(rho), tj.Params().L)
    np.testing.assert_allclose(e.x, x_closed, atol=1e-10)  # Newton-polished to round-off, as the direct solve
