"""tensejax: a differentiable, batched equilibrium engine for tensegrity mechanisms.

The first model is the 3-PUPS spatial tensegrity mechanism (Arsenault & Gosselin). Importing
tensejax enables float64 in JAX and, unless a compilation cache folder is configured already, tensejax's
persistent cache (:func:`tensejax.cache.enable_persistent_cache`; ``TENSEJAX_NO_CACHE=1`` turns it off).
"""

import jax

jax.config.update("jax_enable_x64", True)
# Asynchronous dispatch on the CPU backend can wedge XLA's thread pool on large vmapped while loops
# (block_until_ready waits forever at 0 % CPU, seen here with jax 0.10 on 2 cores; jax issue 25861).
jax.config.update("jax_cpu_enable_async_dispatch", False)

from .batch import jit  # noqa: E402
from .cache import enable_persistent_cache  # noqa: E402
from .continuation import Options  # noqa: E402
from .mechanisms import pups3_closed as closed  # noqa: E402
from .mechanisms.pups3 import Loads, Params  # noqa: E402
from .solution import Equilibrium, Status  # noqa: E402
from .statics import inverse, solve  # noqa: E402

if jax.config.jax_compilation_cache_dir is None:
    enable_persistent_cache()  # compiled programs and traced solvers kept between processes

__all__ = ["Equilibrium", "Loads", "Options", "Params", "Status", "closed", "inverse", "jit", "solve"]
