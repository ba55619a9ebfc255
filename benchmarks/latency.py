"""Latency of one equilibrium at a time: tensejax.solve on 1, 16, 256 and 4096 loaded 3-PUPS points, eager and
jitted, beside optimistix.Newton jitted on one point (the same KKT residual, Eq. 14, and the same warm start, the
closed-form unloaded equilibrium of Sec. 4.1), a solve from the previous equilibrium
(``tj.solve(rho, p, start=previous)``) and a tracking step along a smooth path of 1,000 actuator lengths
(``tj.track``), in one process. Medians of ``--repeat`` calls after a warm-up.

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
    one, first = tj.jit(lambda r: tj.solve(r, params).x), rho[:1]
    res["solve_1_jit_ms"] = median_ms(lambda: one(first), args.repeat)

    import optimistix as optx

    solver = optx.Newton(rtol=1e-12, atol=1e-12)

    @jax.jit
    def newton(r):
        sol = optx.root_find(lambda z, r: residual(z, r, params), solver, warm_start(r, params), r, max_steps=64,
                             throw=False)  # fmt: skip
        return sol.value

    res["optimistix_1_jit_ms"] = median_ms(lambda: newton(first[0]), args.repeat)
    # a smooth path of actuator lengths: 1,000 steps of 2e-4 (times 1, -0.5, 0.25) from (2, 2, 2)
    path = 2.0 + 2e-4 * np.arange(1000)[:, None] * np.array([1.0, -0.5, 0.25])
    previous = tj.solve(path[0], params)
    res["solve_1_from_previous_eager_ms"] = median_ms(lambda: tj.solve(path[1], params, start=previous).x,
                                                      args.repeat)  # fmt: skip
    res["track_1000_ms"] = median_ms(lambda: tj.track(path, params).x, 3)
    res["track_step_ms"] = res["track_1000_ms"] / len(path)
    tracked, separate = tj.track(path, params), tj.solve(path, params)
    res["track_vs_separate_max_dx"] = float(np.max(np.abs(np.asarray(tracked.x) - np.asarray(separate.x))))
    from tensejax import tensegrity

    structure = tensegrity.prepare("kenner4")  # 16 members
    force = np.zeros((8, 3))
    force[4] = [0.0, 0.0, -0.1]
    jitted = tj.jit(lambda f: tensegrity.solve(structure, loads=f).nodes)
    res["structure_kenner4_1_jit_ms"] = median_ms(lambda: jitted(force), args.repeat)
    res["structure_kenner4_1_eager_ms"] = median_ms(lambda: tensegrity.solve(structure, loads=force).nodes,
                                                    args.repeat)  # fmt: skip
    res["solve_1_jit_over_optimistix"] = res["solve_1_jit_ms"] / res["optimistix_1_jit_ms"]
    emit({"machine": machine(), "latency": res}, args.out)


if __name__ == "__main__":
    main()
