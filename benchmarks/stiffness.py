"""Stiffness map at z = 2 (Fig. 6): exact linearisation vs the paper's finite differences, in one run.

Both methods start from the same inverse statics on an n x n grid; the exact one then linearises
the KKT system once per point, the paper's method (Sec. 3.4, Eq. 18) solves 19 more equilibria per
point (the unloaded one and +-df on every node and axis, df = K/1000). Reports wall times (after a
warm-up call that compiles both: the first whole map, which also compiles the small eager programs of
its last chunk's shape, and a second one), the second maps' ratio, the time of the stiffness step alone, and the
finite-difference error against the exact values inside the workspace.

    python benchmarks/stiffness.py [--n 101] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np
from report import emit, machine  # benchmarks/report.py, beside this script

from tensejax import Params, inverse, stiffness


def timed(fn):
    t = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=101, help="grid points per side (default 101)")
    ap.add_argument("--z", type=float, default=2.0)
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()
    params = Params()
    run = lambda method: stiffness.stiffness_map(args.z, args.n, params=params, method=method)  # noqa: E731

    stiffness.stiffness_map(args.z, 3, params=params, method="exact")  # compile (one chunk shape)
    stiffness.stiffness_map(args.z, 3, params=params, method="fd")
    # the first whole map also compiles the small eager programs of its last, partial, chunk's shape
    (exact, t_exact_first), (fd, t_fd_first) = timed(lambda: run("exact")), timed(lambda: run("fd"))
    t_exact, t_fd = timed(lambda: run("exact"))[1], timed(lambda: run("fd"))[1]

    print(f"maps: exact {t_exact:.2f} s, fd {t_fd:.2f} s", file=sys.stderr)

    # the stiffness step alone, from the same converged equilibria (one chunk of points inside)
    X, Y = np.meshgrid(exact.x, exact.y)
    x = np.stack([X, Y, np.full_like(X, args.z)], -1)[exact.inside][: stiffness.MAP_CHUNK]
    eq = inverse(x, params)
    rho = eq.rho
    stiffness.compliance_at(eq, params)  # compile
    stiffness.fd_stiffness(rho, params)
    _, t_step_exact = timed(lambda: stiffness.compliance_at(eq, params).full)
    _, t_step_fd = timed(lambda: stiffness.fd_stiffness(rho, params).full)

    inside = exact.inside & fd.inside
    err = np.abs(fd.stiffness[inside] / exact.stiffness[inside] - 1.0)
    result = {
        "grid": [args.n, args.n],
        "z": args.z,
        "points_inside": int(exact.inside.sum()),
        "points_inside_fd": int(fd.inside.sum()),
        "map_seconds": {"exact": t_exact, "fd_paper": t_fd},
        "first_map_seconds": {"exact": t_exact_first, "fd_paper": t_fd_first},
        "map_time_ratio_fd_over_exact": t_fd / t_exact,
        "stiffness_step_seconds_per_point": {
            "exact": t_step_exact / stiffness.MAP_CHUNK,
            "fd_paper": t_step_fd / stiffness.MAP_CHUNK,
        },
        "stiffness_step_ratio": t_step_fd / t_step_exact,
        "fd_relative_error_at_df_K_over_1000": {
            "max": [float(v) for v in err.max(axis=0)],
            "median": [float(v) for v in np.median(err, axis=0)],
            "axes": ["x", "y", "z"],
        },
        "machine": machine(),
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
