"""Chunks at once: the loaded-equilibrium throughput and the Fig. 5 set's batched solve with
``tensejax.engine.batch.RUNNERS`` chunks running at a time, the settings alternating in one process (the VM's speed
drifts within minutes), and the process CPU time over wall time of each run. Every setting must give the
results of one runner bit for bit.

    python benchmarks/runners.py [--runners 1 2 4] [--rounds 3] [--n 16384] [--out FILE]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from equilibrium import MG, inputs  # benchmarks/equilibrium.py, beside this script: its loaded poses
from report import emit, machine

import tensejax as tj
from tensejax import loads
from tensejax.engine import batch


def timed(fn):
    c, t = time.process_time(), time.perf_counter()
    out = fn()
    wall = time.perf_counter() - t
    return out, wall, (time.process_time() - c) / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runners", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--n", type=int, default=16384)
    ap.add_argument("--out")
    args = ap.parse_args()

    rho = inputs(args.n)
    loaded = tj.Params(m=MG / tj.Params().g)
    _, _, d = loads.direction_grid(None, None, 72, 36)
    d = d[np.argsort(d[:, 2], kind="stable")]  # as loads.bracket orders them
    fig5 = np.tile([2.0, 2.0, 2.0], (len(d), 1))
    opts = loads.continuation_options("exact", 10.0, 1e-4)

    def equilibria():
        return np.asarray(tj.solve(rho, loaded).x)

    def fig5_solve():
        return np.asarray(tj.solve(fig5, tj.Params(), tripod=10.0 * d, options=opts).load_factor)

    batch.RUNNERS = 1
    reference = equilibria(), fig5_solve()  # compiles both programs
    rows = {
        k: {"equilibria_per_s": [], "equilibria_cpu_over_wall": [], "fig5_s": [], "fig5_cpu_over_wall": []}
        for k in args.runners
    }
    for _ in range(args.rounds):
        for k in args.runners:
            batch.RUNNERS = k
            out, wall, cpu = timed(equilibria)
            assert np.array_equal(out, reference[0]), k
            rows[k]["equilibria_per_s"].append(args.n / wall)
            rows[k]["equilibria_cpu_over_wall"].append(cpu)
            out, wall, cpu = timed(fig5_solve)
            assert np.array_equal(out, reference[1]), k
            rows[k]["fig5_s"].append(wall)
            rows[k]["fig5_cpu_over_wall"].append(cpu)
    emit({"n": args.n, "fig5_rows": len(d), "runners": rows, "machine": machine()}, args.out)


if __name__ == "__main__":
    main()
