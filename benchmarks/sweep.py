"""Streamed sweep (``tensejax.sweep``) of about N points: wall time, throughput and peak memory.

Peak resident memory is sampled every 20 ms from /proc/self/status (VmRSS, and RssAnon: memory that is
not a file's page cache) by a thread, and read at the end from ``ru_maxrss``; RSS is also recorded after
the first chunk (program compiled, or loaded from the CLI's persistent cache) so that what grows with
N is visible. Grid: the cube
[rho-lo, rho-hi]^3 with side ceil(N^(1/3)), loaded (m g = 0.02 K) as in scaling.py. ``--load`` also
assembles the results memory-mapped (``tensejax.sweep.load(mmap=True)``) and reports that phase apart.

    python benchmarks/sweep.py --n 1000000 --out sweep.json
"""

from __future__ import annotations

import argparse
import math
import resource
import shutil
import tempfile
import threading
import time
from pathlib import Path

from report import emit, machine  # benchmarks/report.py, beside this script


def _status() -> dict[str, float]:
    """VmRSS and RssAnon of this process in MiB."""
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "RssAnon"):
            out[key] = int(value.split()[0]) / 1024
    return out


class Sampler(threading.Thread):
    """Largest VmRSS and RssAnon seen since the last ``reset``."""

    def __init__(self, period: float = 0.02):
        super().__init__(daemon=True)
        self.period, self.peak, self.stop = period, {}, threading.Event()

    def reset(self) -> None:
        self.peak = _status()

    def run(self) -> None:
        while not self.stop.is_set():
            for k, v in _status().items():
                self.peak[k] = max(self.peak.get(k, 0.0), v)
            time.sleep(self.period)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="about this many points (default 1e5)")
    ap.add_argument("--chunk", type=int, default=4096, help="points per chunk file (default 4096)")
    ap.add_argument("--rho-range", type=float, nargs=2, default=[1.8, 2.4], metavar=("LO", "HI"))
    ap.add_argument("--dir", help="sweep folder (default: a temporary one, removed at the end)")
    ap.add_argument("--load", action="store_true", help="also time load(mmap=True) into DIR/arrays")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()

    sampler = Sampler()
    sampler.reset()
    sampler.start()
    import numpy as np

    import tensejax
    from tensejax import sweep as sw
    from tensejax.engine.cache import enable_persistent_cache

    cache = enable_persistent_cache()  # as the CLI: a second run loads the compiled chunk program

    side = math.ceil(args.n ** (1 / 3) - 1e-9)
    grid = sw.grid([(*args.rho_range, side)] * 3, ("rho1", "rho2", "rho3"))
    solver = sw.pups3(tensejax.Params(m=0.02 / 9.81))
    folder = Path(args.dir or tempfile.mkdtemp(prefix="tensejax-sweep-"))
    shutil.rmtree(folder, ignore_errors=True)
    rss_import = _status()["VmRSS"]
    first: dict = {}

    def progress(_: int) -> None:
        if not first:
            first.update(t=time.perf_counter(), rss=_status()["VmRSS"])

    t0 = time.perf_counter()
    summary = sw.sweep(folder, grid, solver, chunk=args.chunk, progress=progress)
    t1 = time.perf_counter()
    sweep_peak = dict(sampler.peak)
    disk = sum(p.stat().st_size for p in folder.iterdir() if p.is_file())
    result = {
        "benchmark": "streamed sweep of tensejax.solve (tensejax.sweep), m g = 0.02 K, float64",
        "machine": machine(),
        "compilation_cache": cache,
        "points": grid.size,
        "chunk": summary["chunk"],
        "chunks": summary["chunks"],
        "statuses": summary["statuses"],
        "seconds": t1 - t0,
        "first_chunk_s": first["t"] - t0,
        "points_per_s_after_first_chunk": (grid.size - summary["chunk"]) / max(t1 - first["t"], 1e-9),
        "disk_mb": disk / 2**20,
        "rss_mb_after_import": rss_import,
        "rss_mb_after_first_chunk": first["rss"],
        "peak_vmrss_mb": sweep_peak["VmRSS"],
        "peak_rssanon_mb": sweep_peak["RssAnon"],
        "ru_maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if args.load:
        sampler.reset()
        t2 = time.perf_counter()
        arrays = sw.load(folder, mmap=True)
        converged = int(np.sum(arrays["status"] == tensejax.Status.CONVERGED))
        result["load_mmap"] = {
            "seconds": time.perf_counter() - t2,
            "peak_vmrss_mb": sampler.peak["VmRSS"],
            "peak_rssanon_mb": sampler.peak["RssAnon"],
            "converged": converged,
        }
        del arrays
    sampler.stop.set()
    if not args.dir:
        shutil.rmtree(folder)
    emit(result, args.out)


if __name__ == "__main__":
    main()
