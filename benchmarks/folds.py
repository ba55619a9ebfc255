"""Batches with folding points, in one pass and in two (``Options.first_pass_trips``): random poses (the
Fig. 6 region, |x|, |y| < 0.4, z in [1.7, 2.3]) under gravity (m g = 0.02 K) and random tripod forces up
to 0.1 K, about one point in eleven folding, for the hand model (``tensejax.solve``) and the 3-PUPS from
its description (``tensegrity.solve``). The runs alternate; best of ``--repeat`` each; the results of
the two passes are compared leaf by leaf.

    python benchmarks/folds.py [--n 4096] [--repeat 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from report import emit, machine

import tensejax as tj
from tensejax import tensegrity

SQRT3 = 3.0**0.5


def batch(n: int, seed: int = 2):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n), rng.uniform(1.7, 2.3, n)])
    rho = np.asarray(jax.vmap(tj.closed.inverse, (0, None))(jnp.asarray(x), 0.5**0.5))
    f = rng.normal(size=(n, 3))
    f *= rng.uniform(0, 0.1, (n, 1)) / np.linalg.norm(f, axis=1, keepdims=True)
    return rho, f


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out")
    a = ap.parse_args()
    rho, f = batch(a.n)
    m = 0.02 / tj.Params().g
    t = tensegrity.prepare("pups3")
    loads = np.zeros((a.n,) + t.loads.shape)
    loads[:, t.structure.node("T")] = f
    springs = [mb for mb in t.structure.members if mb.type == "spring"]
    ratio = np.array([SQRT3 / 3.0 if mb.name.startswith("base") else 1.0 for mb in springs])
    heavy = np.array([name[0] in "AC" for name in t.structure.node_names], dtype=float)
    params = t.params._replace(stiffness=jnp.asarray(ratio), mass=m * jnp.asarray(heavy))
    one, two = tj.Options(first_pass_trips=0), tj.Options()
    runs = {
        ("hand_model", "one_pass"): lambda: tj.solve(rho, tj.Params(m=m), tripod=f, options=one),
        ("hand_model", "two_passes"): lambda: tj.solve(rho, tj.Params(m=m), tripod=f, options=two),
        ("description", "one_pass"): lambda: tensegrity.solve(t, rho, params=params, loads=loads, options=one),
        ("description", "two_passes"): lambda: tensegrity.solve(t, rho, params=params, loads=loads, options=two),
    }
    out = {k: jax.block_until_ready(run()) for k, run in runs.items()}  # compiles
    best = dict.fromkeys(runs, np.inf)
    for _ in range(a.repeat):
        for k, run in runs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(run())
            best[k] = min(best[k], time.perf_counter() - t0)
    result = {"benchmark": "folds", "machine": machine(), "n": a.n, "first_pass_trips": two.first_pass_trips}
    for model in ("hand_model", "description"):
        e1, e2 = out[(model, "one_pass")], out[(model, "two_passes")]
        status = np.asarray(e2.status)
        same = all(
            np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
            for x, y in zip(jax.tree.leaves(e1), jax.tree.leaves(e2), strict=True)
        )
        result[model] = {
            "one_pass_per_s": a.n / best[(model, "one_pass")],
            "two_passes_per_s": a.n / best[(model, "two_passes")],
            "speedup": best[(model, "one_pass")] / best[(model, "two_passes")],
            "statuses": {
                tj.Status(int(s)).name: int(c) for s, c in zip(*np.unique(status, return_counts=True), strict=True)
            },
            "bitwise_equal": bool(same),
        }
    emit(result, a.out)


if __name__ == "__main__":
    main()
