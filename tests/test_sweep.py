"""Streaming sweeps (tensejax.sweep): chunked results on disk equal to the closed form and to each other
whether run in one process, in two jax.distributed processes, killed and resumed, or with a corrupted
chunk recomputed; a folder holding another sweep is refused.

One grid throughout: the 7^3 grid of the paper's actuator range [1.5, 3]^3, unloaded (the closed form of
Sec. 4.1 is then the exact equilibrium), 343 points in 6 chunks of 64, the last one partial, each solved by
the chunk program of tensejax.solve (256 points, padded); 54 points lie outside the workspace (S1 <= 0, Eq. 25)."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tensejax import Status
from tensejax import sweep as sw
from tensejax.cli.app import run
from tensejax.models import pups3_closed as closed

GRID = sw.actuator_grid(1.5, 3.0, 7)
CHUNK = 64
L = 0.5**0.5

# a child process: sweep GRID into argv[1]; with argv[2:] = (port, process id) as one of 2 jax.distributed
# processes on this machine (CPU devices); with argv[2] = "slow", sleeping after each chunk (to be killed)
CHILD = """
import json, sys, time
import jax
from tensejax import sweep as sw
if len(sys.argv) == 4:
    sw.initialize(f"localhost:{sys.argv[2]}", 2, int(sys.argv[3]))
slow = sys.argv[2:] == ["slow"]
summary = sw.sweep(sys.argv[1], sw.actuator_grid(1.5, 3.0, 7), chunk=64,
                   progress=(lambda n: time.sleep(0.5)) if slow else None)
print(json.dumps(summary))
"""


def _child(*args: str) -> subprocess.Popen:
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}  # the cache and XLA_FLAGS of conftest are inherited
    cmd = [sys.executable, "-c", CHILD, *args]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    np.testing.assert_array_equal(a["status"], b["status"])
    for k in a:
        if a[k].dtype.kind == "f":  # same per-point program: equal to rounding, NaN where NaN
            np.testing.assert_allclose(a[k], b[k], rtol=0, atol=1e-12, err_msg=k)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted single-process sweep of GRID: (folder, summary, loaded results)."""
    out = tmp_path_factory.mktemp("reference") / "sweep"
    summary = sw.sweep(out, GRID, chunk=CHUNK)
    return out, summary, sw.load(out)


def test_single_process_against_closed_form(reference):
    out, summary, r = reference
    t = np.linspace(1.5, 3.0, 7)
    rho = np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1)
    s1 = np.asarray(jax.vmap(closed.S1, (0, None))(jnp.asarray(rho.reshape(-1, 3)), L)).reshape(GRID.shape)
    outside = s1 <= 0
    assert r["x"].shape == (7, 7, 7, 3) and r["nodes.C"].shape == (7, 7, 7, 3, 3) and r["status"].shape == (7, 7, 7)
    np.testing.assert_array_equal(r["status"] == Status.OUTSIDE_WORKSPACE, outside)
    np.testing.assert_array_equal(r["status"][~outside], Status.CONVERGED)
    # the grid point order of the files is the C order of the grid, the inputs come back where they were
    np.testing.assert_array_equal(r["rho"][~outside], rho[~outside])
    # unloaded: the closed-form effector position (Eqs. 22-24) is the equilibrium
    x = np.asarray(jax.vmap(closed.direct, (0, None))(jnp.asarray(rho[~outside]), L))
    np.testing.assert_allclose(r["x"][~outside], x, atol=1e-9)
    assert np.all(np.isnan(r["x"][outside])) and np.all(np.isnan(r["load_factor"][outside]))  # NaN stays NaN
    assert summary["statuses"] == {"converged": int((~outside).sum()), "outside_workspace": int(outside.sum())}
    assert (summary["chunks"], summary["written"], summary["skipped"], summary["complete"]) == (6, 6, 0, True)
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["complete"]) == [str(k) for k in range(6)] and not list(out.glob("journal-*"))


def test_two_processes_equal_one(reference, tmp_path):
    out = tmp_path / "sweep"
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = str(s.getsockname()[1])
    procs = [_child(str(out), port, str(i)) for i in range(2)]
    results = [p.communicate(timeout=600) for p in procs]
    for p, (_, stderr) in zip(procs, results, strict=True):
        assert p.returncode == 0, stderr[-3000:]
    summaries = [json.loads(stdout.splitlines()[-1]) for stdout, _ in results]
    assert [(s["process_index"], s["process_count"], s["written"]) for s in summaries] == [(0, 2, 3), (1, 2, 3)]
    assert summaries[0]["complete"] is True  # process 0 merged both journals after the end barrier
    assert_same(sw.load(out), reference[2])


def test_killed_sweep_resumes_to_the_same_results(reference, tmp_path):
    out = tmp_path / "sweep"
    child = _child(str(out), "slow")
    deadline = time.monotonic() + 600
    journal = out / "journal-0.jsonl"  # a chunk counts as done once recorded there, after its file is written
    while not (journal.exists() and journal.read_text().strip()):
        assert child.poll() is None and time.monotonic() < deadline, child.communicate()[1][-3000:]
        time.sleep(0.05)
    child.send_signal(signal.SIGKILL)
    child.communicate()
    done = len(list(out.glob("chunk-*.npz")))
    assert 1 <= done < 6  # killed mid-run
    with pytest.raises(ValueError, match="incomplete"):
        sw.load(out)
    summary = sw.sweep(out, GRID, chunk=CHUNK, resume=True)
    assert summary["skipped"] >= 1 and summary["skipped"] + summary["written"] == 6 and summary["complete"]
    assert_same(sw.load(out), reference[2])


