"""Test-session set-up: float64 (importing tensejax) and no persistent XLA compilation cache, in this
process and in every process it starts (notebook kernels, the command line, worker interpreters).

Loading compiled XLA:CPU executables back from a cache directory shared by the two test workers crashed a
worker (SIGSEGV in ``backend.deserialize_executable``) about once per suite run; a cold compile is slower
but cannot crash that way. The tests of the cache itself point it at their own folders.
"""

import os

os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
os.environ["TENSEJAX_NO_CACHE"] = "1"

import jax  # noqa: E402

import tensejax  # noqa: E402, F401

jax.config.update("jax_compilation_cache_dir", None)
