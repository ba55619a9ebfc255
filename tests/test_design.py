"""Design by implicit differentiation: gradients against central differences and against jaxopt's
implicit differentiation, improvement and verification of every objective, masking, projection, CLI,
and the notebook.

Every problem here looks at one pose (the stiffness grid is 1 x 1), so all objectives share one compiled
solver and its pullback; the notebook reuses them through a persistent compilation cache.
"""

import json

import jax
import jax.numpy as jnp
import jaxopt
import numpy as np
import pytest

import tensejax
from tensejax import cli, objectives
from tensejax import design as D
from tensejax.engine.kkt import kkt_residual, reduced_hessian_min_eig
from tensejax.models.pups3 import MODEL

REACHABLE = D.Design(K=0.8, K_base=0.7, L=0.85)  # a design inside the bounds whose stiffness is the target


@pytest.fixture(scope="module")
def problems():
    target = D.analysis(D.problem("target"), REACHABLE)
    return {
        "stiffness": D.problem("stiffness", grid=1),
        "target": D.problem("target", target=tuple(np.asarray(target.stiffness[0, 0]).tolist())),
        "load": D.problem("load", load=0.4),
    }


@pytest.mark.parametrize("name", D.OBJECTIVES)
def test_implicit_gradient_matches_central_differences(problems, name):
    # solves converged to 1e-12, step 1e-4: the central quotient is exact to ~1e-8 relative
    check = D.gradient_check(problems[name], problems[name].initial)
    assert check["rel_error"] <= 1e-6, check


