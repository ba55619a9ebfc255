"""Throughput of loaded direct solves (m g = 0.02 K): tensejax.solve vs optimistix.Newton vmapped vs
scipy.optimize.root per point, on the same inputs, the same KKT residual (Eq. 14) and the same warm start
(the closed-form unloaded equilibrium of Sec. 4.1).

Inputs: actuator lengths of n random poses in the Cartesian region of Fig. 6 (z = 2, |x|, |y| < 0.5),
by the closed-form inverse (Eqs. 26-28). optimistix has no continuation: it runs Newton on the fully
loaded problem from the warm start, as one jitted program over the batch (its chunks one after another;
its LU is LAPACK's, whose custom calls hang concurrent runs of the XLA:CPU runtime, so it cannot run
chunks at once as tensejax does, ``tensejax.engine.batch.RUNNERS``). SciPy runs on a subset; its per-point time
is extrapolated.

    python benchmarks/equilibrium.py [--n 16384] [--scipy-n 200] [--repeat 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from report import emit, machine  # benchmarks/report.py, beside this script

import tensejax as tj
from tensejax import closed
from tensejax.engine.batch import DEFAULT_CHUNK, map_batched
from tensejax.engine.kkt import kkt_residual, multipliers
from tensejax.models.pups3 import MODEL, Params, zero_loads

MG = 0.02  # m g in units of K


def inputs(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n), np.full(n, 2.0)])
    return np.asarray(jax.vmap(closed.inverse, (0, None))(jnp.array(x), Params().L))


def residual(z, rho, params):
    """The KKT residual of the fully loaded direct problem at one point."""
    return kkt_residual(MODEL, False, z, (rho, params, zero_loads()))


def warm_start(rho, params):
    """tensejax's own reference start: closed-form q and least-squares multipliers, unloaded."""
    p0, l0 = MODEL.reference(params, zero_loads())
    q0, _ = MODEL.warm_start(rho, params)
    return jnp.concatenate([q0, multipliers(MODEL, q0, rho, p0, l0)])


@partial(jax.jit, static_argnames="chunk")
def optimistix_solve(rho, params, chunk=DEFAULT_CHUNK):
    import optimistix as optx

    solver = optx.Newton(rtol=1e-12, atol=1e-12)

    def one(r):
        sol = optx.root_find(
            lambda z, r: residual(z, r, params), solver, warm_start(r, params), r, max_steps=64, throw=False
        )
        return sol.value, sol.result == optx.RESULTS.successful

    return map_batched(one, (rho,), rho.shape[:-1], chunk)


def max_residual(z, rho, params):
    return jnp.max(jnp.abs(jax.vmap(residual, (0, 0, None))(z, rho, params)), axis=1)


def timed(fn, repeat):
    fn()  # compile
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return out, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16384)
    ap.add_argument("--scipy-n", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out")
    args = ap.parse_args()

    import scipy.optimize

    params = Params(m=MG / Params().g)
    rho = jnp.array(inputs(args.n))
    res = {"n": args.n, "m_g_over_K": MG, "inputs": "rho = closed.inverse(x), x uniform in |x|,|y| < 0.5, z = 2"}

    e, t_tj = timed(lambda: tj.solve(rho, params), args.repeat)
    status = np.asarray(e.status)
    ok = status == tj.Status.CONVERGED
    z = jnp.concatenate([e.q, e.lam], axis=1)
    r_tj = np.asarray(max_residual(z, rho, params))
    res["tensejax"] = {
        "seconds": t_tj,
        "equilibria_per_s": args.n / t_tj,
        "status_counts": {tj.Status(int(s)).name.lower(): int(np.sum(status == s)) for s in np.unique(status)},
        "max_residual_converged": float(r_tj[ok].max()),
        "residual_ok": bool(np.all(r_tj[ok] <= 1e-10)),
        "mean_iterations": float(np.mean(np.asarray(e.iterations))),
    }

    (zo, succ), t_ox = timed(lambda: optimistix_solve(rho, params), args.repeat)
    r_ox = np.asarray(max_residual(zo, rho, params))
    xo = np.asarray(jax.vmap(MODEL.output, (0, 0, None))(zo[:, :9], rho, params))
    good = np.asarray(succ) & (r_ox <= 1e-10)
    same = good & ok & np.all(np.abs(xo - np.asarray(e.x)) < 1e-8, axis=1)
    res["optimistix"] = {
        "seconds": t_ox,
        "equilibria_per_s": args.n / t_ox,
        "successful": int(np.sum(np.asarray(succ))),
        "residual_le_1e-10": int(np.sum(good)),
        "same_equilibrium_as_tensejax": int(np.sum(same)),
    }

    fun = jax.jit(residual)
    jac = jax.jit(jax.jacfwd(residual))
    z0 = jax.jit(jax.vmap(warm_start, (0, None)))(rho[: args.scipy_n], params)
    fun(z0[0], rho[0], params), jac(z0[0], rho[0], params)  # compile
    t = time.perf_counter()
    sols = [
        scipy.optimize.root(
            lambda z, r=r: np.asarray(fun(z, r, params)),
            np.asarray(z0[i]),
            jac=lambda z, r=r: np.asarray(jac(z, r, params)),
            method="hybr",
            options={"xtol": 1e-13},
        )
        for i, r in enumerate(rho[: args.scipy_n])
    ]
    t_sp = (time.perf_counter() - t) / args.scipy_n
    zs = jnp.array(np.stack([s.x for s in sols]))
    r_sp = np.asarray(max_residual(zs, rho[: args.scipy_n], params))
    res["scipy_root"] = {
        "points_timed": args.scipy_n,
        "seconds_per_point": t_sp,
        "equilibria_per_s": 1.0 / t_sp,
        "extrapolated_seconds_for_n": t_sp * args.n,
        "residual_le_1e-10": int(np.sum(r_sp <= 1e-10)),
    }
    res["ratios"] = {
        "tensejax_over_optimistix": t_ox / t_tj,
        "tensejax_over_scipy": t_sp * args.n / t_tj,
    }
    res["machine"] = machine()
    emit(res, args.out)


if __name__ == "__main__":
    main()