def test_corrupted_and_half_written_chunks_are_recomputed(reference, tmp_path):
    out = tmp_path / "sweep"
    shutil.copytree(reference[0], out)
    path = out / "chunk-000002.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte inside an array
    path.write_bytes(bytes(data))
    (out / "chunk-000004.npz").write_bytes((out / "chunk-000004.npz").read_bytes()[:1000])  # truncated
    os.replace(out / "chunk-000005.npz", out / "chunk-000005.npz.tmp")  # killed before its rename
    with pytest.raises(ValueError, match="chunk 2 is missing or corrupted"):
        sw.load(out)
    summary = sw.sweep(out, GRID, chunk=CHUNK, resume=True)
    assert (summary["written"], summary["redone"], summary["skipped"]) == (3, 3, 3)
    assert not list(out.glob("*.tmp*"))
    assert_same(sw.load(out), reference[2])


def test_another_sweep_into_the_same_folder_is_refused(reference, tmp_path, capsys):
    out = tmp_path / "sweep"
    shutil.copytree(reference[0], out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    other = sw.pups3(criterion="paper")
    with pytest.raises(ValueError, match=r"holds a different sweep \(config differ\)"):
        sw.sweep(out, GRID, other, chunk=CHUNK, resume=True)
    with pytest.raises(ValueError, match=r"\(grid differ\)"):
        sw.sweep(out, sw.actuator_grid(1.5, 3.0, 8), chunk=CHUNK, resume=True)
    with pytest.raises(ValueError, match=r"\(chunk differ\)"):
        sw.sweep(out, GRID, chunk=32, resume=True)
    with pytest.raises(ValueError, match="already holds this sweep .* pass --resume"):
        sw.sweep(out, GRID, chunk=CHUNK)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing touched
    capsys.readouterr()
    assert run(["sweep", "--out", str(out), "--n", "7", "--chunk", "64", "--m", "0.01", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "different sweep" in err and err.count("\n") == 1
    with pytest.raises(ValueError, match="num must be an integer >= 1"):
        sw.grid([(1.5, 3.0, 0)])


def test_cli_sweep_json_resume_and_memory_mapped_load(reference, tmp_path, capsys):
    out = tmp_path / "sweep"
    args = ["sweep", "--out", str(out), "--n", "7", "--chunk", "64", "--json"]
    assert run(args) == 0
    d = json.loads(capsys.readouterr().out)
    keys = {"out", "points", "chunk", "chunks", "written", "skipped", "redone", "complete", "statuses", "seconds"}
    assert keys <= d.keys() and (d["points"], d["chunks"], d["written"], d["complete"]) == (343, 6, 6, True)
    assert d["statuses"] == reference[1]["statuses"]
    assert run(args + ["--resume"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert (d["written"], d["skipped"], d["redone"]) == (0, 6, 0)
    mapped = sw.load(out, mmap=True)
    assert isinstance(mapped["x"], np.memmap) and (out / "arrays" / "nodes.A.npy").exists()
    assert_same({k: np.asarray(v) for k, v in mapped.items()}, reference[2])
    assert run(["sweep", "--out", str(out), "--n", "0"]) == 2


def test_a_structure_sweeps_its_inputs_as_its_batch_solve_and_resumes(tmp_path, capsys):
    """A described structure streamed over a grid of one input: every field equals tensegrity.solve of the same
    points at once, the bar driven by the input has that length at every point, a chunk removed is recomputed
    on resume; the command line writes the same sweep."""
    from tensejax import tensegrity

    path = "tensejax/structures/examples/snelson_x.json"
    t = tensegrity.prepare(path)
    ell = np.linspace(1.3, 1.5, 7)
    grid = sw.grid([(1.3, 1.5, 7)], ["ell"])
    out = tmp_path / "snelson"
    d = sw.sweep(out, grid, sw.structure(t), chunk=3)
    assert d["chunks"] == 3 and d["statuses"] == {"converged": 7}
    r = sw.load(out)
    e = tensegrity.solve(t, {"ell": ell})
    for name in ("nodes", "member_force", "member_length", "lam", "status"):
        np.testing.assert_array_equal(r[name], np.asarray(getattr(e, name)))
    np.testing.assert_allclose(r["member_length"][:, t.structure.member("bar13")], ell, atol=1e-12)
    (out / "chunk-000001.npz").unlink()
    d = sw.sweep(out, grid, sw.structure(t), chunk=3, resume=True)
    assert (d["written"], d["skipped"]) == (1, 2)
    np.testing.assert_array_equal(sw.load(out)["nodes"], r["nodes"])
    with pytest.raises(ValueError, match="unknown input"):
        sw.structure(t, ["length"])
    cli = tmp_path / "cli"
    argv = ["sweep", "--structure", path, "--axis", "ell", "1.3", "1.5", "7", "--chunk", "3", "--out", str(cli)]
    assert run([*argv, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["statuses"] == {"converged": 7}
    np.testing.assert_array_equal(sw.load(cli)["nodes"], r["nodes"])
    assert run(["sweep", "--structure", path, "--axis", "x", "0", "1", "2", "--out", str(tmp_path / "x")]) == 2
