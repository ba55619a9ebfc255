"""Time the Cartesian-workspace volume and the loaded workspace against plain NumPy / SciPy peers.

    python benchmarks/workspace.py [--spacing 0.3] [--peer-points 48] [--out FILE]

Volume: tensejax slice sum (Sec. 4.6, dz = 0.01, chords exact in y) and its Monte Carlo check, against a
NumPy loop over the same slices counting a 2-D grid of cells. Loaded workspace (gravity m g = 0.0196 K):
batched ``tensejax.inverse`` against a per-point ``scipy.optimize.root`` on the same KKT equations (Eqs. 14
and 16), full load at once from the same closed-form warm start, on points where tensejax found a stable
equilibrium. Prints JSON; times are warm (after a compile run), best of the repeats.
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
from tensejax import Params, Status
from tensejax import workspace as ws
from tensejax.engine.kkt import kkt_residual, multipliers
from tensejax.models import pups3


def best_of(fn, repeat=2):
    fn()  # compile / warm up
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def numpy_slice_volume(r: ws.Range, dz: float, n: int) -> float:
    """Peer: for each slice a Python-loop step, an n x n NumPy grid of cell centres tested against the three
    shells of Eqs. 26-28; area = inside cells * cell area."""
    box = ws.bounds(r)
    c = np.asarray(ws.shell_centres(r.L))
    hx, hy = (box[0, 1] - box[0, 0]) / n, (box[1, 1] - box[1, 0]) / n
    X, Y = np.meshgrid(box[0, 0] + hx * (np.arange(n) + 0.5), box[1, 0] + hy * (np.arange(n) + 0.5))
    total = 0.0
    for z in dz * (np.arange(int(np.ceil(r.rho_max / dz))) + 0.5):
        ok = np.ones_like(X, dtype=bool)
        for cx, cy, _ in c:
            d2 = (X - cx) ** 2 + (Y - cy) ** 2 + z**2
            ok &= (d2 >= r.rho_min**2) & (d2 <= r.rho_max**2)
        total += ok.sum() * hx * hy * dz
    return total


def scipy_inverse(points, params):
    """Peer: one ``scipy.optimize.root`` (hybr, analytic Jacobian) per point on F(z) = 0, z = (q, lambda, rho)."""
    loads = pups3.zero_loads()
    residual = jax.jit(lambda z, x: kkt_residual(pups3.MODEL, True, z, (x, params, loads)))
    jacobian = jax.jit(jax.jacfwd(lambda z, x: kkt_residual(pups3.MODEL, True, z, (x, params, loads))))

    def F(z, x):
        return np.asarray(residual(z, x))

    def J(z, x):
        return np.asarray(jacobian(z, x))

    p0, l0 = pups3.reference(params, loads)

    def start(x):
        u0, _ = pups3.inverse_warm_start(x, params)
        q0, _ = pups3.warm_start(u0, params)
        return jnp.concatenate([q0, multipliers(pups3.MODEL, q0, u0, p0, l0), u0])

    start = jax.jit(start)
    out = []
    for x in points:
        x = jnp.asarray(x)
        sol = scipy.optimize.root(F, np.asarray(start(x)), args=(x,), jac=J)
        out.append(sol.x[-3:] if sol.success else np.full(3, np.nan))
    return np.array(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--spacing", type=float, default=0.3, help="loaded-workspace grid spacing")
    ap.add_argument("--peer-points", type=int, default=48, help="points solved by the SciPy peer")
    ap.add_argument("--out")
    args = ap.parse_args()
    r = ws.Range()
    res = {"machine": machine()}

    t_slices, v = best_of(lambda: ws.volume(r, dz=0.01)["volume"])
    t_mc, mc = best_of(lambda: ws.volume_monte_carlo(r, n=4_000_000))
    t_np, v_np = best_of(lambda: numpy_slice_volume(r, dz=0.01, n=1000), repeat=1)
    res["volume"] = {
        "tensejax_slices": {"volume": v, "seconds": t_slices, "dz": 0.01, "areas": "exact (boundary arcs)"},
        "tensejax_monte_carlo": {"volume": mc["volume"], "stderr": mc["stderr"], "seconds": t_mc, "samples": 4_000_000},
        "numpy_grid_loop": {"volume": v_np, "seconds": t_np, "dz": 0.01, "grid": "1000 x 1000 per slice"},
        "speedup_slices_vs_numpy": t_np / t_slices,
    }

    params = Params(m=0.002)  # m g = 0.0196 K
    n_chunks = ws.loaded_chunks(r, args.spacing)
    t_loaded, lw = best_of(lambda: ws.loaded_workspace(r, params, spacing=args.spacing), repeat=1)
    pts = lw["points"].reshape(-1, 3)[lw["inside"].ravel()][: args.peer_points]  # stable at full load
    rho_tj = np.asarray(tensejax.inverse(pts, params).rho)
    t_peer, rho_sp = best_of(lambda: scipy_inverse(pts, params), repeat=1)
    ok = np.all(np.isfinite(rho_sp), axis=1) & np.all(np.isfinite(rho_tj), axis=1)
    codes, counts = np.unique(lw["status"], return_counts=True)
    res["loaded_workspace"] = {
        "gravity_mg_over_K": 0.002 * 9.81,
        "spacing": args.spacing,
        "solved_points": lw["solved"],
        "chunks_of_256": n_chunks,
        "seconds": t_loaded,
        "seconds_per_point": t_loaded / lw["solved"],
        "volume": lw["volume"],
        "unloaded_volume_same_grid": lw["unloaded_volume_same_grid"],
        "statuses": {Status(int(c)).name: int(k) for c, k in zip(codes, counts, strict=True)},
        "scipy_root_peer": {
            "points": len(pts),
            "seconds_per_point": t_peer / len(pts),
            "converged": int(ok.sum()),
            "max_rho_difference": float(np.max(np.abs(rho_sp[ok] - rho_tj[ok]))) if ok.any() else None,
        },
        "speedup_per_point_vs_scipy": (t_peer / len(pts)) / (t_loaded / lw["solved"]),
    }
    emit(res, args.out)


if __name__ == "__main__":
    main()
