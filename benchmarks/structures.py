"""Throughput of the 3-PUPS from its description (tensejax.tensegrity, the nodal model) beside the hand
model (tensejax.solve) in the same run, on the conditions of benchmarks/equilibrium.py: loaded direct
solves (m g = 0.02 K) at the actuator lengths of random poses z = 2, |x|, |y| < 0.5 (Eqs. 26-28).

The hand model starts from the closed form at each point; the description has no closed form: each
point follows the path of its inputs (and gravity) from the equilibrium at its anchor, the nearest node of
a lattice through the reference rho = (2, 2, 2) (``tensegrity.starts``; the anchors are solved first, from
the reference). For comparison the same batch also runs with every point starting at the reference
(``anchor_spacing=None``, the straight path).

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


def timed(fns, repeat):
    """Each of ``fns``: its output, its best time over ``repeat`` calls and its first call. The calls
    alternate between the functions, so that a slow spell of the machine falls on all of them."""
    out, best, first = [None] * len(fns), [np.inf] * len(fns), [0.0] * len(fns)
    for r in range(repeat + 1):
        for i, fn in enumerate(fns):
            t = time.perf_counter()
            out[i] = jax.block_until_ready(fn())
            dt = time.perf_counter() - t
            if r == 0:
                first[i] = dt
            else:
                best[i] = min(best[i], dt)
    return out, best, first


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out")
    a = ap.parse_args()
    rho = inputs(a.n)
    m = MG / tj.Params().g
    t = tensegrity.prepare(pathlib.Path(tj.__file__).parent / "structures" / "examples" / "pups3.json")
    heavy = np.array([n[0] in "AC" for n in t.structure.node_names], dtype=float)
    params = t.params._replace(mass=m * heavy)
    runs = (
        lambda: tj.solve(rho, tj.Params(m=m)),
        lambda: tensegrity.solve(t, rho, params=params),
        lambda: tensegrity.solve(t, rho, params=params, anchor_spacing=None),
    )
    (hand, ours, straight), (t_hand, t_ours, t_straight), (c_hand, c_ours, _) = timed(runs, a.repeat)
    its = lambda e: np.asarray(e.iterations if hasattr(e, "iterations") else e.equilibrium.iterations)  # noqa: E731
    both = (np.asarray(hand.status) == 0) & (np.asarray(ours.status) == 0)
    emit(
        {
            "benchmark": "structures",
            "machine": machine(),
            "n": a.n,
            "hand_model_per_s": a.n / t_hand,
            "description_per_s": a.n / t_ours,
            "ratio_description_to_hand": t_hand / t_ours,
            "straight_path_per_s": a.n / t_straight,
            "ratio_straight_to_hand": t_hand / t_straight,
            "iterations_mean_max": {
                k: [float(its(e).mean()), int(its(e).max())]
                for k, e in (("hand_model", hand), ("description", ours), ("straight_path", straight))
            },
            "first_call_s": {"hand_model": c_hand, "description": c_ours},
            "converged": {
                "hand_model": int(np.sum(np.asarray(hand.status) == 0)),
                "description": int(np.sum(np.asarray(ours.status) == 0)),
            },
            "same_status_fraction": float(np.mean(np.asarray(hand.status) == np.asarray(ours.status))),
            "max_x_difference": float(np.max(np.abs(np.asarray(hand.x) - np.asarray(ours.output))[both])),
            "max_x_difference_anchored_straight": float(
                np.max(np.abs(np.asarray(straight.output) - np.asarray(ours.output))[both])
            ),
            "max_residual": float(np.nanmax(np.asarray(ours.residual))),
        },
        a.out,
    )


if __name__ == "__main__":
    main()
