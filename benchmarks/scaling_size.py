"""Large structures: one loaded equilibrium of towers and nets from ~20 to 10,000 members, tensejax's sparse
solver (``tensegrity.prepare(s, solver="sparse")``) beside the peers a user would pick, each size in a process
of its own, in one run:

- JAX FDM (``jax_fdm``, its sparse force density method, compiled once by ``jax.jit``) on the nets, whose
  springs have rest length 0: a spring of stiffness k is exactly a force density q = k;
- a SciPy Newton: ``scipy.optimize.least_squares`` on the same KKT residual (written here in NumPy, springs,
  bars, loads), its Jacobian by finite differences with the known sparsity (``jac_sparsity``), from the same
  unloaded reference equilibrium;
- SciPy's sparse direct solve of the nets' linear system (the exact solution, the nets' reference).

Each structure is prepared (relaxed from its drawing) with its described loads, then solved under 1.5 times
them (nets) or under a downward load of 0.01 / stages^2 on each top-ring node (towers: a tower's buckling load
falls like the inverse square of its height; this is a few per cent of it): the
first solve (with its compilation), then the best of ``--repeat``. Reported per row: members, KKT unknowns,
prepare, first and best solve seconds, peak RSS (VmHWM), status, and the largest difference of the nodes from
tensejax's. The growth exponent of the best solve time in members is the least-squares slope of log time on
log members over 100 ... 10,000.

    python benchmarks/scaling_size.py [--sizes 20,100,300,1000,3000,10000] [--repeat 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time

import numpy as np
from report import emit, machine


def structure_of(kind: str, members: int):
    """The net (m x m grid, about 2 (m - 2)(m - 1) springs) or the 3-bar tower (9 members a stage) nearest
    ``members``."""
    from tensejax import structure

    if kind == "net":
        m = max(3, round(1 + math.sqrt(members / 2)))
        return structure.net(m, m)
    return structure.tower(max(1, round(members / 9)), 3)


def target_loads(s):
    if s.name.startswith("net"):
        return 1.5 * s.loads
    f = np.zeros_like(s.loads)
    stages = len(s.node_names) // 3 - 1
    f[-3:, 2] = -1e-2 / stages**2  # a tower's buckling load falls like 1 / height^2: a few % of it
    return f


def peak_mib() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmHWM:")) / 1024


def _best(fn, repeat):
    t = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, first, best


def worker_tensejax(kind, members, repeat):
    from tensejax import tensegrity

    s = structure_of(kind, members)
    t0 = time.perf_counter()
    t = tensegrity.prepare(s, solver="sparse")
    prepare = time.perf_counter() - t0
    f = target_loads(s)
    e, first, best = _best(lambda: tensegrity.solve(t, loads=f), repeat)
    np.save("/tmp/scaling_size_nodes.npy", np.asarray(e.nodes))
    return dict(prepare_s=prepare, first_s=first, best_s=best, status=int(e.status), unknowns=t.layout.n_z)


def _kkt_residual(s):
    """F(z) = [dU/dq + A^T lambda; phi] of the nodal model in NumPy (springs 1/2 k (l - l0)^2, tension-only ones
    slack below l0; bars and cables |d|^2 - ell^2), its coordinate map T, and the sparsity of dF/dz."""
    import scipy.sparse as sp

    from tensejax.models.arrays import node_map

    T = sp.csr_matrix(node_map(s))
    springs = [m for m in s.members if m.elastic]
    bars = [m for m in s.members if not m.elastic]
    si, sj = np.array([m.i for m in springs], int), np.array([m.j for m in springs], int)
    k, l0 = np.array([m.stiffness for m in springs]), np.array([m.rest_length for m in springs])
    taut_only = np.array([m.tension_only for m in springs], bool)
    bi, bj = np.array([m.i for m in bars], int), np.array([m.j for m in bars], int)
    ell = np.array([m.length for m in bars])
    n_q, n_b = T.shape[1], len(bars)

    def residual(z, loads):
        x = s.positions + (T @ z[:n_q]).reshape(-1, 3)
        d = x[sj] - x[si]
        length = np.linalg.norm(d, axis=1)
        stretch = length - l0
        stretch = np.where(taut_only & (stretch <= 0), 0.0, stretch)
        fs = (k * stretch / np.where(length > 0, length, 1.0))[:, None] * d  # spring pull on node j (minus on i)
        w = x[bj] - x[bi]
        fb = 2.0 * z[n_q:, None] * w
        g = -loads.copy()
        np.add.at(g, sj, fs)
        np.add.at(g, si, -fs)
        np.add.at(g, bj, fb)
        np.add.at(g, bi, -fb)
        return np.concatenate([T.T @ g.reshape(-1), np.sum(w * w, axis=1) - ell**2])

    # sparsity: node-node couplings through members, mapped to q; bars couple their multiplier with their nodes
    n = len(s.node_names)
    ends = np.concatenate([si, bi]), np.concatenate([sj, bj])
    N = sp.coo_matrix((np.ones(2 * len(ends[0])), (np.concatenate(ends), np.concatenate(ends[::-1]))), shape=(n, n))
    N = (N + sp.eye(n)).tocsr()
    X = sp.kron(N, np.ones((3, 3)))
    Hq = (abs(T.T) @ X @ abs(T)) != 0
    B = sp.coo_matrix((np.ones(2 * n_b), (np.tile(np.arange(n_b), 2), np.concatenate([bi, bj]))), shape=(n_b, n))
    Aq = (sp.kron(B, np.ones((1, 3))) @ abs(T)) != 0
    return residual, sp.bmat([[Hq, Aq.T], [Aq, None]]).astype(bool), n_q


def worker_scipy(kind, members, repeat):
    from scipy.optimize import least_squares

    from tensejax import tensegrity

    s = structure_of(kind, members)
    t = tensegrity.prepare(s, solver="sparse")  # the same reference equilibrium as tensejax's
    residual, sparsity, n_q = _kkt_residual(s)
    z0 = t.z[: n_q + len(t.layout.constraints)]
    f = target_loads(s)

    def solve():
        return least_squares(residual, z0, jac_sparsity=sparsity, args=(f,), method="trf", tr_solver="lsmr",
                             xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)  # fmt: skip

    r, first, best = _best(solve, repeat)
    x = s.positions + (tensegrity.arrays.node_map(s) @ r.x[:n_q]).reshape(-1, 3)
    np.save("/tmp/scaling_size_peer.npy", x)
    return dict(first_s=first, best_s=best, status=int(r.status), residual=float(np.max(np.abs(r.fun))))


def worker_jaxfdm(kind, members, repeat):
    import jax
    from jax_fdm.datastructures import FDNetwork
    from jax_fdm.equilibrium import EquilibriumParametersState, model_from_sparsity, structure_from_datastructure

    s = structure_of(kind, members)
    net = FDNetwork.from_nodes_and_edges(s.positions.tolist(), [(m.i, m.j) for m in s.members])
    f = target_loads(s)
    for k, (support, _) in enumerate(s.supports):
        if support == "fixed":
            net.node_support(k)
        else:
            net.node_load(k, f[k].tolist())
    for (u, v), m in zip(net.edges(), s.members, strict=True):
        net.edge_forcedensity((u, v), m.stiffness)
    model = model_from_sparsity(sparse=True, tmax=1, eta=1e-6)  # what jax_fdm.equilibrium.fdm builds
    structure = structure_from_datastructure(net, True)
    params = EquilibriumParametersState.from_datastructure(net)
    solve = jax.jit(lambda p: model(p, structure).xyz)
    x, first, best = _best(lambda: jax.block_until_ready(solve(params)), repeat)
    order = list(net.nodes())
    np.save("/tmp/scaling_size_peer.npy", np.asarray(x)[np.argsort(order)])
    return dict(first_s=first, best_s=best)


def worker_exact(kind, members, repeat):
    """SciPy's sparse direct solve of the net's linear system (rest length 0: L x = f on the free nodes)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    s = structure_of(kind, members)
    n = len(s.node_names)
    i, j = np.array([m.i for m in s.members]), np.array([m.j for m in s.members])
    k = np.array([m.stiffness for m in s.members])
    f = target_loads(s)

    def solve():
        rows, cols = np.concatenate([i, j, i, j]), np.concatenate([i, j, j, i])
        L = sp.coo_matrix((np.concatenate([k, k, -k, -k]), (rows, cols)), shape=(n, n)).tocsr()
        free = np.array([kind != "fixed" for kind, _ in s.supports])
        x = s.positions.copy()
        x[free] = spla.spsolve(L[free][:, free].tocsc(), f[free] - L[free][:, ~free] @ s.positions[~free])
        return x

    x, first, best = _best(solve, repeat)
    np.save("/tmp/scaling_size_peer.npy", x)
    return dict(first_s=first, best_s=best)


