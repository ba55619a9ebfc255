"""Scaling of ``tensejax.solve`` with the number of points: time, peak memory, time per point.

Each N runs in a fresh subprocess, so its peak resident memory (``ru_maxrss``, which sees XLA's
allocations, unlike tracemalloc) belongs to that N alone. Loaded problem: m g = 0.02 K, actuator
lengths uniform in ``--rho-range``. Compilation is timed apart (ahead-of-time ``lower().compile()``).

    python benchmarks/scaling.py --sizes 100 1000 10000 --out scaling.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from report import emit, machine  # benchmarks/report.py, beside this script

CHILD = """
import json, resource, sys, time
import jax, numpy as np, tensejax
from tensejax.engine.batch import DEFAULT_CHUNK
n, lo, hi, chunk = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]) or DEFAULT_CHUNK
rho = np.random.default_rng(0).uniform(lo, hi, (n, 3))
params = tensejax.Params(m=0.02 / 9.81)
t0 = time.perf_counter()
jax.block_until_ready(tensejax.solve(rho[:1], params, chunk=chunk))  # compiles the one program of `chunk` points
t1 = time.perf_counter()
e = jax.block_until_ready(tensejax.solve(rho, params, chunk=chunk))
t2 = time.perf_counter()
status = np.asarray(e.status)
print(json.dumps({
    "n": n, "chunk": chunk, "compile_s": t1 - t0, "solve_s": t2 - t1, "us_per_point": 1e6 * (t2 - t1) / n,
    "points_per_s": n / (t2 - t1), "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "converged": float(np.mean(status == tensejax.Status.CONVERGED)),
    "fold": float(np.mean(status == tensejax.Status.FOLD)),
    "max_iterations": int(np.max(np.asarray(e.iterations))),
}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10_000, 100_000, 1_000_000])
    ap.add_argument("--rho-range", type=float, nargs=2, default=[1.8, 2.4], metavar=("LO", "HI"))
    ap.add_argument("--chunk", type=int, default=0, help="points per vmapped chunk (0: the library default)")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()
    rows = []
    for n in args.sizes:
        cmd = [sys.executable, "-c", CHILD, str(n), *map(str, args.rho_range), str(args.chunk)]
        run = subprocess.run(cmd, capture_output=True, text=True, check=True)
        rows.append(json.loads(run.stdout.strip().splitlines()[-1]))
        print(json.dumps(rows[-1]), file=sys.stderr)
    result = {
        "benchmark": "scaling of tensejax.solve, m g = 0.02 K, float64",
        "rho_range": args.rho_range,
        "machine": machine(),
        "rows": rows,
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
