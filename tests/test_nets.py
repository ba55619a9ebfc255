"""Cable nets (``tensejax.structure.net``) as a user solves them, with default arguments: m x n nodes, the
boundary fixed, springs of rest length 0 between grid neighbours and a load on every free node. Their
equilibrium is linear in the loads (a spring of stiffness k is a force density k): NumPy's solve of the
graph Laplacian is the exact answer. Each net runs in a fresh interpreter whose peak memory (``VmHWM``, the
high-water mark of its own memory: ``ru_maxrss`` keeps the forking parent's across ``exec``) must stay
within a bound: one structure's dense solve holds O(n^2) memory for its n unknowns, one copy, not a chunk of
copies of one point (the 16 x 16 net is above ``large.SPARSE_ABOVE`` and takes the sparse solver)."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from tensejax import structure

SOLVE = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from tensejax import structure, tensegrity
    out = {}
    for m in json.loads(sys.argv[1]):
        t = tensegrity.prepare(structure.net(m, m))
        e = tensegrity.solve(t)
        out[m] = {"status": int(e.status), "reference": int(t.status), "nodes": np.asarray(e.nodes).tolist()}
    peak = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
    out["peak_mib"] = peak / 1024
    print(json.dumps(out))
    """
)

#: peak memory of the whole interpreter (jax, XLA's compiler and the tensejax programs included), MiB: such a
#: process peaks near 350 MiB for the smallest net, one KKT matrix of the 16 x 16 net's 644 unknowns is 3.2 MiB
PEAK_MIB = 1024


def exact(s: structure.Structure) -> np.ndarray:
    """Node positions of a net of rest-length-0 springs: k sum_j (x_i - x_j) = f_i at every free node."""
    free = [k for k, (kind, _) in enumerate(s.supports) if kind != "fixed"]
    index = {k: r for r, k in enumerate(free)}
    A = np.zeros((len(free), len(free)))
    b = np.array([s.loads[k] for k in free])
    for mb in s.members:
        for i, j in ((mb.i, mb.j), (mb.j, mb.i)):
            if i in index:
                A[index[i], index[i]] += mb.stiffness
                if j in index:
                    A[index[i], index[j]] -= mb.stiffness
                else:
                    b[index[i]] += mb.stiffness * s.positions[j]
    x = s.positions.copy()
    x[free] = np.linalg.solve(A, b)
    return x


def test_nets_solve_with_default_arguments():
    """6 x 6, 11 x 11 and 16 x 16 nets (48, 243 and 588 free coordinates), one after another in one fresh
    interpreter: each converged and equal to the exact linear solution to 1e-9, the interpreter's peak within the
    bound (the 16 x 16 net asked XLA for 393 GiB when every solve was a chunk of 256 copies of its point)."""
    sizes = [6, 11, 16]
    done = subprocess.run([sys.executable, "-c", SOLVE, json.dumps(sizes)], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    r = json.loads(done.stdout.strip().splitlines()[-1])
    for m in sizes:
        assert r[str(m)]["reference"] == r[str(m)]["status"] == 0
        np.testing.assert_allclose(np.asarray(r[str(m)]["nodes"]), exact(structure.net(m, m)), rtol=0, atol=1e-9)
    assert r["peak_mib"] < PEAK_MIB, r["peak_mib"]


def test_a_structure_that_does_not_fit_is_refused_in_one_line(monkeypatch, tmp_path, capsys):
    """Where one point of a structure needs more memory than there is, the solve is refused with a sentence that
    names the structure, its size and the memory it needs (the command line: exit 2, one line), not a crash
    inside XLA."""
    from tensejax import tensegrity
    from tensejax.cli import run

    s = structure.net(6, 6)
    t = tensegrity.prepare(s)
    monkeypatch.setattr(tensegrity, "memory_available", lambda: 2**20)  # 1 MiB
    with pytest.raises(ValueError, match=r"'net 6 x 6' \(60 unknowns in its bucket\) needs about .* GiB per"):
        tensegrity.solve(t)
    path = tmp_path / "net.json"
    path.write_text(json.dumps(s.to_dict()))
    assert run(["solve", "--structure", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs about" in err[0]