def test_gradient_matches_jaxopt_reverse_mode_implicit_differentiation(problems):
    """The load margin's gradient w.r.t. (K, K_base, L) through jaxopt.implicit_diff.custom_root around a
    plain Newton loop on the same KKT residual (Eqs. 14, 16): an independent reverse-mode implementation."""
    p = problems["load"]
    x, tripod = p.poses[0], p.tripod[0]
    residual = lambda z, th: kkt_residual(MODEL, True, z, th)  # noqa: E731

    def newton(z0, theta):
        z = z0
        for _ in range(4):
            z = z - jnp.linalg.solve(jax.jacfwd(residual)(z, theta), residual(z, theta))
        return z

    solver = jaxopt.implicit_diff.custom_root(residual, solve=jaxopt.linear_solve.solve_lu)(newton)
    e = tensejax.inverse(x, p.initial.params(), tripod=tripod)
    z0 = jnp.concatenate([e.q, e.lam, e.rho])

    def margin(free):
        params = p.initial._replace(**free).params()
        theta = (x, params, tensejax.Loads(jnp.zeros((3, 3)), tripod))
        z = solver(jax.lax.stop_gradient(z0), theta)
        J = jax.jacfwd(residual)(z, theta)
        return reduced_hessian_min_eig(J[:9, :9], J[9:12, :9])

    free = {k: jnp.asarray(float(getattr(p.initial, k))) for k in p.free}
    jaxopt_value, g_jaxopt = tensejax.jit(jax.value_and_grad(margin))(free)
    value, failed, g = D.evaluate(p, p.initial)
    assert int(failed) == 0
    np.testing.assert_allclose(float(value), float(jaxopt_value), rtol=1e-10)  # same equilibrium
    for k in p.free:  # two exact implementations of the same derivative: round-off only
        np.testing.assert_allclose(float(getattr(g, k)), float(g_jaxopt[k]), rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("name", D.OBJECTIVES)
def test_objective_improves_and_the_verified_optimum_is_feasible(problems, name):
    p = problems[name]
    result = D.run(p, steps=6, check=False)
    sign = 1.0 if p.sense == "max" else -1.0
    assert sign * (result["objective_final"] - result["objective_initial"]) > 1e-3 * abs(result["objective_initial"])
    v = result["verification"]
    assert v["all_converged"] and v["constraints_satisfied"], v
    # the verified objective is that of the reported design, recomputed from scratch
    assert result["objective_final"] == pytest.approx(
        max(h["objective"] for h in result["history"]) if sign > 0 else min(h["objective"] for h in result["history"]),
        rel=1e-9,
    )
    if name == "target":  # the target is reachable: L-BFGS gets close to it
        assert result["objective_final"] < 1e-2 * result["objective_initial"]


def test_failed_points_are_masked_and_do_not_poison_the_gradient(problems):
    """A pose far outside the workspace next to a reachable one: counted as failed, and the objective and
    its gradient are those of the reachable pose alone (no NaN through the failed point's derivatives)."""
    good = problems["stiffness"]
    p = good._replace(
        poses=jnp.concatenate([good.poses, jnp.asarray([[5.0, 0.0, 2.0]])]),
        tripod=jnp.concatenate([good.tripod, good.tripod]),
    )
    value, failed, grad = D.evaluate(p, p.initial)
    value_good, failed_good, grad_good = D.evaluate(good, good.initial)
    assert (int(failed), int(failed_good)) == (1, 0)
    assert float(value) == pytest.approx(float(value_good), rel=1e-12)
    for k in good.free:
        assert np.isfinite(float(getattr(grad, k)))
        assert float(getattr(grad, k)) == pytest.approx(float(getattr(grad_good, k)), rel=1e-9)


def test_soft_min_masks_and_tends_to_the_minimum():
    v = jnp.array([1.0, 2.0, 3.0, jnp.nan])
    w = jnp.array([1.0, 1.0, 1.0, 0.0])
    closed = -0.5 * np.log(np.mean(np.exp(-np.array([1.0, 2.0, 3.0]) / 0.5)))  # definition, NaN left out
    assert float(objectives.soft_min(v, w, 0.5)) == pytest.approx(closed, rel=1e-12)
    assert float(objectives.soft_min(v, w, 1e-3)) == pytest.approx(1.0, abs=1e-2)  # min + tau log 3
    g = jax.grad(lambda v: objectives.soft_min(v, w, 0.5))(v)
    assert np.all(np.isfinite(np.asarray(g))) and float(g[3]) == 0.0


def test_projection_is_the_euclidean_projection_onto_the_feasible_set():
    b = D.Bounds()
    rng = np.random.default_rng(0)
    cap = b.budget / 3
    # brute force over the feasible set's boundary segment K + K_base = cap and its interior grid
    s = np.linspace(b.k_min, cap - b.k_min, 20001)
    for K, Kb in rng.uniform(-1, 4, size=(20, 2)):
        d = D.project(D.Design(K=K, K_base=Kb, L=3.0), b)
        assert float(d.L) == b.L_max
        assert 3 * (float(d.K) + float(d.K_base)) <= b.budget * (1 + 1e-12)
        if K + Kb > cap or min(K, Kb) < b.k_min:
            cand = np.stack([s, cap - s], 1)
            inner = np.clip([K, Kb], b.k_min, None)
            if inner.sum() <= cap:
                cand = np.vstack([cand, inner])
            best = cand[np.argmin(np.sum((cand - [K, Kb]) ** 2, 1))]
            np.testing.assert_allclose([float(d.K), float(d.K_base)], best, atol=1e-3)  # grid resolution
        d2 = D.project(d, b)
        np.testing.assert_allclose([float(d2.K), float(d2.K_base)], [float(d.K), float(d.K_base)], rtol=1e-14)


def test_cli_json_keys_and_invalid_input(capsys):
    code = cli.run(["design", "--objective", "load", "--steps", "2", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("objective", "objective_initial", "objective_final", "design", "gradient_check_rel_error", "history"):
        assert key in out
    assert set(out["design"]) == {"initial", "final"} and len(out["history"]) == 3
    assert out["gradient_check_rel_error"] <= 1e-6
    assert cli.run(["design", "--steps", "0"]) == 2
    assert cli.run(["design", "--objective", "nothing"]) == 2
    assert cli.run(["design", "--objective", "target", "--target", "1", "-1", "1"]) == 2
