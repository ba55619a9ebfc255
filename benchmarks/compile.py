"""Compile time and first calls: the 3-PUPS (``tensejax.solve``, ``tensejax solve``) and structures as data.

Every measurement runs in a fresh process.

- ``first_call``: the 3-PUPS solver's chunk program of one loaded point traced, lowered and compiled, no cache.
- ``cli_end_to_end``: ``tensejax solve --rho 2 2 2 --m 0.002 --json`` without the persistent cache
  (``TENSEJAX_NO_CACHE=1``), with an empty cache (first use) and with a filled one (every later use); peer:
  the same command's Python import alone.
- ``structure_warm``: a structure new to the process in a bucket another process has solved in (a Kenner
  4-prism with other rest lengths, drawn elsewhere), with the cache that process filled: ``prepare`` + first
  loaded ``solve``, and then the first ``jax.jacfwd`` of its output in its rest lengths.
- ``structures_in_a_loop``: 200 prisms of one bucket built with ``Builder`` and solved in one process: the
  seconds of each after the first, and the memory mappings of the process (``/proc/self/maps``).
- ``structure_cold``: Kenner-type prisms with the bottom fixed, 18 to ~1,000 members, no cache: seconds of
  tracing and of XLA compiling their one-point solve program (not run: the dense path factorises the whole
  KKT matrix, ``benchmarks/scaling_size.py`` is about running large ones).

    python benchmarks/compile.py [--out compile.json] [--skip-cold]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from report import emit, machine  # benchmarks/report.py, beside this script

FIRST_CALL = """
import json, time
t0 = time.perf_counter()
import jax, numpy as np, tensejax
from tensejax.engine import batch, continuation
from tensejax.analyses import statics, subject
t1 = time.perf_counter()
params = tensejax.Params(m=0.02 / 9.81)
rho, params, loads, _ = statics.PUPS3.arguments(np.full((1, 3), 2.0), params, (None, None))
opts = subject.solver_options(None)
args = (rho, params, loads, *statics.PUPS3.starts(rho, opts, 1, None), continuation.option_values(opts, (1,)))
shared = (statics.PUPS3.model,)
lowered = batch._program.lower(batch.Point(subject.direct_point), shared, args, 1, tuple(jax.devices()))
t2 = time.perf_counter()
compiled = lowered.compile()
t3 = time.perf_counter()
jax.block_until_ready(compiled(shared, args))
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "trace_lower_s": t2 - t1, "xla_compile_s": t3 - t2, "run_s": t4 - t3,
                  "first_call_s": t4 - t1}))
"""

# a structure of a bucket another process has compiled: prepare, first solve, first jacfwd
WARM = """
import json, sys, time
t0 = time.perf_counter()
import jax, jax.numpy as jnp, numpy as np
from tensejax import structure, tensegrity
d = structure.load("kenner4").to_dict()
for m in d["members"]:
    if m["type"] == "spring":
        m["rest_length"] = float(sys.argv[1])
d["nodes"] = {k: [float(sys.argv[2]) * v for v in p] for k, p in d["nodes"].items()}
t1 = time.perf_counter()
t = tensegrity.prepare(d)
e = tensegrity.solve(t, loads={"T1": [0.0, 0.0, -0.1]})
jax.block_until_ready(e.nodes)
t2 = time.perf_counter()
f = np.zeros(t.loads.shape)
f[t.structure.node("T1"), 2] = -0.1
out = lambda rest: tensegrity.solve(t, params=t.params._replace(rest_length=rest), loads=f).output
jac = jax.block_until_ready(jax.jacfwd(out)(t.params.rest_length))
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "prepare_and_first_solve_s": t2 - t1, "first_jacfwd_s": t3 - t2,
                  "status": int(e.status), "bucket": list(t.bucket), "jacobian_norm": float(jnp.linalg.norm(jac))}))
"""

LOOP = """
import json, math, sys, time
import numpy as np
from tensejax import tensegrity
from tensejax.structure import Builder

def prism(n, rest, bar, radius, k):
    b = Builder(f"prism {k}")
    for i in range(n):
        a = 2 * math.pi * i / n
        b.node(f"B{i}", [radius * math.cos(a), radius * math.sin(a), 0.0], support="fixed")
    for i in range(n):
        a = 2 * math.pi * i / n + math.radians(120.0)
        b.node(f"T{i}", [radius * math.cos(a), radius * math.sin(a), 1.8], mass=0.01)
    for i in range(n):
        b.bar(f"B{i}", f"T{i}", length=bar)
        b.spring(f"T{i}", f"T{(i + 1) % n}", stiffness=1.0, rest_length=rest, tension_only=True)
        b.spring(f"B{(i + 1) % n}", f"T{i}", stiffness=1.0, rest_length=0.0)
    return b.gravity([0.0, 0.0, -9.81]).output(*(f"T{i}" for i in range(n))).build()

def maps():
    with open("/proc/self/maps") as f:
        return sum(1 for _ in f)

