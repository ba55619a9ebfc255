"""tensejax: a differentiable, batched equilibrium engine for tensegrity mechanisms.

The first model is the 3-PUPS spatial tensegrity mechanism (Arsenault & Gosselin). Importing
tensejax enables float64 in JAX and, unless a compilation cache folder is configured already, tensejax's
persistent cache (:func:`tensejax.engine.cache.enable_persistent_cache`; ``TENSEJAX_NO_CACHE=1`` turns it off).

The package's folders are its layers: ``engine/`` (model interface, KKT system, linear algebra, continuation,
batching, caches), ``models/`` (the 3-PUPS, the nodal model), ``structures/`` (descriptions, examples),
``analyses/``, ``design/``, ``views/``, ``report/``, ``cli/``. The public modules keep their short names
(:data:`PUBLIC_MODULES`): ``tensejax.stiffness`` is ``tensejax.analyses.stiffness``.
"""

import importlib
import importlib.abc
import importlib.util
import sys

import jax

jax.config.update("jax_enable_x64", True)
# Asynchronous dispatch on the CPU backend can wedge XLA's thread pool on large vmapped while loops
# (block_until_ready waits forever at 0 % CPU, seen here with jax 0.10 on 2 cores; jax issue 25861).
jax.config.update("jax_cpu_enable_async_dispatch", False)

from .analyses.statics import inverse, solve, track  # noqa: E402
from .engine.batch import jit  # noqa: E402
from .engine.cache import enable_persistent_cache  # noqa: E402
from .engine.continuation import Options  # noqa: E402
from .engine.solution import Equilibrium, Status  # noqa: E402
from .models import pups3_closed as closed  # noqa: E402
from .models.pups3 import Loads, Params  # noqa: E402

#: the public modules by their short names (README), and where they live
PUBLIC_MODULES = {
    "comparison": "analyses.comparison",
    "feasible": "design.feasible",
    "front": "design.front",
    "interactive": "views.interactive",
    "loads": "analyses.loads",
    "objectives": "design.objectives",
    "plot": "views.plot",
    "selfstress": "analyses.selfstress",
    "slices": "analyses.slices",
    "stability": "analyses.stability",
    "stiffness": "analyses.stiffness",
    "structure": "structures",
    "sweep": "analyses.sweep",
    "tensegrity": "analyses.tensegrity",
    "tradeoff": "design.tradeoff",
    "vibrations": "analyses.vibrations",
    "workspace": "analyses.workspace",
}


class _Aliases(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``import tensejax.<short name>`` imports the module of :data:`PUBLIC_MODULES` (the same module object)."""

    def find_spec(self, name, path=None, target=None):
        short = name.removeprefix(__name__ + ".")
        return importlib.util.spec_from_loader(name, self) if short in PUBLIC_MODULES and short != name else None

    def create_module(self, spec):
        return importlib.import_module(f"{__name__}.{PUBLIC_MODULES[spec.name.removeprefix(__name__ + '.')]}")

    def exec_module(self, module):
        pass


sys.meta_path.append(_Aliases())


def __getattr__(name):
    """``tensejax.<short name>`` (and ``from tensejax import <short name>``) for the :data:`PUBLIC_MODULES`."""
    if name in PUBLIC_MODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if jax.config.jax_compilation_cache_dir is None:
    enable_persistent_cache()  # compiled programs and traced solvers kept between processes

__all__ = ["Equilibrium", "Loads", "Options", "Params", "Status", "closed", "inverse", "jit", "solve", "track"]
