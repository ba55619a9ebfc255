"""Does the actuator-range grid of the smallest-stiffness objective change the optimum? The same weighted
problems (tensejax.tradeoff) solved with n = 3 and n = 4 points per side (27 and 64 equilibria per design),
then each optimum re-evaluated on the finer grid.

    python benchmarks/pareto_grid.py [--weights 0.3 0.5 0.7] [--grids 3 4] [--steps 40] [--out FILE]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from report import emit, machine  # benchmarks/report.py, beside this script

from tensejax import front, tradeoff


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", type=float, nargs="+", default=[0.3, 0.5, 0.7])
    ap.add_argument("--grids", type=int, nargs="+", default=[3, 4])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()
    out = {"machine": machine()}
    finest = tradeoff.Setup(grid=max(args.grids))
    for n in args.grids:
        t = time.perf_counter()
        r = front.pareto(args.weights, steps=args.steps, setup=tradeoff.Setup(grid=n))
        x = np.array([list(d["variables"].values()) for d in r["designs"]])
        on_finest = front.verify(x, finest, tradeoff.Limits())
        out[f"grid_{n}"] = {
            "seconds": time.perf_counter() - t,
            "designs": [
                {
                    "weight": d["weight"],
                    "variables": d["variables"],
                    "usable_volume": d["verification"]["usable_volume"],
                    "min_stiffness": d["verification"]["min_stiffness"],
                    f"min_stiffness_on_grid_{finest.grid}": f["min_stiffness"],
                }
                for d, f in zip(r["designs"], on_finest, strict=True)
            ],
        }
    emit(out, args.out)


if __name__ == "__main__":
    main()
