"""Throughput of the 3-PUPS from its description (tensejax.tensegrity, the nodal model) beside the hand
model (tensejax.solve) in the same run, on the conditions of benchmarks/equilibrium.py: loaded direct
solves (m g = 0.02 K) at the actuator lengths of random poses z = 2, |x|, |y| < 0.5 (Eqs. 26-28).

The hand model starts from the closed form at each point; the description has no closed form and
follows the straight input path from its reference equilibrium (rho = 2, 2, 2) to each point, then
ramps gravity: two continuations per point instead of one.

    python benchmarks/structures.py [--n 10000] [--repeat 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import pathlib
import time

import jax
import numpy as np
from equilibrium import MG, inputs  # benchmarks/equilibrium.py, beside this script
from report import emit, machine

import tensejax as tj
from tensejax import tensegrity


def timed(fn, repeat):
    t = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return out, best, first


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out")
    a = ap.parse_args()
    rho = inputs(a.n)
    m = MG / tj.Params().g
    t = tensegrity.prepare(pathlib.Path(tj.__file__).parent / "examples" / "pups3.json")
    heavy = np.array([n[0] in "AC" for n in t.structure.node_names], dtype=float)
    params = t.params._replace(mass=m * heavy)
    hand, t_hand, c_hand = timed(lambda: tj.solve(rho, tj.Params(m=m)), a.repeat)
    ours, t_ours, c_ours = timed(lambda: tensegrity.solve(t, rho, params=params), a.repeat)
    both = (np.asarray(hand.status) == 0) & (np.asarray(ours.status) == 0)
    emit(
        {
            "benchmark": "structures",
            "machine": machine(),
            "n": a.n,
            "hand_model_per_s": a.n / t_hand,
            "description_per_s": a.n / t_ours,
            "ratio_description_to_hand": t_hand / t_ours,
            "first_call_s": {"hand_model": c_hand, "description": c_ours},
            "converged": {
                "hand_model": int(np.sum(np.asarray(hand.status) == 0)),
                "description": int(np.sum(np.asarray(ours.status) == 0)),
            },
            "same_status_fraction": float(np.mean(np.asarray(hand.status) == np.asarray(ours.status))),
            "max_x_difference": float(np.max(np.abs(np.asarray(hand.x) - np.asarray(ours.output))[both])),
            "max_residual": float(np.nanmax(np.asarray(ours.residual))),
        },
        a.out,
    )


if __name__ == "__main__":
    main()
