"""Workspace against stiffness (tensejax.tradeoff): the exact slice areas and the volume's gradient, the
projection and first-order check against SciPy, the Pareto filter, and a small front end to end (its
objective's implicit gradient against central differences, every design re-solved)."""

import json

import numpy as np
import pytest
import scipy.optimize

from tensejax import feasible, front, tradeoff
from tensejax import workspace as ws
from tensejax.cli import run

PAPER = ws.Range()


def test_volume_gradient_matches_central_differences_of_the_volume():
    dz = 0.02
    grad = ws.volume_gradient(PAPER, dz)
    for name in ws.Range._fields:
        v = getattr(PAPER, name)
        h = 1e-4 * v
        plus = ws.volume(PAPER._replace(**{name: v + h}), dz)["volume"]
        minus = ws.volume(PAPER._replace(**{name: v - h}), dz)["volume"]
        assert grad[name] == pytest.approx((plus - minus) / (2 * h), rel=1e-4), name
    # signs from the geometry: longer actuators reach more, shorter minima too; wider cables shrink it
    assert grad["rho_max"] > 0 > grad["rho_min"] and grad["L"] < 0


def test_slice_area_against_a_fine_grid_count():
    z = 1.3
    box = ws.bounds(PAPER)
    n = 1500
    X, Y = np.meshgrid(np.linspace(*box[0], n), np.linspace(*box[1], n))
    inside = np.asarray(ws.margin(np.stack([X, Y, np.full_like(X, z)], axis=-1), PAPER)) > 0
    cell = (box[0, 1] - box[0, 0]) / (n - 1) * (box[1, 1] - box[1, 0]) / (n - 1)
    assert float(ws.slice_areas(np.array([z]), PAPER)[0]) == pytest.approx(inside.sum() * cell, rel=2e-3)


def test_projection_is_the_nearest_feasible_point():
    limits = tradeoff.Limits()
    _, A, b = tradeoff.constraints(limits)
    rng = np.random.default_rng(0)
    x = rng.uniform([0.0, 0.0, 0.3, 0.3, 1.0], [3.0, 1.0, 1.2, 2.5, 4.0], (6, 5))
    p = feasible.project(x, tradeoff.constraints(limits))
    for xi, pi in zip(x, p, strict=True):
        ref = scipy.optimize.minimize(
            lambda y, xi=xi: np.sum((y - xi) ** 2),
            x0=front.STARTS[0],
            constraints={"type": "ineq", "fun": lambda y: b - A @ y},
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 500},
        )
        assert np.all(A @ pi <= b + 1e-9)
        np.testing.assert_allclose(pi, ref.x, atol=1e-6)


def test_first_order_check_and_pareto_filter():
    limits = tradeoff.Limits()
    corner = np.array([1.3, 0.2 + limits.budget / 3 - 1.5, 0.5, 1.5, 3.0])  # budget, L_min, rho_hi, stroke active
    inside = feasible.optimality(corner, np.array([1.0, 1.0, -1.0, 0.0, 0.5]), tradeoff.constraints(limits))
    assert {"total_spring_stiffness", "L_min", "rho_hi"} <= set(inside["active_constraints"])
    assert inside["projected_gradient"] < 1e-12  # the gradient lies in the cone of the active normals
    outward = feasible.optimality(corner, np.array([0.0, 0.0, 1.0, 0.0, 0.0]), tradeoff.constraints(limits))
    assert outward["projected_gradient"] == pytest.approx(1.0)
    pts = np.array([[1.0, 5.0], [2.0, 4.0], [1.5, 3.0], [3.0, 1.0], [3.0, 0.5]])
    np.testing.assert_array_equal(front.non_dominated(pts), [True, True, False, True, False])


@pytest.fixture(scope="module")
def computed():
    setup = tradeoff.Setup(grid=2)
    # six weights from the three default starts and a grid of 2: the shapes of notebook 08 and of the CLI test
    # below, so that their compiled programs are shared (the persistent cache of the test session)
    return setup, front.pareto(front.default_weights(6), steps=4, setup=setup)


def test_objective_gradient_matches_central_differences(computed):
    setup, _ = computed
    x = feasible.project(
        np.tile(front.STARTS, (6, 1)), tradeoff.constraints(tradeoff.Limits())
    )  # 18 rows, like the fixture's
    # off the slice heights: with a slice exactly at z = rho_min (1.25 here) the slice sum has a kink there
    # (an inner circle of radius 0 appears), where neither derivative is the one-sided difference quotient
    x[:, 3] += 0.0037
    w = np.repeat(front.default_weights(6), 3)
    (f, *_), grad = front._evaluate(x, w, setup)
    for j in range(5):
        h = 1e-6
        plus, minus = x.copy(), x.copy()
        plus[:, j] += h
        minus[:, j] -= h
        f_plus, f_minus = (np.asarray(front._evaluate(y, w, setup)[0][0]) for y in (plus, minus))
        fd = (f_plus - f_minus) / (2 * h)
        np.testing.assert_allclose(np.asarray(grad)[:, j], fd, rtol=1e-5, atol=1e-7)


def test_front_designs_are_verified_non_dominated_and_monotone(computed):
    _, result = computed
    assert len(result["designs"]) == 6 and result["front"]
    for d in result["designs"]:
        v = d["verification"]
        assert v["constraints_satisfied"] and v["failed_points"] == 0
        assert v["refined_grid"]["grid"] == 3  # 2 n - 1: the optimiser's points and the midpoints
        # the fresh solve (full options, slices of 0.01) reproduces what the optimiser saw
        assert v["min_stiffness"] == pytest.approx(d["objectives"]["min_stiffness"], rel=1e-8)
        assert v["usable_volume"] == pytest.approx(d["objectives"]["usable_volume"], rel=1e-3)
        # -tau log(mean exp(-log k / tau)) lies between the grid's minimum and its minimum times N^tau
        n = 9 * 2**3
        assert v["min_stiffness_hard"] <= v["min_stiffness"] <= v["min_stiffness_hard"] * n**0.1 * (1 + 1e-12)
        assert all(h1 >= h0 - 1e-12 for h0, h1 in zip(d["history"], d["history"][1:], strict=False))  # ascent
    pts = np.array([[d["verification"]["usable_volume"], d["verification"]["min_stiffness"]] for d in result["front"]])
    assert np.all(front.non_dominated(pts)) and np.all(np.diff(pts[:, 0]) > 0) and result["front_monotone"]


def test_cli_pareto_json_and_invalid_input(capsys, tmp_path):
    fig = tmp_path / "front.png"
    argv = ["design", "--objective", "pareto", "--steps", "1", "--grid", "2", "--weights", "6", "--json"]
    assert run(argv + ["--plot", str(fig)]) == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("designs", "front", "non_dominated", "front_monotone", "starts_disagree", "all_verified"):
        assert key in d
    assert {"variables", "objectives", "verification", "optimality"} <= set(d["front"][0])
    assert fig.stat().st_size > 10_000
    assert run(["design", "--objective", "pareto", "--weights", "1"]) == 2
    assert run(["design", "--objective", "pareto", "--grid", "1"]) == 2
    assert run(["design", "--objective", "pareto", "--clearance", "-1"]) == 2
