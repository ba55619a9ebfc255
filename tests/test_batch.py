"""Chunked and sharded batching: results do not depend on how the points are split."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import tensejax
from tensejax import closed
from tensejax.engine import batch, continuation
from tensejax.engine.batch import map_batched

# A loaded batch with every kind of outcome: converged, folded (m g = 0.02 K), outside the workspace.
RHO = np.random.default_rng(0).uniform(1.5, 3.0, (100, 3))
# chunks of 48 points: the program of the force maps (tests/test_forces_map.py, docs/forces.md), compiled once
CHUNK = 48
PARAMS = tensejax.Params(m=0.02 / 9.81)
FIELDS = ("x", "q", "lam", "residual", "min_reduced_hessian_eig", "load_factor", "iterations", "status")
# Every point runs the same per-point program whatever its chunk or device; XLA may still vectorise a
# lane differently for another chunk width (fused multiply-adds), so allow round-off, amplified at the
# last point a folding branch reached by 1/eig of its reduced Hessian (observed: 1e-12 at eig 1e-3
# after 200 iterations; bitwise equal at converged points).
ATOL = 1e-13


@pytest.fixture(scope="module")
def reference():
    e = tensejax.solve(RHO, PARAMS)  # one vmapped chunk on one device
    return {k: np.asarray(getattr(e, k)) for k in FIELDS}


def assert_same(a, b):
    eig = np.abs(np.asarray(b["min_reduced_hessian_eig"], dtype=float))
    for k in FIELDS:
        x, y = np.asarray(a[k], dtype=float), np.asarray(b[k], dtype=float)
        atol = ATOL * np.maximum(1.0, 1.0 / np.nan_to_num(eig, nan=1.0)).reshape(eig.shape + (1,) * (y.ndim - eig.ndim))
        assert np.array_equal(np.isnan(x), np.isnan(y)), k
        assert np.all(np.abs(np.nan_to_num(x - y)) <= atol), (k, np.nanmax(np.abs(x - y)))


def test_map_batched_matches_a_loop_over_points_for_any_shape_and_chunk():
    rho = np.random.default_rng(0).uniform(1.6, 2.6, (5, 7, 3))
    L = np.sqrt(2) / 2
    loop = np.array([[closed.direct(r, L) for r in row] for row in rho])
    for chunk in (1, 4, 35, 1000):  # remainder chunks, exact fit, one vmap
        out = jax.jit(lambda r, c=chunk: map_batched(lambda p: closed.direct(p, L), (r,), r.shape[:-1], c))(rho)
        assert out.shape == (5, 7, 3)
        np.testing.assert_allclose(out, loop, rtol=0, atol=1e-13)  # same formula, round-off only


def test_runners_from_the_environment(monkeypatch):
    for value, expected in (("", batch.CORES), ("3", 3), (" 1 ", 1)):
        monkeypatch.setenv("TENSEJAX_RUNNERS", value)
        assert batch._runners() == expected
    for value in ("0", "-2", "two", "1.5"):
        monkeypatch.setenv("TENSEJAX_RUNNERS", value)
        with pytest.raises(ValueError, match="TENSEJAX_RUNNERS must be a positive whole number"):
            batch._runners()


def _lapack_solve(a, b):
    return jax.numpy.linalg.solve(a, b)  # LAPACK's getrf on the CPU


def test_a_program_with_a_lapack_call_runs_its_chunks_one_at_a_time(monkeypatch):
    """Concurrent runs of programs with LAPACK custom calls hang the XLA:CPU runtime (docs/engine.md): such a
    program gets one runner, the engine's LAPACK-free ones batch.RUNNERS, and both give their results."""
    monkeypatch.setattr(batch, "RUNNERS", 3)
    one = tuple(jax.devices()[:1])
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(3, 8, 2, 2)) + 3 * np.eye(2), rng.normal(size=(3, 8, 2))
    point = batch.Point(_lapack_solve)
    assert "custom_call @lapack" in jax.jit(jax.vmap(_lapack_solve)).lower(a[0], b[0]).as_text()
    assert batch._compiled(point, (), (a[0], b[0]), 8, one)[1] == 1
    x = batch.map_points(point, (a, b), (3, 8), chunk=8)  # three chunks
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-12)
    L = np.sqrt(2) / 2
    assert batch._compiled(batch.Point(closed.direct, ()), (), (RHO[:8], np.full(8, L)), 8, one)[1] == 3


