"""Memory of one structure's solve against its size: cable nets (``tensejax.structure.net``) of 48 to 588 free
coordinates, loaded, springs of rest length 0.

For each net: the scratch memory (``Compiled.memory_analysis().temp_size_in_bytes``) of its solve program for one
point and for 256 points (compiled, not run), per point and per squared KKT unknown; and, in a fresh process,
the peak RSS (``VmHWM`` of /proc/self/status: ``ru_maxrss`` keeps the parent's across ``exec``) of preparing
the net and solving it with default arguments, with the seconds it took. The exponent of the scratch per
point in the unknowns is fitted by least squares on log-log axes.

    python benchmarks/memory.py [--sizes 5 6 8 11 14 16] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

import numpy as np
from report import emit, machine  # benchmarks/report.py, beside this script

PROGRAM = """
import json, sys
import jax, numpy as np
from tensejax import structure, tensegrity
from tensejax.analyses import subject
from tensejax.engine import batch, continuation
m = int(sys.argv[1])
t = tensegrity.prepare(structure.net(m, m), solver="dense")  # the dense engine's memory
out = {"free_coordinates": t.layout.n_q, "kkt_unknowns": t.model.n_q + t.model.n_constraints, "bucket": list(t.bucket)}
for chunk in (1, 256):
    u0 = np.broadcast_to(np.asarray(t.inputs), (chunk, len(t.inputs)))
    u0, params, loads, _ = t.arguments(u0, None, np.broadcast_to(t.loads, (chunk,) + t.loads.shape))
    args = (u0, params, loads, *t.starts(u0, continuation.Options(), chunk, None),
            continuation.option_values(continuation.Options(), (chunk,)))
    point = batch.Point(subject.direct_point)
    compiled = batch._program.lower(point, (t.model,), args, chunk, tuple(jax.devices())).compile()
    out[f"temp_bytes_{chunk}"] = compiled.memory_analysis().temp_size_in_bytes
print(json.dumps(out))
"""
SOLVE = """
import json, sys, time
t0 = time.perf_counter()
from tensejax import structure, tensegrity
t = tensegrity.prepare(structure.net(int(sys.argv[1]), int(sys.argv[1])))
e = tensegrity.solve(t)
print(json.dumps({"status": int(e.status), "seconds": time.perf_counter() - t0,
                  "peak_rss_mib": next(int(line.split()[1]) for line in open("/proc/self/status")
                                       if line.startswith("VmHWM:")) / 1024}))
"""


def _json(code: str, *argv: str) -> dict:
    run = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, check=True)
    return json.loads(run.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 6, 8, 11, 14, 16], help="nets of m x m nodes")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()
    rows = []
    for m in args.sizes:
        row = {"net": f"{m} x {m}", **_json(PROGRAM, str(m)), **_json(SOLVE, str(m))}
        for chunk in (1, 256):
            row[f"temp_mib_per_point_{chunk}"] = row[f"temp_bytes_{chunk}"] / chunk / 2**20
            row[f"temp_floats_per_unknown2_{chunk}"] = row[f"temp_bytes_{chunk}"] / chunk / 8 / row["kkt_unknowns"] ** 2
        rows.append(row)
    n = np.log([r["kkt_unknowns"] for r in rows])
    exponents = {
        f"temp_per_point_{chunk}": float(np.polyfit(n, np.log([r[f"temp_bytes_{chunk}"] for r in rows]), 1)[0])
        for chunk in (1, 256)
    }
    emit({"benchmark": "memory of one structure's solve", "machine": machine(), "nets": rows,
          "exponent_in_kkt_unknowns": exponents}, args.out)  # fmt: skip


if __name__ == "__main__":
    main()
