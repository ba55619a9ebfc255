"""Latency of one equilibrium at a time: tensejax.solve on 1, 16, 256 and 4096 loaded 3-PUPS points, eager and
jitted, beside optimistix.Newton jitted on one point (the same KKT residual, Eq. 14, and the same warm start, the
closed-form unloaded equilibrium of Sec. 4.1), and a tracking step along a smooth path of actuator lengths
(``tj.solve(rho, p, start=previous)``), in one process. Medians of ``--repeat`` calls after a warm-up.

    python benchmarks/latency.py [--repeat 50] [--out FILE]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from equilibrium import MG, inputs, residual, warm_start  # benchmarks/equilibrium.py, beside this script
from report import emit, machine

import tensejax as tj
from tensejax.models.pups3 import Params


def median_ms(fn, repeat: int) -> float:
    jax.block_until_ready(fn())  # compile, warm
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--out", help="write the JSON report there as well")
    args = ap.parse_args()
    params = Params(m=MG / 9.81)
    rho = jnp.asarray(inputs(4096))
    res = {}
    for n in (1, 16, 256, 4096):
        r = rho[:n]
        res[f"solve_{n}_eager_ms"] = median_ms(lambda r=r: tj.solve(r, params).x, max(3, args.repeat // (1 + n // 64)))
    one = tj.jit(lambda r: tj.solve(r, params).x)
    res["solve_1_jit_ms"] = median_ms(lambda: one(rho[:1]), args.repeat)

    import optimistix as optx

    solver = optx.Newton(rtol=1e-12, atol=1e-12)

    @jax.jit
    def newton(r):
        sol = optx.root_find(lambda z, r: residual(z, r, params), solver, warm_start(r, params), r, max_steps=64,
                             throw=False)  # fmt: skip
        return sol.value

    res["optimistix_1_jit_ms"] = median_ms(lambda: newton(rho[0]), args.repeat)
    # a smooth path of actuator lengths: 200 steps of 1e-3 on each actuator from (2, 2, 2)
    path = 2.0 + 1e-3 * np.arange(200)[:, None] * np.array([1.0, -0.5, 0.25])
    e = tj.solve(path[0], params)
    jax.block_until_ready(e.x)
    t = time.perf_counter()
    for r in path[1:]:
        e = tj.solve(r, params, start=e)
    jax.block_until_ready(e.x)
    res["track_step_eager_ms"] = 1e3 * (time.perf_counter() - t) / (len(path) - 1)
    t = time.perf_counter()
    tracked = tj.track(path, params)
    jax.block_until_ready(tracked.x)
    res["track_path_200_ms"] = 1e3 * (time.perf_counter() - t)
    t = time.perf_counter()
    tracked = tj.track(path, params)
    jax.block_until_ready(tracked.x)
    res["track_step_ms"] = 1e3 * (time.perf_counter() - t) / len(path)
    res["solve_1_jit_over_optimistix"] = res["solve_1_jit_ms"] / res["optimistix_1_jit_ms"]
    emit({"machine": machine(), "latency": res}, args.out)


if __name__ == "__main__":
    main()
