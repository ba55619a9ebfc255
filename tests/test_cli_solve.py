"""`tensejax solve` and `tensejax inverse`: JSON keys, values against the closed forms, exit codes."""

import json
import shutil
import subprocess

import jax.numpy as jnp
import numpy as np
import pytest

from tensejax import closed
from tensejax.cli import run

L = 0.5**0.5
KEYS = {  # the keys the issue names, plus a human-readable "message" explaining the status
    "status",
    "message",
    "x",
    "q",
    "lambda",
    "nodes",
    "cable_tension",
    "actuator_force",
    "spring_length",
    "residual",
    "iterations",
    "min_reduced_hessian_eig",
    "stable",
    "load_factor",
}


def run_json(argv, capsys):
    code = run(argv + ["--json"])
    out = capsys.readouterr()
    return code, json.loads(out.out), out.err


def test_solve_json(capsys):
    code, d, err = run_json(["solve", "--rho", "2", "2.2", "1.9"], capsys)
    assert code == 0 and err == ""
    assert set(d) == KEYS
    assert d["status"] == "converged" and d["stable"] is True and d["load_factor"] == 1.0
    rho = np.array([2, 2.2, 1.9])
    np.testing.assert_allclose(d["x"], closed.direct(jnp.array(rho), L), atol=1e-10)
    np.testing.assert_allclose(d["cable_tension"], 3**0.5 * L / 3, atol=1e-10)  # Eq. 40, K = 1
    np.testing.assert_allclose(d["actuator_force"], rho, atol=1e-10)  # Eq. 39
    assert np.shape(d["nodes"]["A"]) == np.shape(d["nodes"]["C"]) == (3, 3)
    np.testing.assert_allclose(np.mean(d["nodes"]["C"], axis=0), d["x"], atol=1e-12)  # Eq. 15
    assert len(d["q"]) == 9 and len(d["lambda"]) == 3 and len(d["spring_length"]) == 6
    assert d["residual"] <= 1e-10 and d["min_reduced_hessian_eig"] > 0


def test_inverse_json_under_gravity(capsys):
    code, d, _ = run_json(
        ["inverse", "--x", "0.1", "-0.2", "2", "--m", "0.002", "--force", "1", "0", "0", "-0.01"], capsys
    )
    assert code == 0 and set(d) == KEYS | {"rho"}
    np.testing.assert_allclose(d["x"], [0.1, -0.2, 2.0], atol=1e-10)
    # under this small load rho stays near the unloaded closed form (Eqs. 26-28) but not on it
    gap = np.abs(np.array(d["rho"]) - closed.inverse(jnp.array([0.1, -0.2, 2.0]), L))
    assert 1e-6 < gap.max() < 0.05
    # solving the direct problem at that rho with the same loads returns the pose
    code, back, _ = run_json(
        ["solve", "--rho", *map(repr, d["rho"]), "--m", "0.002", "--force", "1", "0", "0", "-0.01"], capsys
    )
    assert code == 0
    np.testing.assert_allclose(back["x"], [0.1, -0.2, 2.0], atol=1e-9)


@pytest.mark.parametrize(
    "argv, status",
    [
        (["solve", "--rho", "0.3", "0.3", "0.3"], "outside_workspace"),  # S1 < 0
        (["solve", "--rho", "2", "2", "2", "--tripod", "0", "0", "-2"], "unstable"),  # beyond the limit ~0.48 K
    ],
)
def test_no_stable_equilibrium_exit_3(argv, status, capsys):
    code, d, _ = run_json(argv, capsys)
    assert code == 3
    assert d["status"] == status and d["stable"] is False
    if status == "unstable":
        assert 0 < d["load_factor"] < 1


def test_table_output(capsys):
    assert run(["solve", "--rho", "2", "2", "2"]) == 0
    out = capsys.readouterr().out
    assert "converged" in out and "cable_tension" in out and "{" not in out


@pytest.mark.parametrize(
    "argv",
    [
        ["solve", "--rho", "a", "2", "2"],
        ["solve", "--rho", "nan", "2", "2"],
        ["solve", "--rho", "inf", "2", "2"],
        ["solve", "--rho", "-1", "2", "2"],
        ["solve", "--rho", "0", "2", "2"],
        ["solve", "--rho", "2", "2"],
        ["solve", "--rho", "2", "2", "2", "2"],
        ["solve", "--rho", "2", "2", "2", "--L", "-1"],
        ["solve", "--rho", "2", "2", "2", "--K", "0"],
        ["solve", "--rho", "2", "2", "2", "--m", "-1"],
        ["solve", "--rho", "2", "2", "2", "--m", "nan"],
        ["solve", "--rho", "2", "2", "2", "--force", "4", "0", "0", "1"],
        ["solve", "--rho", "2", "2", "2", "--force", "1", "0", "x", "1"],
        ["solve", "--rho", "2", "2", "2", "--tripod", "0", "0", "inf"],
        ["inverse", "--x", "0", "0", "-1"],
        ["inverse", "--x", "0", "nan", "1"],
        ["inverse", "--x", "0", "0"],
        ["reproduce", "--jobs", "0"],
        ["solve"],
    ],
)
def test_invalid_input_exit_2(argv, capsys):
    assert run(argv) == 2
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err.startswith("error: ") and out.err.count("\n") == 1 and "Traceback" not in out.err


@pytest.mark.parametrize("command", ["solve", "inverse"])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        run([command, "--help"])
    assert exit_.value.code == 0
    assert "Exit" in capsys.readouterr().out


def test_console_script():
    exe = shutil.which("tensejax")
    assert exe is not None
    done = subprocess.run([exe, "solve", "--rho", "2", "2", "2", "--json"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    d = json.loads(done.stdout)
    assert d["status"] == "converged"
    np.testing.assert_allclose(d["x"], closed.direct(jnp.array([2.0, 2.0, 2.0]), L), atol=1e-10)
    bad = subprocess.run([exe, "solve", "--rho", "x", "2", "2"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr


def test_closed_pipe_exits_quietly():
    """Output piped into a reader that has already stopped (`tensejax solve ... | head -0`): exit 1 and no
    traceback, instead of a BrokenPipeError from print and again from the flush at exit."""
    cmd = [shutil.which("tensejax"), "solve", "--rho", "2", "2", "2", "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # closed before the command has even imported jax
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 1
    assert "Traceback" not in err and "BrokenPipe" not in err
