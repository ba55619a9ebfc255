"""Test-session set-up: float64 (importing tensejax) and one persistent XLA compilation cache for the
session, in a new empty folder (so a run is as cold as on a fresh machine), shared by every process of
the run: the pytest-xdist workers (pyproject ``addopts``: two), the notebook kernels, the command lines
and worker interpreters they start. A solver program compiled once is loaded back wherever it is needed
again, also after :func:`_release_compiled_programs`. JAX writes a cache entry in place, so a process
could read an entry that another is still writing: the cache is given a size limit, which makes JAX take
a file lock (``filelock``, a test dependency) around every read and write. The tests of the cache itself
point it at their own folders.
"""

import collections
import gc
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
from tensejax.batch import CPU_COMPILER_OPTIONS  # noqa: E402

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
from tensejax.cache import enable_persistent_cache  # noqa: E402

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


# Files handed out first, in this order (pytest-xdist hands the files out in the collection order:
# ``--dist loadfile --no-loadscope-reorder``): the two that start the workers compile different programs
# (two workers that start with the same program both compile it: the cache has no entry until one has
# finished), and the tests that compile the programs of notebooks 06 (the structures) and 08 (the Pareto
# front's gradient) run before the notebooks, which then load them. The notebooks (the largest file, ~200 s)
# come next, so that the small files fill both workers at the end.
FIRST = (
    "tests/test_batch.py",
    "tests/test_structures.py",
    "tests/test_reinforced.py",
    "tests/test_tradeoff.py",
    "tests/test_notebooks.py",
)
LAST = ("tests/test_docs.py",)


def pytest_collection_modifyitems(session, config, items):
    """FIRST first, then the other files in order; tests/test_docs.py (the guides' Python blocks) last: the
    examples use the shapes of the tests, so their programs are loaded from the session's cache, compiled by
    the tests before them."""
    file = lambda item: item.nodeid.split("::")[0]  # noqa: E731
    rank = lambda item: FIRST.index(file(item)) if file(item) in FIRST else len(FIRST) + 2 * (file(item) in LAST)  # noqa: E731
    items.sort(key=rank)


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


MAPPINGS_BEFORE_CLEARING = 30_000  # of vm.max_map_count = 65,530 on the CI machine


def _mappings() -> int:
    try:
        with open("/proc/self/maps") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux
        return 0


@pytest.fixture(autouse=True)
def _release_compiled_programs():
    """Drop every compiled program when this process holds many. Each compiled solver program holds about
    2,330 memory mappings (2,849 after one ``tensejax.solve`` in a fresh process, 521 again after
    ``jax.clear_caches()``), so a process that keeps ~28 of them alive reaches vm.max_map_count and XLA
    crashes in the next compile (SIGSEGV or SIGABRT in ``backend_compile_and_load``, as full suite runs did).
    Clearing only past a threshold keeps the programs a file's tests share."""
    yield
    if _mappings() > MAPPINGS_BEFORE_CLEARING:
        jax.clear_caches()
        gc.collect()


def pytest_sessionfinish(session, exitstatus):
    import shutil

    if hasattr(session.config, "workeroutput"):  # a pytest-xdist worker: hand its figures to the controller
        session.config.workeroutput["compile_seconds"] = {test: dict(c) for test, c in _spent.items()}
    else:  # the controller (or a run without workers) removes the shared cache
        shutil.rmtree(CACHE, ignore_errors=True)
