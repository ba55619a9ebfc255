"""Allowable external force sets (Sec. 3.3): validated by fresh solves just below and above each limit,
by the mechanism's symmetry, and by the physics of each limiting condition.

All solves share one batch shape (12 x 4 = 48 directions), so the solver compiles once (its options, the
criterion included, are data to it).
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import tensejax
from tensejax import Params, Status, loads
from tensejax.analyses.limit import limit_load
from tensejax.cli import run
from tensejax.engine.continuation import FOLD_APPROACH, fold_approach
from tensejax.engine.kkt import kkt_matrix, kkt_residual
from tensejax.loads import REASONS, allowable_forces, continuation_options, default_grid, direction
from tensejax.models.pups3 import MODEL, Loads

import helpers

RHO = np.array([2.0, 2.0, 2.0])
RES = 1e-4
F_MAX = 10.0
V1, _ = default_grid(12, 4)  # every 30 deg: contains v1 + 2 pi / 3 of every point
V2 = np.array([-np.pi / 2, -np.pi / 6, np.pi / 6, np.pi / 2])  # both poles: v1 must not matter there


def _solve(magnitude, criterion):
    """Fresh solves from zero load, with the options (hence the compiled function) of allowable_forces."""
    d = direction(*np.meshgrid(V1, V2, indexing="ij")).reshape(-1, 3)
    opts = continuation_options(criterion, F_MAX, RES)
    return tensejax.solve(RHO, Params(), tripod=magnitude.reshape(-1, 1) * d, options=opts, chunk=d.shape[0])


@pytest.fixture(scope="module", params=["exact", "paper"])
def result(request):
    r = allowable_forces(RHO, v1=V1, v2=V2, criterion=request.param, f_max=F_MAX, resolution=RES)
    below = _solve(r.max_force - RES, r.criterion)
    above = _solve(r.max_force + 2 * RES, r.criterion)
    return r, below, above


def test_shapes_and_reasons(result):
    r, _, _ = result
    assert r.max_force.shape == r.reason.shape == (12, 4)
    assert set(r.reason.ravel()) <= {"cable_slack", "actuator_in_tension", "unstable", "no_convergence", "jump"}
    assert np.all((r.max_force > 0) & (r.max_force < F_MAX))


def test_below_limit_satisfies_every_condition(result):
    r, below, _ = result
    # the paper's criterion admits a saddle (reported SADDLE, never CONVERGED: the status claims no stability)
    assert np.all(loads.admitted(below.status, r.criterion) == Status.CONVERGED)
    assert np.all(np.asarray(below.cable_tension) > 0)  # (1) cables taut
    assert np.all(np.asarray(below.actuator_force) > 0)  # (2) actuators in compression
    if r.criterion == "exact":
        assert np.all(np.asarray(below.min_reduced_hessian_eig) > 0)  # (3) stable


def test_above_limit_violates_the_reported_condition(result):
    r, _, above = result
    names = {int(k): v for k, v in REASONS.items()}
    got = np.vectorize(lambda s: names[int(s)])(np.asarray(above.status).reshape(r.max_force.shape))
    np.testing.assert_array_equal(got, r.reason)


def test_threefold_symmetry(result):
    """Rotating by 2 pi / 3 about z maps the mechanism onto itself (A_i -> A_{i+1}, same springs), so the
    set repeats every 4 grid columns; both results are bracketed to RES, hence the tolerance."""
    r, _, _ = result
    np.testing.assert_allclose(np.roll(r.max_force, 4, axis=0), r.max_force, atol=RES)


def test_poles_do_not_depend_on_v1(result):
    """At v2 = +-pi/2 every v1 is the same direction (Eq. 17)."""
    r, _, _ = result
    poles = r.max_force[:, [0, -1]]
    np.testing.assert_allclose(poles, np.broadcast_to(poles[:1], poles.shape), atol=RES)


@jax.jit
@jax.vmap
def _kkt_matrix(z, tripod):
    """dF/dz (Eq. 14) by jax.jacfwd at one point z = (q, lambda) under the tripod force."""
    theta = (RHO, Params(), Loads(jnp.zeros((3, 3)), tripod))
    return jax.jacfwd(lambda w: kkt_residual(MODEL, False, w, theta))(z)


def _sigma_min(e, magnitude):
    """Smallest singular value of the KKT matrix at each solved point of the grid."""
    d = direction(*np.meshgrid(V1, V2, indexing="ij")).reshape(-1, 3)
    J = _kkt_matrix(jnp.concatenate([e.q, e.lam], axis=-1), magnitude.reshape(-1, 1) * d)
    return np.linalg.svd(np.asarray(J), compute_uv=False)[:, -1].reshape(magnitude.shape)


def test_physics_of_the_limits(result):
    """Just below a cable_slack limit the slackest cable's tension is O(RES) (it reaches 0 at the limit,
    with d tension / d|f_T| of order 1). Just below a fold (no_convergence) the KKT matrix is nearly
    singular: its smallest singular value scales as the square root of the distance to the fold,
    sqrt(RES) ~ 1e-2 times O(1), far below its unloaded value."""
    r, below, _ = result
    tension = np.min(np.asarray(below.cable_tension), axis=-1).reshape(r.max_force.shape)
    slack, fold = r.reason == "cable_slack", r.reason == "no_convergence"
    assert slack.any() and fold.any()
    assert np.all(tension[slack] < 1e-2)
    sigma = _sigma_min(below, r.max_force - RES)
    zero = np.zeros_like(r.max_force)
    unloaded = _sigma_min(_solve(zero, r.criterion), zero)
    assert np.all(sigma[fold] < 0.1 * unloaded[fold])


def test_downward_bifurcation():
    """Straight down the exact criterion stops at a symmetric bifurcation that Newton walks past: with
    the paper's criterion the same solve just above that limit converges, on a branch whose reduced
    Hessian has a negative eigenvalue (a SADDLE: the status never claims stability), and the paper's
    limit lies much higher (Sec. 3.3 reports ~3.3 K)."""
    exact = allowable_forces(RHO, v1=V1, v2=V2, criterion="exact", f_max=F_MAX, resolution=RES)
    paper = allowable_forces(RHO, v1=V1, v2=V2, criterion="paper", f_max=F_MAX, resolution=RES)
    assert np.all(exact.reason[:, 0] == "unstable")
    past = _solve(exact.max_force + 2 * RES, "paper")
    status = np.asarray(past.status).reshape(exact.max_force.shape)[:, 0]
    eig = np.asarray(past.min_reduced_hessian_eig).reshape(exact.max_force.shape)[:, 0]
    assert np.all(status == Status.SADDLE) and np.all(eig < 0)
    assert np.all(paper.max_force[:, 0] > 3 * exact.max_force[:, 0])


def test_fold_approach_is_a_share_of_the_distance_to_the_zero_of_the_margins_line():
    """continuation.fold_approach: for margins on a straight line c (t* - t) the increment is the largest
    power of two not above FOLD_APPROACH (t* - t_acc), never below the power of two in (min_increment,
    2 min_increment]; a margin that does not fall (or is not positive) sets no bound."""
    t_star, c = 0.3, 2.0
    for t_prev, t_acc in ((0.1, 0.2), (0.25, 0.29), (0.2999, 0.29995)):
        step = float(fold_approach(t_prev, c * (t_star - t_prev), t_acc, c * (t_star - t_acc), 1e-6))
        assert step == 2.0 ** np.floor(np.log2(max(FOLD_APPROACH * (t_star - t_acc), 2e-6)))
    for d_prev, d_acc in ((0.1, 0.2), (0.1, 0.0), (np.nan, 0.1)):  # rising, zero, unknown
        assert float(fold_approach(0.1, d_prev, 0.2, d_acc, 1e-6)) == np.inf


def test_a_sharp_fold_ends_continuation_where_its_branch_ends():
    """A Fig. 5 direction (v1 = -155 deg, v2 = 25 deg) whose branch turns sharply: the exact criterion stops
    at a FOLD less than 2 min_increment below the load where the branch ends, found independently by
    natural-parameter continuation (a NumPy Newton solve at steps of at most min_increment / 5, each
    step refined until |dz/dt| stays below 5e4): there the KKT matrix turns singular (its smallest singular
    value a hundredth of the one 40 min_increment before). (Continuation used to
    step past this fold onto another branch and stop later where a cable slackens.)"""
    v1, v2 = default_grid()
    d = direction(v1[4], v2[22])
    opts = continuation_options("exact", F_MAX, RES)
    rows = np.broadcast_to(F_MAX * d, (48, 3))  # the batch shape of the other tests: one compiled solver
    e = tensejax.solve(RHO, Params(), tripod=rows, options=opts, chunk=48)
    assert int(e.status[0]) == Status.FOLD
    t_limit = float(e.load_factor[0])
    start = tensejax.solve(RHO, Params(), tripod=(t_limit - 40 * opts.min_increment) * rows, options=opts, chunk=48)
    assert int(start.status[0]) == Status.CONVERGED

    def residual(z, t):
        return kkt_residual(MODEL, False, z, (jnp.asarray(RHO), Params(), Loads(jnp.zeros((3, 3)), t * rows[0])))

    F, J = jax.jit(residual), jax.jit(jax.jacfwd(residual))

    def newton(z, t):
        for _ in range(30):
            r = np.asarray(F(z, t))
            if np.max(np.abs(r)) < 1e-13:
                return z, True
            z = z - np.linalg.solve(np.asarray(J(z, t)), r)
        return z, False

    t, z = t_limit - 40 * opts.min_increment, np.concatenate([start.q[0], start.lam[0]])
    previous, h = None, opts.min_increment / 5
    while h > 1e-13 and t < t_limit + 20 * opts.min_increment:
        guess = z if previous is None else z + (z - previous[1]) * h / (t - previous[0])
        z_new, ok = newton(guess, t + h)
        if ok and np.max(np.abs(z_new - z)) <= 5e4 * h:
            previous, z, t = (t, z), z_new, t + h
            h = min(1.5 * h, opts.min_increment / 5)
        else:
            h /= 4

    def smallest_singular_value(z, t):
        return np.linalg.svd(np.asarray(J(z, t)), compute_uv=False)[-1]

    assert t_limit <= t < t_limit + 2 * opts.min_increment
    z_start = np.concatenate([start.q[0], start.lam[0]])
    assert smallest_singular_value(z, t) < 0.01 * smallest_singular_value(z_start, t_limit - 40 * opts.min_increment)


def test_cli_grid_json_matches_api(capsys):
    code = run(["forces", "--rho", "2", "2", "2", "--n-v1", "12", "--n-v2", "4", "--json"])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    assert {"v1", "v2", "max_force", "reason"} <= set(d)
    r = allowable_forces(RHO, n_v1=12, n_v2=4)
    np.testing.assert_allclose(d["v1"], r.v1)
    np.testing.assert_allclose(d["max_force"], r.max_force)
    assert d["reason"] == r.reason.tolist()


def test_cli_direction_matches_grid(capsys):
    exact = allowable_forces(RHO, v1=V1, v2=V2, criterion="exact", f_max=F_MAX, resolution=RES)
    code = run(["forces", "--direction", str(V1[1]), str(V2[1]), "--json"])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    assert d["reason"] == exact.reason[1, 1]
    assert d["max_force"] == pytest.approx(exact.max_force[1, 1], abs=RES)


@pytest.mark.parametrize(
    "argv",
    [
        ["forces", "--rho", "0.1", "0.1", "5", "--json"],  # outside the workspace
        ["forces", "--criterion", "none"],
        ["forces", "--n-v1", "0"],
        ["forces", "--direction", "0", "nan"],
        ["forces", "--resolution", "20"],
        ["forces", "--K", "-1"],
    ],
)
def test_cli_invalid_input_exits_2(argv, capsys):
    assert run(argv) == 2
    assert capsys.readouterr().err.startswith("error:")


def test_limit_load_at_a_loss_of_stability_is_where_the_smallest_eigenvalue_vanishes():
    """Straight down at rho = (2, 2, 2) the exact criterion stops where stability is lost (the symmetric
    bifurcation of test_downward_bifurcation; elsewhere the limits are folds and slack cables):
    limit_load's Newton on the KKT system extended by the smallest reduced-Hessian eigenvalue lands inside
    the bracket of allowable_forces; just below it the equilibrium is stable with an eigenvalue that NumPy's
    eigvalsh of Z^T H Z (Z from SciPy's null_space) puts near zero, just above it the continuation stops as
    UNSTABLE."""
    rho = RHO
    r = allowable_forces(rho, v1=[0.0], v2=[-np.pi / 2], criterion="exact", f_max=F_MAX, resolution=RES)
    assert r.reason[0, 0] == "unstable"
    bracket = float(r.max_force[0, 0])
    f = float(limit_load(rho, Params(), loads.DOWN, reason=Status.UNSTABLE, guess=bracket))
    assert bracket <= f <= bracket + 2 * RES
    below, above = (tensejax.solve(rho, Params(), tripod=s * f * loads.DOWN) for s in (1 - 1e-6, 1 + 1e-6))
    assert int(below.status) == Status.CONVERGED and int(above.status) == Status.UNSTABLE
    z = jnp.concatenate([below.q, below.lam])
    at = Loads(jnp.zeros((3, 3)), jnp.asarray((1 - 1e-6) * f * loads.DOWN))
    J = np.asarray(
        tensejax.jit(kkt_matrix, static_argnums=(0, 1))(MODEL, False, z, (jnp.asarray(rho), Params(), at))[1]
    )
    Z = scipy.linalg.null_space(J[9:12, :9])
    eig = np.linalg.eigvalsh(Z.T @ J[:9, :9] @ Z)[0]
    unloaded = float(tensejax.solve(rho, Params()).min_reduced_hessian_eig)
    assert 0 < eig < 1e-4 * unloaded  # O(1e-6 f) of a slope of order one: it vanishes at the limit
    np.testing.assert_allclose(float(below.min_reduced_hessian_eig), eig, rtol=1e-6, atol=1e-14)


# at these lengths the exact criterion's limits include slack cables and actuators going into tension
SKEWED = np.array([1.5, 2.5, 2.5])


@pytest.fixture(scope="module")
def skewed():
    return allowable_forces(SKEWED, v1=V1, v2=V2, criterion="exact", f_max=F_MAX, resolution=RES)


@jax.jit
def _model_derivatives(q, rho, at):
    """d phi/dq, dU/dq, d phi/drho and dU/drho of the model alone (Eq. 14's pieces, not the solver's)."""
    return (
        jax.jacfwd(MODEL.constraints)(q, rho, Params()),
        jax.grad(MODEL.energy)(q, rho, Params(), at),
        jax.jacfwd(MODEL.constraints, argnums=1)(q, rho, Params()),
        jax.grad(MODEL.energy, argnums=1)(q, rho, Params(), at),
    )


@pytest.mark.parametrize("reason", [Status.CABLE_SLACK, Status.ACTUATOR_IN_TENSION], ids=lambda r: r.name.lower())
def test_limit_load_where_a_cable_slackens_or_an_actuator_goes_into_tension(skewed, reason):
    """At the first direction of the skewed pose where allowable_forces stops for ``reason``: limit_load's
    Newton on the KKT system extended by that cable's multiplier (that actuator's force) lands inside the
    bracket; just below it the equilibrium is CONVERGED with the multiplier (force) near zero, as least
    squares on the model's own gradients puts it (lambda from A^T lambda = -dU/dq at the solver's q; the
    actuator force dU/drho + lambda . dphi/drho), and just above it the continuation stops with ``reason``."""
    i, j = np.argwhere(skewed.reason == reason.name.lower())[0]
    d, bracket = direction(V1[i], V2[j]), float(skewed.max_force[i, j])
    f = float(limit_load(SKEWED, Params(), d, reason=reason, guess=bracket))
    assert bracket <= f <= bracket + 2 * RES
    below, above = (tensejax.solve(SKEWED, Params(), tripod=s * f * d) for s in (1 - 1e-6, 1 + 1e-6))
    assert int(below.status) == Status.CONVERGED and int(above.status) == reason
    at = Loads(jnp.zeros((3, 3)), jnp.asarray((1 - 1e-6) * f * d))
    A, dU_dq, dphi_drho, dU_drho = (np.asarray(a) for a in _model_derivatives(below.q, jnp.asarray(SKEWED), at))
    lam = np.linalg.lstsq(A.T, -dU_dq, rcond=None)[0]
    force = dU_drho + lam @ dphi_drho
    unloaded = tensejax.solve(SKEWED, Params())
    if reason == Status.CABLE_SLACK:
        independent, engine, scale = lam, np.asarray(below.lam), float(np.min(unloaded.lam))
    else:
        independent, engine, scale = force, np.asarray(below.actuator_force), float(np.min(unloaded.actuator_force))
    k = int(np.argmin(independent))
    assert 0 < independent[k] < 1e-4 * scale  # O(1e-6 f) of a slope of order one: it vanishes at the limit
    np.testing.assert_allclose(engine, independent, rtol=1e-6, atol=1e-12)


def test_limit_load_compiles_once_per_reason(skewed):
    """A second limit_load for the same reason (another direction, another guess) runs the program the first
    compiled: no XLA compilation (JAX's monitoring events) and no new trace of the Newton iteration."""
    found = np.argwhere(skewed.reason == "cable_slack")
    (i, j), (k, m) = found[0], found[-1]
    guess = float(skewed.max_force[i, j])
    first = float(limit_load(SKEWED, Params(), direction(V1[i], V2[j]), reason=Status.CABLE_SLACK, guess=guess))
    d, bracket = direction(V1[k], V2[m]), float(skewed.max_force[k, m])
    second, events = helpers.compiled_by(limit_load, SKEWED, Params(), d, reason=Status.CABLE_SLACK, guess=bracket)
    assert events == [], events
    second = float(second)
    assert guess <= first <= guess + 2 * RES and bracket <= second <= bracket + 2 * RES