WORKERS = {"tensejax": worker_tensejax, "scipy": worker_scipy, "jax-fdm": worker_jaxfdm, "exact": worker_exact}


def run_worker(solver, kind, members, repeat):
    proc = subprocess.run([sys.executable, __file__, "--worker", solver, kind, str(members), str(repeat)],
                          capture_output=True, text=True, timeout=1800)  # fmt: skip
    if proc.returncode:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit {proc.returncode}"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def exponent(rows, solver, kind):
    pts = [(r["members"], r["best_s"]) for r in rows if r["solver"] == solver and r["kind"] == kind
           and "best_s" in r and 100 <= r["members"] <= 10_000]  # fmt: skip
    if len(pts) < 2:
        return None
    m, t = np.log(np.array(pts)).T
    return float(np.polyfit(m, t, 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="20,100,300,1000,3000,10000")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--kinds", default="net,tower")
    ap.add_argument("--scipy-max", type=int, default=3000, help="largest size the SciPy Newton runs at")
    ap.add_argument("--worker", nargs=4, metavar=("SOLVER", "KIND", "MEMBERS", "REPEAT"), help=argparse.SUPPRESS)
    ap.add_argument("--out")
    a = ap.parse_args()
    if a.worker:
        import jax

        jax.config.update("jax_enable_x64", True)
        solver, kind, members, repeat = a.worker
        r = WORKERS[solver](kind, int(members), int(repeat))
        print(json.dumps({**r, "peak_mib": peak_mib()}))
        return
    rows = []
    for kind in a.kinds.split(","):
        for size in (int(v) for v in a.sizes.split(",")):
            members = len(structure_of(kind, size).members)
            for solver in ["tensejax"] + (["jax-fdm", "exact"] if kind == "net" else []) + ["scipy"]:
                if solver == "scipy" and size > a.scipy_max:
                    continue
                r = {"kind": kind, "members": members, "solver": solver, **run_worker(solver, kind, size, a.repeat)}
                if solver != "tensejax" and "error" not in r:
                    mine, peer = np.load("/tmp/scaling_size_nodes.npy"), np.load("/tmp/scaling_size_peer.npy")
                    r["max_node_difference"] = float(np.max(np.abs(mine - peer)))
                rows.append(r)
                print(json.dumps(r), file=sys.stderr)
    exponents = {f"{solver} {kind}": exponent(rows, solver, kind) for kind in a.kinds.split(",")
                 for solver in ("tensejax", "jax-fdm", "exact", "scipy")}  # fmt: skip
    emit({"machine": machine(), "rows": rows, "growth_exponent": exponents}, a.out)


if __name__ == "__main__":
    main()
