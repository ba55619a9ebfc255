"""First-call compile time of ``tensejax.solve`` and end-to-end wall time of ``tensejax solve``.

Every measurement runs in a fresh process. The command is timed three ways: without the persistent
compilation cache (``TENSEJAX_NO_CACHE=1``), with an empty cache (first use) and with a filled one
(every later use). Peer: the same command's Python import alone. And the first call of
``jax.jit(jax.jacfwd(...))`` of a loaded 16-point solve, its continuation called back to the engine's
chunks (the default on the CPU), against the same with the continuation traced into the program.
XLA_FLAGS reach every process, e.g. ``XLA_FLAGS=--xla_backend_optimization_level=0``.

    python benchmarks/compile.py --out compile.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from report import emit, machine  # benchmarks/report.py, beside this script

FIRST_CALL = """
import json, time
t0 = time.perf_counter()
import jax, numpy as np, tensejax
from tensejax import batch, continuation, statics
t1 = time.perf_counter()
rho, params, loads, _ = statics.broadcast_points(np.full(3, 2.0), "rho", tensejax.Params(m=0.02 / 9.81), None, None)
opts = statics.solver_options(None)
one = (rho, params, loads, rho, continuation.option_values(opts))
args = jax.tree.map(lambda a: np.broadcast_to(a, (batch.DEFAULT_CHUNK,) + a.shape), one)
point = batch.Point(statics.direct_point)
lowered = batch._program.lower(point, args, batch.DEFAULT_CHUNK, tuple(jax.devices()))
t2 = time.perf_counter()
compiled = lowered.compile()
t3 = time.perf_counter()
jax.block_until_ready(compiled(args))
t4 = time.perf_counter()
cpu = time.process_time()
for _ in range(5):  # the compiled chunk's throughput (loaded points, all converging at t = 1)
    jax.block_until_ready(compiled(args))
rate = 5 * batch.DEFAULT_CHUNK / (time.perf_counter() - t4)
print(json.dumps({"cpu_s": cpu, "import_s": t1 - t0, "trace_lower_s": t2 - t1, "xla_compile_s": t3 - t2,
                  "run_s": t4 - t3, "first_call_s": t4 - t1, "equilibria_per_s": rate}))
"""
# jax.jit(jax.jacfwd(...)) of a loaded solve (16 points) in a fresh process without the cache: compiled with
# the continuation called back to the engine's chunks (continuation.CALLBACK_BACKENDS, the default on the CPU)
# and, the peer, traced into the program (CALLBACK_BACKENDS = ())
GRADIENT = """
import json, sys, time
t0 = time.perf_counter()
import jax, numpy as np, tensejax as tj
from tensejax import continuation
if sys.argv[1] == "traced":
    continuation.CALLBACK_BACKENDS = ()
rho = np.linspace([1.8, 2.0, 2.2], [2.2, 2.1, 1.9], 16)
f = lambda K: tj.solve(rho, tj.Params(K=K, m=0.02 / 9.81), tripod=[0.0, 0.0, -0.1]).x
t1 = time.perf_counter()
lowered = tj.jit(jax.jacfwd(f)).lower(1.0)
t2 = time.perf_counter()
compiled = lowered.compile()
t3 = time.perf_counter()
dx = np.asarray(compiled(1.0))
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "trace_lower_s": t2 - t1, "xla_compile_s": t3 - t2, "first_run_s": t4 - t3,
                  "total_s": t4 - t0, "dx_dK_sum": float(dx.sum())}))
"""
COMMAND = ["solve", "--rho", "2", "2", "2", "--m", str(0.02 / 9.81), "--json"]


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(cmd, env) -> dict:
    """Wall and CPU seconds of one process (CPU time shows the cost on a machine shared with others)."""
    t, c = time.perf_counter(), _cpu()
    subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    return {"wall_s": time.perf_counter() - t, "cpu_s": _cpu() - c}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()
    run = subprocess.run([sys.executable, "-c", FIRST_CALL], capture_output=True, text=True, check=True)
    first = json.loads(run.stdout.strip().splitlines()[-1])
    gradient = {}
    for mode in ("callback", "traced"):
        env = dict(os.environ, TENSEJAX_NO_CACHE="1")
        cmd = [sys.executable, "-c", GRADIENT, mode]
        run = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
        gradient[mode] = json.loads(run.stdout.strip().splitlines()[-1])
    cli = [sys.executable, "-c", "import sys; from tensejax.cli import main; sys.exit(main())", *COMMAND]
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TENSEJAX_CACHE_DIR=cache)
        e2e = {
            "no_cache": _timed(cli, dict(env, TENSEJAX_NO_CACHE="1")),
            "cold_cache": _timed(cli, env),
            "warm_cache": _timed(cli, env),
            "import_only": _timed([sys.executable, "-c", "import tensejax.cli, tensejax"], env),
        }
    result = {
        "benchmark": "first-call compile and `tensejax " + " ".join(COMMAND) + "` end to end",
        "machine": machine(),
        "first_call": first,
        "cli_end_to_end": e2e,
        "jacfwd_of_solve": gradient,
        "targets": {"first_call_s": 5.0, "cli_warm_cache_s": 2.0, "cli_no_cache_s": 6.0},
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
