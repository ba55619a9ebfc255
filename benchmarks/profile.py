"""Per-phase profile of a loaded direct solve (the conditions of ``equilibrium.py``: m g = 0.02 K, poses
at z = 2) and an estimate of the machine's limit.

Each phase of the solver runs alone as a program of its own, batched as the solver batches it (chunks of
256 points), on the states the solver meets: the warm start (closed-form q of Sec. 4.1 and least-squares
multipliers), one linearisation (F, the KKT matrix J = dF/dz and dF/dt, Eq. 14), the LU solve with the
first increment's 13 right-hand sides and a Newton trip's 2, one residual (a Broyden step), the
admissibility checks (taut cables, compressed actuators, pivots of the reduced Hessian, Sec. 4.8) and the
epilogue (the KKT matrix, the smallest reduced-Hessian eigenvalue by bisection, actuator forces).
Their sum weighted by how often a point needs them is set beside the whole solve.

Flops per equilibrium: XLA's cost analysis of the loop-free phases, the textbook count of the LU
(2/3 n^3 + 2 n^2 r) and of the bisection steps (a rolled loop, which the cost analysis counts once); the
float64 peak is a dense matmul measured in the same run.

    python benchmarks/profile.py [--n 4096] [--repeat 5] [--out FILE]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from equilibrium import MG, inputs, timed  # benchmarks/equilibrium.py, beside this script
from report import emit, machine

import tensejax as tj
from tensejax.engine import kkt, linalg
from tensejax.engine.batch import DEFAULT_CHUNK, map_batched
from tensejax.models.pups3 import MODEL, Params, zero_loads

N_Z = MODEL.n_q + MODEL.n_constraints  # 12 unknowns
N_REDUCED = MODEL.n_q - MODEL.n_constraints  # 6: the reduced Hessian


def phases(params):
    """The solver's phases, each a per-point function of (z, rho, J) (J the KKT matrix at z, which the
    checks reuse from the linearisation): tensejax's own code, called as the solver calls it."""
    loads = zero_loads()
    ref = MODEL.reference(params, loads)

    def theta0(rho):
        return (rho, *ref)

    def theta1(rho):
        return (rho, params, loads)

    def warm(z, rho, J):
        q0, _ = MODEL.warm_start(rho, params)
        return kkt.multipliers(MODEL, q0, rho, *ref)

    def linearise(z, rho, J):
        return kkt.linearise(MODEL, False, z, theta0(rho), theta1(rho), 1.0)

    def lu(k):
        return lambda z, rho, J: linalg.lu_solve(J, jnp.ones((N_Z, k)) * z[:, None])

    def residual(z, rho, J):
        return kkt.kkt_residual(MODEL, False, z, theta1(rho))

    def check(z, rho, J):
        return kkt.point_status(MODEL, False, True, z, theta1(rho), kkt.reduced_pivots(MODEL, J))  # the exact criterion

    def epilogue(z, rho, J):
        _, J = kkt.kkt_matrix(MODEL, False, z, theta1(rho))
        n = MODEL.n_q
        q, lam = z[:n], z[n:]
        return kkt.reduced_hessian_min_eig(J[:n, :n], J[n:, :n]), kkt.actuator_force(MODEL, q, lam, rho, params, loads)

    return {
        "warm_start": warm,
        "linearisation": linearise,
        "lu_13_rhs": lu(13),
        "lu_2_rhs": lu(2),
        "residual": residual,
        "checks": check,
        "epilogue": epilogue,
    }


def lu_flops(n: int, r: int) -> float:
    return 2.0 / 3.0 * n**3 + 2.0 * n**2 * r


def bisection_flops(n: int) -> float:
    """linalg.smallest_eigenvalue's loop: per step the midpoint (2 flops), the first pivot (1) and 3 for
    each of the n - 1 others (a_i - s - b_(i-1)^2 / d_(i-1))."""
    return linalg.BISECTIONS * (3 + 3 * (n - 1))


def peak_gflops(repeat: int) -> float:
    a = jnp.asarray(np.random.default_rng(0).standard_normal((2048, 2048)))
    matmul = jax.jit(lambda a: a @ a)
    _, t = timed(lambda: matmul(a), repeat)
    return 2 * 2048**3 / t / 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out")
    args = ap.parse_args()

    params = Params(m=MG / Params().g)
    rho = jnp.asarray(inputs(args.n))
    e, t_solve = timed(lambda: tj.solve(rho, params), args.repeat)
    ok = np.asarray(e.status) == tj.Status.CONVERGED
    z = jnp.concatenate([e.q, e.lam], axis=1)
    iterations = float(np.mean(np.asarray(e.iterations)[ok]))
    matrices = jax.vmap(lambda z, rho: kkt.kkt_matrix(MODEL, False, z, (rho, params, zero_loads()))[1])
    J = tj.jit(matrices)(z, rho)

    out, flops = {}, {}
    for name, fn in phases(params).items():
        batched = tj.jit(lambda z, rho, J, fn=fn: map_batched(fn, (z, rho, J), (args.n,), DEFAULT_CHUNK))
        out[name] = timed(lambda b=batched: b(z, rho, J), args.repeat)[1] / args.n * 1e6
        single = tj.jit(fn).lower(z[0], rho[0], J[0]).compile().cost_analysis()
        flops[name] = float(single.get("flops", 0.0))
    flops["lu_13_rhs"], flops["lu_2_rhs"] = lu_flops(N_Z, 13), lu_flops(N_Z, 2)
    flops["epilogue"] += bisection_flops(N_REDUCED)  # the bisection is one rolled loop

    # what a point that converges in the first increment costs: the warm start, the first increment
    # (linearisation at the reference, LU with 13 right-hand sides, checks, Broyden steps = residuals),
    # the accepting trip (linearisation, LU with 2, checks) and the epilogue
    weights = {
        "warm_start": 1,
        "linearisation": 2,
        "lu_13_rhs": 1,
        "lu_2_rhs": 1,
        "checks": 2,
        "residual": max(iterations, 1.0),
        "epilogue": 1,
    }
    model_us = sum(weights[k] * out[k] for k in weights)
    flops_per_eq = sum(weights[k] * flops[k] for k in weights)
    measured_us = t_solve / args.n * 1e6
    peak = peak_gflops(args.repeat)
    achieved = flops_per_eq / (measured_us * 1e-6) / 1e9
    emit(
        {
            "benchmark": "per-phase profile of tensejax.solve, loaded 3-PUPS (m g = 0.02 K)",
            "machine": machine(),
            "jax": jax.__version__,
            "n": args.n,
            "converged": int(ok.sum()),
            "mean_iterations_converged": iterations,
            "us_per_point": {k: round(v, 3) for k, v in out.items()},
            "weights_per_point": weights,
            "sum_of_phases_us": round(model_us, 2),
            "whole_solve_us": round(measured_us, 2),
            "flops": {k: round(v) for k, v in flops.items()},
            "flops_per_equilibrium": round(flops_per_eq),
            "float64_matmul_peak_gflops": round(peak, 2),
            "achieved_gflops": round(achieved, 3),
            "fraction_of_peak": achieved / peak,
            "equilibria_per_s_at_peak": peak * 1e9 / flops_per_eq,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
