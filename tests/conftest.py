"""Test-session set-up: float64 (importing tensejax) and no persistent XLA compilation cache, in this
process and in every process it starts (notebook kernels, the command line, worker interpreters).

Loading compiled XLA:CPU executables back from a cache directory shared by the two test workers crashed a
worker (SIGSEGV in ``backend.deserialize_executable``) about once per suite run; a cold compile is slower
but cannot crash that way. The tests of the cache itself point it at their own folders.
"""

import gc
import os

import pytest

os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
os.environ["TENSEJAX_NO_CACHE"] = "1"

import jax  # noqa: E402

import tensejax  # noqa: E402, F401

jax.config.update("jax_compilation_cache_dir", None)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop every compiled program after each test file. One process accumulates hundreds of XLA:CPU
    executables over the suite, each with its own memory mappings; late in full runs XLA crashed while
    compiling (SIGSEGV or SIGABRT in ``backend_compile_and_load``, never alone), consistent with running out
    of mappings (vm.max_map_count is 65530 here). A file's tests still share their programs."""
    yield
    jax.clear_caches()
    gc.collect()
