"""Test-session set-up: float64 (importing tensejax) and one persistent XLA compilation cache for the
session, in a new empty folder (so a run is as cold as on a fresh machine), shared by this process and
every process it starts (notebook kernels, the command line, worker interpreters): a solver program
compiled once is loaded back wherever it is needed again, also after :func:`_release_compiled_programs`.
The tests of the cache itself point it at their own folders.
"""

import gc
import os
import tempfile

import pytest

CACHE = tempfile.mkdtemp(prefix="tensejax-test-cache-")
os.environ.pop("TENSEJAX_NO_CACHE", None)
os.environ["TENSEJAX_CACHE_DIR"] = os.environ["JAX_COMPILATION_CACHE_DIR"] = CACHE

import jax  # noqa: E402

import tensejax  # noqa: E402, F401
from tensejax.cache import enable_persistent_cache  # noqa: E402

jax.config.update("jax_enable_x64", True)  # set here too, not only as a side effect of importing tensejax
assert enable_persistent_cache() == CACHE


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

    shutil.rmtree(CACHE, ignore_errors=True)
