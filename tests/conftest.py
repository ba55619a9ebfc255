"""Test-session set-up: float64 (importing tensejax) and no persistent XLA compilation cache, in this
process and in every process it starts (notebook kernels, the command line, worker interpreters).

No test loads compiled XLA:CPU executables back from disk (two test workers sharing one cache folder
crashed in ``backend.deserialize_executable``); the tests of the cache itself point it at their own folders.
"""

import gc
import os

import pytest

os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
os.environ["TENSEJAX_NO_CACHE"] = "1"

import jax  # noqa: E402

import tensejax  # noqa: E402, F401

jax.config.update("jax_compilation_cache_dir", None)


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
