"""Benchmark: the allowable force set (Sec. 3.3, Fig. 5) on the full 72 x 36 grid, batched, against the
paper's procedure as a per-direction Python loop, in one run.

tensejax: ``allowable_forces`` (one batched load continuation for all directions, resolution 1e-4 K),
timed after compilation (a warm-up on a grid of the same chunk shape compiles it).
Peer: for each direction, raise ||f_T|| from 0 in steps of the resolution and solve the direct problem
at every step with SciPy's ``root`` (MINPACK hybrid Newton, warm-started from the previous step, jitted
residual and Jacobian), stopping at the first step that does not converge, jumps, slackens a cable or puts
an actuator in tension (the paper's criterion). It runs on a subset of directions; its time for the full
grid is extrapolated from the mean time per direction (reported as such). Its limits are compared with
tensejax's paper-criterion limits on the same directions.

    python benchmarks/forces.py [--subset 6] [--out FILE]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
from report import emit, machine  # benchmarks/report.py, beside this script

import tensejax
from tensejax.engine.kkt import actuator_force, kkt_residual
from tensejax.loads import MAX_CORRECTION, allowable_forces, default_grid, direction
from tensejax.models.pups3 import MODEL, Loads

RHO = jnp.array([2.0, 2.0, 2.0])
P = tensejax.Params()
RES = 1e-4


def _peer_functions():
    def loads(f):
        return Loads(jnp.zeros((3, 3)), f)

    res = jax.jit(lambda z, f: kkt_residual(MODEL, False, z, (RHO, P, loads(f))))
    jac = jax.jit(jax.jacfwd(lambda z, f: kkt_residual(MODEL, False, z, (RHO, P, loads(f)))))
    push = jax.jit(lambda z, f: actuator_force(MODEL, z[:9], z[9:], RHO, P, loads(f)))
    return res, jac, push


def peer_limit(d, z0, fns, step=RES, tol=1e-10, max_jump=MAX_CORRECTION):
    """The paper's incremental procedure in one direction d: largest ||f_T||/K reached and solves used."""
    res, jac, push = fns

    def res_np(w, f):
        return np.asarray(res(w, f))

    def jac_np(w, f):
        return np.asarray(jac(w, f))

    z, magnitude, solves = z0, 0.0, 0
    while True:
        f = jnp.asarray((magnitude + step) * d)
        sol = scipy.optimize.root(res_np, z, args=(f,), jac=jac_np, method="hybr", tol=1e-12)
        solves += 1
        ok = np.max(np.abs(np.asarray(res(sol.x, f)))) <= tol  # converged (MINPACK's own flag is too strict)
        ok = ok and np.max(np.abs(sol.x[:9] - z[:9])) <= max_jump
        ok = ok and np.all(sol.x[9:] > 0) and np.all(np.asarray(push(sol.x, f)) > 0)
        if not ok:
            return magnitude, solves
        z, magnitude = sol.x, magnitude + step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", type=int, default=6, help="directions for the per-direction peer loop")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()

    v1, v2 = default_grid(72, 36)
    n = v1.size * v2.size
    size = -(-n // -(-n // 256))  # the chunk allowable_forces uses for n directions
    out = {"machine": machine()}
    for criterion in ("exact", "paper"):
        t0 = time.perf_counter()
        allowable_forces(v1=v1[: size // 4], v2=v2[:4], criterion=criterion)  # compile the chunk shape
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        r = allowable_forces(v1=v1, v2=v2, criterion=criterion)
        out[criterion] = {
            "directions": n,
            "seconds": time.perf_counter() - t0,
            "warmup_seconds_incl_compile": compile_s,
            "max_force_range": [float(r.max_force.min()), float(r.max_force.max())],
            "reasons": {k: int(c) for k, c in zip(*np.unique(r.reason, return_counts=True), strict=True)},
        }
        if criterion == "paper":
            paper = r

    rng = np.random.default_rng(0)
    pick = rng.choice(n, size=args.subset, replace=False)
    i, j = np.unravel_index(pick, paper.max_force.shape)
    unloaded = tensejax.solve(RHO)
    z0 = np.concatenate([np.asarray(unloaded.q), np.asarray(unloaded.lam)])
    fns = _peer_functions()
    peer_limit(direction(0.0, 1.0), z0, fns, step=0.5)  # compile the peer's functions
    t0 = time.perf_counter()
    runs = [peer_limit(direction(v1[a], v2[b]), z0, fns) for a, b in zip(i, j, strict=True)]
    limits, solves = zip(*runs, strict=True)
    peer_s = time.perf_counter() - t0
    per_direction = peer_s / args.subset
    out["peer_paper_procedure"] = {
        "directions_run": args.subset,
        "seconds": peer_s,
        "seconds_per_direction": per_direction,
        "solves": int(sum(solves)),
        "extrapolated_seconds_full_grid": per_direction * n,
        "v1": v1[i].tolist(),
        "v2": v2[j].tolist(),
        "peer_max_force": list(limits),
        "tensejax_paper_max_force": paper.max_force[i, j].tolist(),
        "max_abs_difference": float(np.max(np.abs(np.asarray(limits) - paper.max_force[i, j]))),
    }
    out["speedup_vs_peer_extrapolated"] = {
        "paper_criterion": per_direction * n / out["paper"]["seconds"],
        "exact_criterion": per_direction * n / out["exact"]["seconds"],
    }
    emit(out, args.out)


if __name__ == "__main__":
    main()
