"""Time per design step on a grid of poses: the implicit gradient (one batched solve and its pullback)
against the same gradient by central finite differences (two batched solves per design variable).

    python benchmarks/design.py [--grid 32] [--repeat 3] [--out FILE]

Prints one JSON object: seconds per step (compile excluded, reported apart), their ratio, the agreement of
the two gradients and the machine.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from report import emit, machine  # benchmarks/report.py, beside this script

from tensejax import design as D


def _timed(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return out, min(times)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=32, help="poses per side (default 32)")
    ap.add_argument("--repeat", type=int, default=3, help="timed repetitions, best kept (default 3)")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args(argv)

    p = D.problem("stiffness", grid=args.grid)
    d = D._as_design(p.initial)

    def implicit():
        value, failed, grad = D.evaluate(p, d)
        return value, [getattr(grad, k) for k in p.free]

    def value(design):
        return p.objective(D.analysis(p, design))

    def finite_differences(h=1e-4):
        v0 = value(d)
        g = []
        for k in p.free:
            x = float(getattr(d, k))
            g.append((value(d._replace(**{k: x + h})) - value(d._replace(**{k: x - h}))) / (2 * h))
        return v0, g

    t = time.perf_counter()
    jax.block_until_ready(implicit())
    compile_implicit = time.perf_counter() - t
    t = time.perf_counter()
    jax.block_until_ready(value(d))
    compile_fd = time.perf_counter() - t
    (v_imp, g_imp), t_imp = _timed(implicit, args.repeat)
    (v_fd, g_fd), t_fd = _timed(finite_differences, args.repeat)
    g_imp, g_fd = np.array([float(x) for x in g_imp]), np.array([float(x) for x in g_fd])
    result = {
        "benchmark": "design step (value and gradient of the soft-min stiffness over a pose grid)",
        "grid": f"{args.grid}x{args.grid}",
        "poses": args.grid**2,
        "variables": list(p.free),
        "seconds_per_step_implicit": t_imp,
        "seconds_per_step_finite_differences": t_fd,
        "speedup_implicit_over_fd": t_fd / t_imp,
        "compile_seconds_implicit": compile_implicit,
        "compile_seconds_value": compile_fd,
        "gradient_rel_difference": float(np.linalg.norm(g_imp - g_fd) / np.linalg.norm(g_fd)),
        "objective": float(v_imp),
        "objective_fd_run": float(v_fd),
        "failed_points": int(jnp.sum(~D.analysis(p, d).converged)),
        "repeat": args.repeat,
        "machine": machine(),
    }
    emit(result, args.out)
    return result


if __name__ == "__main__":
    main()
