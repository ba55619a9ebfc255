"""Test-session set-up: float64 (importing tensejax) and one persistent XLA compilation cache for the
session, in a new empty folder (so a run is as cold as on a fresh machine), shared by every process of
the run: the pytest-xdist workers (pyproject ``addopts``: two), the notebook kernels, the command lines
and worker interpreters they start. A solver program compiled once is loaded back wherever it is needed
again. JAX writes a cache entry in place, so a process
could read an entry that another is still writing: the cache is given a size limit, which makes JAX take
a file lock (``filelock``, a test dependency) around every read and write. The tests of the cache itself
point it at their own folders.
"""

import collections
import os
import tempfile

import pytest

# the workers inherit the controller's folder through the environment
CACHE = os.environ.setdefault("TENSEJAX_TEST_CACHE", tempfile.mkdtemp(prefix="tensejax-test-cache-"))
CACHE_LIMIT = 2**36  # bytes; any limit turns on JAX's file lock (LRUCache), read by every process started
os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"] = str(CACHE_LIMIT)
os.environ.pop("TENSEJAX_NO_CACHE", None)
os.environ["TENSEJAX_CACHE_DIR"] = os.environ["JAX_COMPILATION_CACHE_DIR"] = CACHE

import jax  # noqa: E402

import tensejax  # noqa: E402, F401
from tensejax.engine.batch import CPU_COMPILER_OPTIONS  # noqa: E402

import helpers  # noqa: E402  (tests/, beside this file)

# tensejax compiles its own top-level programs with CPU_COMPILER_OPTIONS; a program that a test's
# transformation nests (eager jax.jacfwd of tensejax.solve, as in notebook 01) compiles with XLA's
# defaults, which take ~1.5x as long for the same code. The tests pass the options as process-wide flags
# too, before the CPU backend starts, to this process and every process it starts (notebook kernels, the
# command line, worker interpreters; tests that set XLA_FLAGS for a subprocess append to these). (XLA's
# backend optimisation level 0 was measured too: compile 28 % less, but the suite ran longer, the
# programs 2.8x slower; CHANGELOG.md.)
XLA_CPU_FLAGS = " ".join(f"--{k}={str(v).lower()}" for k, v in CPU_COMPILER_OPTIONS.items())
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {XLA_CPU_FLAGS}".strip()
from tensejax.engine.cache import enable_persistent_cache  # noqa: E402

jax.config.update("jax_enable_x64", True)  # set here too, not only as a side effect of importing tensejax
jax.config.update("jax_compilation_cache_max_size", CACHE_LIMIT)
assert enable_persistent_cache() == CACHE


# Seconds each test spends tracing, lowering and compiling (JAX's monitoring events; the notebook kernels
# and command lines a test starts are not counted), summed into the report at the end of the session.
_COMPILE_EVENTS = {
    helpers.TRACE: "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    helpers.COMPILE: "compile",
}
_spent = collections.defaultdict(collections.Counter)
_current = ["(collection)"]


def _on_event(name, seconds, **_):
    if name in _COMPILE_EVENTS:
        _spent[_current[0]][_COMPILE_EVENTS[name]] += seconds


jax.monitoring.register_event_duration_secs_listener(_on_event)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    _current[0] = item.nodeid


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error):
    """Under pytest-xdist, each worker's compile seconds reach the controller's report."""
    for test, seconds in getattr(node, "workeroutput", {}).get("compile_seconds", {}).items():
        _spent[test].update(seconds)


def pytest_terminal_summary(terminalreporter):
    total = sum(_spent.values(), collections.Counter())
    terminalreporter.section("time spent compiling (the pytest processes)")
    terminalreporter.write_line("  ".join(f"{k} {v:.0f} s" for k, v in sorted(total.items())))
    worst = sorted(_spent.items(), key=lambda kv: -sum(kv[1].values()))[:15]
    for test, c in worst:
        parts = ", ".join(f"{k} {v:.1f}" for k, v in sorted(c.items()))
        terminalreporter.write_line(f"{sum(c.values()):7.1f} s  {test}  ({parts})")


def pytest_sessionfinish(session, exitstatus):
    import shutil

    if hasattr(session.config, "workeroutput"):  # a pytest-xdist worker: hand its figures to the controller
        session.config.workeroutput["compile_seconds"] = {test: dict(c) for test, c in _spent.items()}
    else:  # the controller (or a run without workers) removes the shared cache
        shutil.rmtree(CACHE, ignore_errors=True)