rng = np.random.default_rng(0)
seconds, mappings, converged = [], [], 0
for k in range(200):
    t0 = time.perf_counter()
    t = tensegrity.prepare(prism(4, rng.uniform(0.1, 0.4), rng.uniform(2.0, 2.3), rng.uniform(0.9, 1.1), k))
    e = tensegrity.solve(t, loads={"T0": list(rng.normal(scale=0.05, size=3))})
    converged += int(e.status) == 0
    seconds.append(time.perf_counter() - t0)
    mappings.append(maps())
later = np.array(seconds[1:])
print(json.dumps({"first_s": seconds[0], "later_median_s": float(np.median(later)), "later_max_s": float(later.max()),
                  "converged": converged, "mappings_after_first": mappings[0], "mappings_after_20": mappings[19],
                  "mappings_last": mappings[-1], "mappings_max": max(mappings)}))
"""

# a prism's one-point solve program: trace and XLA seconds (no cache), not run
COLD = """
import json, math, sys, time
import jax, numpy as np
from tensejax.engine import batch, continuation
from tensejax.analyses import tensegrity
from tensejax.structure import Builder
n = int(sys.argv[1])
b = Builder("prism")
for i in range(n):
    a = 2 * math.pi * i / n
    b.node(f"B{i}", [math.cos(a), math.sin(a), 0.0], support="fixed")
for i in range(n):
    a = 2 * math.pi * i / n + math.radians(120.0)
    b.node(f"T{i}", [math.cos(a), math.sin(a), 1.8])
for i in range(n):
    b.bar(f"B{i}", f"T{i}", length=2.0)
    b.spring(f"T{i}", f"T{(i + 1) % n}", stiffness=1.0, rest_length=0.3)
    b.spring(f"B{(i + 1) % n}", f"T{i}", stiffness=1.0, rest_length=0.0)
s = b.gravity([0.0, 0.0, 0.0]).output("T0").build()
lay = tensegrity.arrays.layout(s)
model = tensegrity.nodal.model(lay)
u0, q0 = np.zeros((1, 0)), np.zeros((1, model.n_q))
params = jax.tree.map(lambda a: np.asarray(a)[None], lay.pad_params(tensegrity.arrays.params_of(s)))
loads = np.asarray(lay.pad_loads(s.loads))[None]
args = (u0, params, loads, u0, q0, continuation.option_values(continuation.Options(), (1,)))
t0 = time.perf_counter()
lowered = batch._program.lower(batch.Point(tensegrity._point, (False,)), (model,), args, 1, tuple(jax.devices()))
t1 = time.perf_counter()
lowered.compile()
t2 = time.perf_counter()
print(json.dumps({"members": len(s.members), "bucket": list(lay.bucket),
                  "kkt_unknowns": model.n_q + model.n_constraints, "trace_lower_s": t1 - t0, "xla_compile_s": t2 - t1}))
"""
COMMAND = ["solve", "--rho", "2", "2", "2", "--m", "0.002", "--json"]


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _timed(cmd, env) -> dict:
    """Wall and CPU seconds of one process (CPU time shows the cost on a machine shared with others)."""
    t, c = time.perf_counter(), _cpu()
    subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    return {"wall_s": time.perf_counter() - t, "cpu_s": _cpu() - c}


def _json(code: str, *argv: str, env=None) -> dict:
    run = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, check=True, env=env)
    return json.loads(run.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="also write the JSON here")
    ap.add_argument("--skip-cold", action="store_true", help="leave out the cold compiles of large prisms")
    args = ap.parse_args()
    no_cache = dict(os.environ, TENSEJAX_NO_CACHE="1")
    first = _json(FIRST_CALL, env=no_cache)
    cli = [sys.executable, "-c", "import sys; from tensejax.cli import main; sys.exit(main())", *COMMAND]
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TENSEJAX_CACHE_DIR=cache)
        e2e = {
            "no_cache": _timed(cli, no_cache),
            "cold_cache": _timed(cli, env),
            "warm_cache": _timed(cli, env),
            "import_only": _timed([sys.executable, "-c", "import tensejax.cli, tensejax"], env),
        }
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TENSEJAX_CACHE_DIR=cache)
        warm = {
            "first_process": _json(WARM, "0.0", "1.0", env=env),
            "second_process": _json(WARM, "0.2", "1.1", env=env),
        }
    loop = _json(LOOP)
    cold = [] if args.skip_cold else [_json(COLD, str(n), env=no_cache) for n in (6, 24, 96, 333)]
    result = {
        "benchmark": "compile time and first calls: the 3-PUPS and structures as data",
        "machine": machine(),
        "first_call": first,
        "cli_end_to_end": e2e,
        "structure_warm": warm,
        "structures_in_a_loop": loop,
        "structure_cold": cold,
        "targets": {
            "first_call_s": 4.0,
            "cli_warm_cache_s": 1.5,
            "cli_no_cache_s": 5.0,
            "structure_warm_prepare_and_first_solve_s": 1.5,
            "structure_warm_first_jacfwd_s": 2.0,
            "structures_in_a_loop_later_s": 0.3,
            "structure_cold_first_solve_s": 8.0,
        },
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
