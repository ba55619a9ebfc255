"""How large may Options.max_correction be? Loaded direct solves (gravity m g = 0.02 K plus a tripod
force of random direction and magnitude up to ``--f-max`` K, past the allowable limits of Sec. 3.3) with
several values; each is compared point by point with the most careful one (the smallest value), whose
continuation takes the smallest corrector moves.

A point is on the wrong branch when it is CONVERGED with its value of max_correction but the careful run
either reaches a different equilibrium (effector more than 1e-6 away) or does not reach the full load
(the branch folds before it: the larger corrector jumped past the fold onto another branch).

    python benchmarks/max_correction.py [--n 512] [--values 0.3,0.1,0.05,0.02] [--out FILE]
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np
from report import emit  # benchmarks/report.py, beside this script

import tensejax as tj
from tensejax import closed


def inputs(n: int, f_max: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n), np.full(n, 2.0)])
    rho = np.asarray(jax.vmap(closed.inverse, (0, None))(x, tj.Params().L))
    d = rng.normal(size=(n, 3))
    tripod = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.0, f_max, (n, 1))
    return rho, tripod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=512)
    ap.add_argument("--f-max", type=float, default=1.0)
    ap.add_argument("--values", default="0.3,0.1,0.05,0.02")
    ap.add_argument("--out")
    args = ap.parse_args()
    values = sorted((float(v) for v in args.values.split(",")), reverse=True)
    rho, tripod = inputs(args.n, args.f_max)
    params = tj.Params(m=0.02 / 9.81)
    runs = {}
    for v in values:
        opts = tj.Options(max_correction=v)
        t0 = time.perf_counter()
        jax.block_until_ready(tj.solve(rho, params, tripod=tripod, options=opts).x)  # compile and run
        t1 = time.perf_counter()
        e = tj.solve(rho, params, tripod=tripod, options=opts)
        jax.block_until_ready(e.x)
        runs[v] = (e, t1 - t0, time.perf_counter() - t1)
    ref = runs[values[-1]][0]
    ok_ref = np.asarray(ref.status) == tj.Status.CONVERGED
    res = {"n": args.n, "f_max": args.f_max, "reference": values[-1], "values": {}}
    for v, (e, first_s, run_s) in runs.items():
        status = np.asarray(e.status)
        ok = status == tj.Status.CONVERGED
        far = np.linalg.norm(np.asarray(e.x) - np.asarray(ref.x), axis=1) > 1e-6
        wrong = ok & (~ok_ref | far)
        res["values"][str(v)] = {
            "converged": int(ok.sum()),
            "wrong_branch": int(wrong.sum()),
            "wrong_examples": {"rho": rho[wrong][:3].tolist(), "tripod": tripod[wrong][:3].tolist()},
            "missed_vs_reference": int((ok_ref & ~ok).sum()),
            "status_counts": {tj.Status(int(s)).name.lower(): int(np.sum(status == s)) for s in np.unique(status)},
            "mean_iterations": float(np.mean(np.asarray(e.iterations))),
            "solve_seconds": run_s,
            "first_call_seconds": first_s,
        }
    emit(res, args.out)


if __name__ == "__main__":
    main()