@pytest.mark.parametrize("runners", [1, 2, 3])
def test_chunked_solve_equals_one_chunk(reference, runners, monkeypatch):
    """Three chunks of 48 points (the last padded), run one after another or ``runners`` at a time
    (threads): the results of one chunk, each point in its place."""
    present = {tensejax.Status(int(c)) for c in reference["status"]}
    assert {tensejax.Status.CONVERGED, tensejax.Status.OUTSIDE_WORKSPACE, tensejax.Status.FOLD} <= present
    monkeypatch.setattr(batch, "RUNNERS", runners)
    e = tensejax.solve(RHO, PARAMS, chunk=CHUNK)
    assert_same({k: getattr(e, k) for k in FIELDS}, reference)
    monkeypatch.setattr(batch, "RUNNERS", 1)
    one_by_one = tensejax.solve(RHO, PARAMS, chunk=CHUNK)
    for k in FIELDS:  # the same program on the same chunks: bit for bit
        np.testing.assert_array_equal(np.asarray(getattr(e, k)), np.asarray(getattr(one_by_one, k)), err_msg=k)


def test_points_that_reach_the_first_pass_cap_run_again_with_the_same_result(reference, monkeypatch):
    """Options.first_pass_trips: a first pass with every point's trips capped, then the points that reached
    the cap alone, with the full max_trips, give the results of one pass (first_pass_trips=0). A batch of
    one chunk runs one pass (the second would run a whole chunk again)."""
    one = tensejax.solve(RHO, PARAMS, options=tensejax.Options(first_pass_trips=0))
    assert_same({k: getattr(one, k) for k in FIELDS}, reference)
    capped = tensejax.solve(RHO, PARAMS, options=tensejax.Options(max_trips=8, first_pass_trips=0), chunk=CHUNK)
    again = np.asarray(capped.status) == tensejax.Status.MAX_TRIPS
    assert 0 < again.sum() < again.size and not np.any(np.asarray(one.status) == tensejax.Status.MAX_TRIPS)
    passes = []
    mapped = continuation.map_points
    monkeypatch.setattr(continuation, "map_points", lambda *a, **k: passes.append(a[2]) or mapped(*a, **k))
    two = tensejax.solve(RHO, PARAMS, options=tensejax.Options(first_pass_trips=8), chunk=CHUNK)  # 3 chunks
    assert_same({k: getattr(two, k) for k in FIELDS}, reference)
    assert passes == [RHO.shape[:1], (again.sum(),)]  # every point, then the capped ones
    passes.clear()
    tensejax.solve(RHO, PARAMS, options=tensejax.Options(first_pass_trips=8))  # 100 points, one chunk of 256
    assert passes == [RHO.shape[:1]]


SHARDED = textwrap.dedent(
    """
    import json, sys
    import jax, numpy as np, tensejax
    from tensejax.engine.batch import map_batched
    rho = np.array(json.loads(sys.argv[1]))
    e = tensejax.solve(rho, tensejax.Params(m=0.02 / 9.81), chunk=2)
    traced = str(jax.make_jaxpr(lambda r: map_batched(lambda p: p * 2.0, (r,), r.shape[:-1]))(rho))
    out = {k: np.asarray(getattr(e, k)).tolist() for k in sys.argv[2].split(",")}
    print(json.dumps({"devices": jax.device_count(), "shard_map": "shard_map" in traced, "out": out}))
    """
)


def test_sharded_over_several_devices_equals_one_device(reference):
    """9 points over 2 devices, padded to 5/5, each device's 5 in chunks of 2 (the last padded). Two CPU
    devices on two cores once wedged the runtime (a LAPACK call after the solver loop): the timeout turns
    a hang into a failure."""
    # the device count must be fixed before jax initialises: run in a fresh interpreter
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2"
    env = dict(os.environ, XLA_FLAGS=flags)
    args = [sys.executable, "-c", SHARDED, json.dumps(RHO[:9].tolist()), ",".join(FIELDS)]
    run = subprocess.run(args, env=env, capture_output=True, text=True, check=True, timeout=900)
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["devices"] == 2 and result["shard_map"]
    assert_same(result["out"], {k: v[:9] for k, v in reference.items()})
