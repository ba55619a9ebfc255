"""`tensejax reproduce` from a cold start (``TENSEJAX_NO_CACHE=1``: every program compiled): its two groups of
sections side by side in two processes (the default) against the peer, every section one after the other
in one process (``--jobs 1``). Each run is a fresh command; wall and CPU seconds, the largest process's peak
RSS, the seconds per section from its ``report.json``, and whether both reports hold the same rows.

    python benchmarks/reproduce.py --out reproduce.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from report import emit, machine  # benchmarks/report.py, beside this script

# runs the command given and prints the CPU seconds and the largest peak RSS (KiB) of its process tree
USAGE = """
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)
r = resource.getrusage(resource.RUSAGE_CHILDREN)
print(r.ru_utime + r.ru_stime, r.ru_maxrss)
"""


def _run(jobs: int, out: str) -> dict:
    env = dict(os.environ, TENSEJAX_NO_CACHE="1")
    cli = [sys.executable, "-c", "import sys; from tensejax.cli import main; sys.exit(main())"]
    cmd = [sys.executable, "-c", USAGE, *cli, "reproduce", "--out", out, "--jobs", str(jobs)]
    t = time.perf_counter()
    usage = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout.split()
    wall = time.perf_counter() - t
    with open(os.path.join(out, "report.json")) as f:
        report = json.load(f)
    return {
        "jobs": jobs,
        "wall_s": wall,
        "cpu_s": float(usage[0]),
        "largest_process_peak_rss_mib": int(usage[1]) / 1024,
        "section_s": report["meta"]["seconds"],
        "rows": [(r["claim"], r["verdict"]) for r in report["rows"]],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        serial = _run(1, os.path.join(folder, "serial"))
        parallel = _run(2, os.path.join(folder, "parallel"))
    result = {
        "benchmark": "TENSEJAX_NO_CACHE=1 tensejax reproduce: two processes (--jobs 2) vs one (--jobs 1)",
        "machine": machine(),
        "serial": serial,
        "parallel": parallel,
        "speedup": serial["wall_s"] / parallel["wall_s"],
        "same_rows": serial["rows"] == parallel["rows"],
        "target_s": 90.0,
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
