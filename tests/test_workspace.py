"""Workspaces (Secs. 4.5, 4.6): slice-sum volume vs Monte Carlo, an analytic slice case, the S1 > 0
boundary vs the solver, the loaded workspace without loads, and the ``workspace`` command."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import tensejax
from tensejax import Params, Status, closed
from tensejax import workspace as ws
from tensejax.cli import run

PAPER = ws.Range()  # L = sqrt(2)/2, rho in [1.5, 3] (Fig. 9)


def test_slice_sum_volume_agrees_with_monte_carlo():
    # coarse for test time: dz = 0.05 changes the volume by < 0.05 % (against dz = 0.01 in the report);
    # 2e6 samples give a standard error of ~0.13 %, so 0.5 % is about 4 standard errors.
    v = ws.volume(PAPER, dz=0.05)
    mc = ws.volume_monte_carlo(PAPER, n=2_000_000, chunk=500_000)
    assert abs(v["volume"] - mc["volume"]) / mc["volume"] < 0.005
    assert mc["stderr"] / mc["volume"] < 0.002
    # the z > 0 workspace lies inside one half shell: the geometric upper bound (2/3) pi (3^3 - 1.5^3)
    assert v["volume"] < 2 / 3 * np.pi * (PAPER.rho_max**3 - PAPER.rho_min**3)


def test_slice_areas_of_a_single_shell():
    # L -> 0 puts the three shell centres (within 1e-6) at the origin: the slice is the annulus between
    # radii sqrt(rho_min^2 - z^2) and sqrt(rho_max^2 - z^2), area pi (rho_max^2 - max(rho_min, z)^2 ...).
    r = ws.Range(L=1e-6, rho_min=1.0, rho_max=2.0)
    z = np.array([0.3, 0.9, 1.2, 1.8])
    exact = np.pi * (r.rho_max**2 - np.maximum(r.rho_min, z) ** 2)
    # exact areas (boundary arcs): the centres 1e-6 apart move them by ~1e-6
    np.testing.assert_allclose(ws.slice_areas(z, r), exact, rtol=1e-5)
    v = ws.volume(r, dz=0.05)["volume"]
    assert v == pytest.approx(2 / 3 * np.pi * (r.rho_max**3 - r.rho_min**3), rel=2e-3)  # + midpoint rule in z


def test_margin_is_the_actuator_range_test():
    rng = np.random.default_rng(3)
    x = jnp.asarray(np.c_[rng.uniform(-2.5, 2.5, (500, 2)), rng.uniform(0.01, 3, 500)])
    rho = np.asarray(jnp.vectorize(closed.inverse, signature="(3),()->(3)")(x, PAPER.L))
    in_range = np.all((rho >= PAPER.rho_min) & (rho <= PAPER.rho_max), axis=1)
    np.testing.assert_array_equal(np.asarray(ws.margin(x, PAPER)) > 0, in_range)


def test_solver_inside_and_outside_the_actuator_workspace():
    rng = np.random.default_rng(0)
    rho = rng.uniform(0.3, 3.0, (64, 3))
    inside = np.asarray(ws.in_actuator_workspace(jnp.asarray(rho), ws.Range(PAPER.L, 0.0, 3.0)))
    assert 10 < inside.sum() < 60  # both kinds sampled
    e = tensejax.solve(rho, Params())
    status = np.asarray(e.status)
    assert np.all(status[inside] == Status.CONVERGED)
    assert np.all(np.asarray(e.stable)[inside])
    assert np.all(status[~inside] == Status.OUTSIDE_WORKSPACE)
    x_closed = np.asarray(jnp.vectorize(closed.direct, signature="(3),()->(3)")(jnp.asarray(rho[inside]), PAPER.L))
    np.testing.assert_allclose(np.asarray(e.x)[inside], x_closed, atol=1e-8)  # solver tol 1e-10


def test_loaded_workspace_without_loads_is_the_unloaded_one():
    # with no load the inverse solution is the closed form (rho exact), so the masks coincide
    lw = ws.loaded_workspace(PAPER, Params(), spacing=0.5)  # the default chunk: the inverse program of the CLI tests
    assert lw["unloaded_inside"].sum() > 20
    np.testing.assert_array_equal(lw["inside"], lw["unloaded_inside"])
    assert lw["volume"] == lw["unloaded_volume_same_grid"]


def test_singular_vertices_lie_on_the_boundary():
    for v in ws.singular_vertices(PAPER.L):
        assert abs(float(closed.S1(jnp.asarray(v), PAPER.L))) < 1e-12


def test_cli_workspace_json_and_exit_codes(capsys, tmp_path):
    code = run(["workspace", "--json", "--dz", "0.05", "--samples", "2000000"])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    for key in ("volume", "volume_check", "volume_check_method", "z_range", "slices"):
        assert key in d
    assert {"z", "area"} <= set(d["slices"][0])
    assert abs(d["volume"] - d["volume_check"]) / d["volume"] < 0.005
    assert sum(s["area"] for s in d["slices"]) * 0.05 == pytest.approx(d["volume"])
    assert run(["workspace", "--rho-min", "3", "--rho-max", "2"]) == 2
    assert run(["workspace", "--dz", "-1"]) == 2
    assert run(["workspace", "--actuator", "--n", "1"]) == 2
    fig = tmp_path / "fig8.png"
    assert run(["workspace", "--actuator", "--n", "12", "--plot", str(fig)]) == 0
    assert fig.stat().st_size > 0
