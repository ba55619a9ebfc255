"""Every transformation of the public API on 1, 2 and 4 devices, as a user calls it, each in a fresh
interpreter with forced CPU devices (``--xla_force_host_platform_device_count``, how a machine with several
GPUs looks to JAX) and a timeout, so that a hang is a failure with a message, never a stuck run.

Each cell is an entry point (``tj.solve``, ``tj.inverse``, ``stiffness.compliance``, ``tensegrity.solve``,
``inverse``, ``compliance``, ``analyses.modes``) under a transformation (none, ``jax.jit``, ``jax.grad``,
``jax.jacfwd``, ``jax.jvp``, ``jax.vmap``, jit of grad, vmap of jvp); the host-side searches
(``analyses.allowable_forces``, ``analyses.workspace_map``, ``sweep``) run plain. On several devices every cell
equals the one-device cell to 1e-12, and every directional derivative equals the central difference of fresh
solves. The default run takes a representative subset on 2 devices; ``pytest -m devices`` the whole matrix."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import helpers

#: seconds a matrix run may take before it counts as a hang (compilation included, on 2 shared cores)
TIMEOUT = 1200

SETUP = textwrap.dedent(
    """
    import json, sys, tempfile
    import jax, jax.numpy as jnp, numpy as np
    import tensejax as tj
    from tensejax import analyses, stiffness, sweep, tensegrity

    P = tj.Params(m=0.002)
    RHO = np.array([[2.0, 2.1, 1.9], [1.9, 2.0, 2.2], [2.2, 1.8, 2.0]])
    X = np.array([[0.1, -0.1, 2.0], [0.0, 0.2, 1.9]])
    TRIPOD = np.array([0.0, 0.0, -0.1])
    T = tensegrity.prepare("pups3")
    U = RHO + 0.0
    F = np.zeros((3,) + T.loads.shape)
    F[:, T.structure.node("T")] = [0.0, 0.0, -0.05]
    ENTRIES = {
        "tj.solve": (lambda a: tj.solve(RHO + a, P, tripod=TRIPOD).x, RHO.shape),
        "tj.inverse": (lambda a: tj.inverse(X + a, P, tripod=TRIPOD).rho, X.shape),
        "stiffness.compliance": (lambda a: stiffness.compliance(RHO + a, P).blocks, RHO.shape),
        "tensegrity.solve": (lambda a: tensegrity.solve(T, U + a, loads=F).output, U.shape),
        "tensegrity.inverse": (lambda a: tensegrity.inverse(T, X + a).inputs, X.shape),
        "tensegrity.compliance": (lambda a: tensegrity.compliance(T, "C1", U + a, loads=F).blocks, U.shape),
        "analyses.modes": (lambda a: analyses.modes(T, U + a, loads=F, rod_masses={"leg1": 0.2, "leg2": 0.2,
                                                                                      "leg3": 0.2}).omega2, U.shape),
    }
    TRANSFORMS = {
        "plain": lambda f, a, d: f(a),
        "jit": lambda f, a, d: jax.jit(f)(a),
        "grad": lambda f, a, d: jax.grad(lambda a: jnp.sum(f(a)))(a),
        "jacfwd": lambda f, a, d: jax.jacfwd(f)(a),
        "jvp": lambda f, a, d: jax.jvp(f, (a,), (d,))[1],
        "vmap": lambda f, a, d: jax.vmap(f)(jnp.stack([a, a + 0.01])),
        "jit_grad": lambda f, a, d: jax.jit(jax.grad(lambda a: jnp.sum(f(a))))(a),
        "vmap_jvp": lambda f, a, d: jax.vmap(lambda t: jax.jvp(f, (a,), (t,))[1])(jnp.stack([d, -d])),
    }
    H = 1e-6  # central differences of fresh solves: truncation ~1e-12, rounding ~1e-10

    def direction(shape):
        return jnp.asarray(np.sin(np.arange(1.0, np.prod(shape) + 1.0)).reshape(shape) * 0.01)

    def cell(entry, transform):
        f, shape = ENTRIES[entry]
        a, d = jnp.zeros(shape), direction(shape)
        out = {"value": np.asarray(TRANSFORMS[transform](f, a, d)).tolist()}
        if transform == "jvp":  # the directional derivative against central differences of plain calls
            out["central"] = ((np.asarray(f(a + H * d)) - np.asarray(f(a - H * d))) / (2 * H)).tolist()
        return out

    def host(name):
        if name == "analyses.allowable_forces":
            a = analyses.allowable_forces(T, "T", n_v1=4, n_v2=3, f_max=2.0, resolution=1e-2)
            return {"value": np.asarray(a.max_force).tolist()}
        if name == "analyses.workspace_map":
            w = analyses.workspace_map(T, {"rho1": np.linspace(1.8, 2.2, 3), "rho2": np.linspace(1.9, 2.1, 2)})
            return {"value": np.where(w.inside[..., None], np.asarray(w.equilibrium.output), 0.0).tolist()}
        with tempfile.TemporaryDirectory() as out:  # sweep
            sweep.sweep(out, sweep.actuator_grid(1.8, 2.2, 3), sweep.pups3(P))
            return {"value": np.asarray(sweep.load(out)["x"]).tolist()}

    cells = json.loads(sys.argv[1])
    result = {"devices": jax.device_count()}
    for name in cells:
        entry, _, transform = name.partition(" | ")
        result[name] = cell(entry, transform) if transform else host(entry)
        print("done", name, file=sys.stderr, flush=True)
    print(json.dumps(result))
    """
)

ENTRIES = (
    "tj.solve",
    "tj.inverse",
    "stiffness.compliance",
    "tensegrity.solve",
    "tensegrity.inverse",
    "tensegrity.compliance",
    "analyses.modes",
)
TRANSFORMS = ("plain", "jit", "grad", "jacfwd", "jvp", "vmap", "jit_grad", "vmap_jvp")
HOST = ("analyses.allowable_forces", "analyses.workspace_map", "sweep")
MATRIX = [f"{e} | {t}" for e in ENTRIES for t in TRANSFORMS] + list(HOST)
#: the default run's cells: the issue's two snippets (jit and jvp of tj.solve) and a structure's gradient, checked
#: against this process's own eager solves (the one-device values and their central differences)
SUBSET = ["tj.solve | jit", "tj.solve | jvp", "tensegrity.solve | grad", "analyses.allowable_forces"]


def run_cells(cells, devices: int) -> dict:
    """The cells in a fresh interpreter on ``devices`` forced CPU devices, within :data:`TIMEOUT`."""
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}"
    try:
        done = subprocess.run(
            [sys.executable, "-c", SETUP, json.dumps(cells)],
            env=dict(os.environ, XLA_FLAGS=flags),
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
        )
    except subprocess.TimeoutExpired as err:
        finished = err.stderr.decode() if isinstance(err.stderr, bytes) else err.stderr or ""
        pytest.fail(f"{devices} devices: no result within {TIMEOUT} s (a hang?); finished: {finished.split()}")
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result.pop("devices") == devices
    return result


def check(result: dict, reference: dict) -> None:
    for name, ref in reference.items():
        value, expected = np.asarray(result[name]["value"], float), np.asarray(ref["value"], float)
        assert value.shape == expected.shape, name
        np.testing.assert_array_equal(np.isnan(value), np.isnan(expected), err_msg=name)
        np.testing.assert_allclose(value, expected, rtol=0, atol=1e-12, err_msg=name)
        if "central" in ref:  # a directional derivative against central differences (one device)
            np.testing.assert_allclose(expected, np.asarray(ref["central"]), rtol=1e-6, atol=1e-8, err_msg=name)


def test_the_public_api_under_transformations_on_two_devices():
    """The issue's two snippets (jit and jvp of tj.solve, which hung on two devices), a structure's gradient and a
    host-side search on 2 devices, against eager solves on this process's one device: the values to 1e-12, the
    derivatives to their central differences."""
    r = run_cells(SUBSET, 2)
    ns = {}
    exec(SETUP.split("cells = json.loads")[0], ns)  # the cells' definitions, without running them
    f, shape = ns["ENTRIES"]["tj.solve"]
    a, d, h = np.zeros(shape), np.asarray(ns["direction"](shape)), ns["H"]
    np.testing.assert_allclose(r["tj.solve | jit"]["value"], np.asarray(f(a)), rtol=0, atol=1e-12)
    central = (np.asarray(f(a + h * d)) - np.asarray(f(a - h * d))) / (2 * h)
    np.testing.assert_allclose(r["tj.solve | jvp"]["value"], central, rtol=1e-6, atol=1e-8)
    g, shape = ns["ENTRIES"]["tensegrity.solve"]
    total = lambda b: np.sum(np.asarray(g(b.reshape((-1,) + shape)).reshape(len(b), -1)), axis=1)  # noqa: E731
    grad = np.asarray(r["tensegrity.solve | grad"]["value"]).reshape(-1)
    np.testing.assert_allclose(grad, helpers.central_differences(total, np.zeros(int(np.prod(shape))), h), atol=1e-7)
    np.testing.assert_allclose(
        r["analyses.allowable_forces"]["value"], ns["host"]("analyses.allowable_forces")["value"]
    )


@pytest.mark.devices
@pytest.mark.parametrize("devices", [2, 4])
def test_the_whole_matrix(devices):
    """Every entry point under every transformation, and the host-side searches, on 2 and 4 devices, against the
    same cells on one device (to 1e-12) and every directional derivative against central differences."""
    check(run_cells(MATRIX, devices), run_cells(MATRIX, 1))
