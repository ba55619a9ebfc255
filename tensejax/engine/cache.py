"""Persistent caches: the ``tensejax`` command reuses compiled solvers across invocations (XLA's
compilation cache), and a process reuses the traced solver programs of earlier ones (:func:`exported`)."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import importlib.util
import os
import pickle
import sys
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

#: the cache's size limit where the ``filelock`` package is installed (least recently used entries go first)
LOCKED_CACHE_BYTES = 8 * 2**30


def enable_persistent_cache() -> str | None:
    """Keep compiled XLA programs on disk so that a later process skips compilation.

    Folder: ``$TENSEJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/tensejax/jax``, else ``~/.cache/tensejax/jax``.
    ``TENSEJAX_NO_CACHE=1`` turns the cache off. Returns the folder, or None when off or not writable
    (a folder that cannot be created or written is no cache, not an error).

    An entry that cannot be read (truncated, corrupted, from another jaxlib) is a cache miss: jax
    compiles again and overwrites it. Its warning (two lines per entry) is silenced, so that stderr
    keeps the command's one-line messages.

    JAX writes an entry in place; with a size limit it locks the folder around every read and write. Where
    the ``filelock`` package is installed and no limit is set (``JAX_COMPILATION_CACHE_MAX_SIZE``), the
    limit is :data:`LOCKED_CACHE_BYTES`, so that concurrent processes (several commands, a multi-process
    ``sweep``) never read an entry that another is still writing. Without ``filelock``: no limit, no lock.
    """
    if os.environ.get("TENSEJAX_NO_CACHE", "") not in ("", "0"):
        return None
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "tensejax" / "jax"
    path = Path(os.environ.get("TENSEJAX_CACHE_DIR") or base)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(path, os.W_OK | os.X_OK):
        return None
    jax.config.update("jax_raise_persistent_cache_errors", False)  # a bad entry falls back to compiling
    warnings.filterwarnings("ignore", message="Error (reading|writing) persistent compilation cache entry")
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    if jax.config.jax_compilation_cache_max_size == -1 and importlib.util.find_spec("filelock") is not None:
        jax.config.update("jax_compilation_cache_max_size", LOCKED_CACHE_BYTES)
    return str(path)


#: subfolder of the compilation cache that holds the exported programs of :func:`exported`
PROGRAMS = "programs"
#: backends whose programs :func:`exported` keeps (where the engine's exported programs are tested)
EXPORT_BACKENDS = ("cpu",)

_programs: dict = {}


def describe(obj) -> str | None:
    """A text that names ``obj`` the same way in every process running the same code, or None where there
    is none: None, bools, numbers and strings by value, tuples (named tuples too) and dataclasses
    (a :class:`~tensejax.engine.model.Model`) by their parts, functions by module and qualified name where that
    name finds them again (not a lambda, a closure or a bound method), and an object with a ``cache_name``
    (a :class:`~tensejax.tensegrity.Tensegrity`) by that."""
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return f"{type(obj).__name__}:{obj!r}"
    kind = type(obj)
    if isinstance(getattr(obj, "cache_name", None), str):  # an object that names itself (a prepared structure)
        return f"{kind.__module__}.{kind.__qualname__}:{obj.cache_name}"
    if isinstance(obj, tuple) or (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        items = obj if isinstance(obj, tuple) else (getattr(obj, f.name) for f in dataclasses.fields(obj))
        parts = [describe(item) for item in items]
        return None if None in parts else f"{kind.__module__}.{kind.__qualname__}({', '.join(parts)})"
    if callable(obj):
        module, name = getattr(obj, "__module__", None), getattr(obj, "__qualname__", "")
        found = functools.reduce(lambda o, a: getattr(o, a, None), name.split("."), sys.modules.get(module))
        return f"{module}.{name}" if found is obj else None
    return None


@functools.cache
def _sources() -> str:
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parents[1].rglob("*.py")):  # every module of tensejax
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _environment() -> tuple:
    """What a traced program depends on besides its arguments: the tensejax sources, the jax versions,
    the backend and the configuration that tracing reads."""
    device = jax.devices()[0]
    config = (jax.config.jax_enable_x64, jax.config.jax_default_matmul_precision, jax.config.jax_numpy_rank_promotion)
    return (_sources(), jax.__version__, jax.lib.__version__, device.platform, device.client.platform_version, config)


def _load(path: Path):
    try:
        data, out_tree = pickle.loads(path.read_bytes())
        return jax.export.deserialize(bytearray(data)), out_tree
    except Exception:  # missing, truncated, from other code: export again  # noqa: BLE001
        return None


def _export(fun: Callable, tree, shapes, path: Path):
    out_tree = []

    def flat(*arrays):
        out, t = jax.tree.flatten(fun(*tree.unflatten(arrays)))
        out_tree.append(t)
        return out

    program = jax.export.export(jax.jit(flat))(*shapes)
    try:  # written whole, then renamed: a concurrent reader sees the old file or the new one
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, delete=False) as f:
            f.write(pickle.dumps((program.serialize(), out_tree[0])))
        os.replace(f.name, path)
    except OSError:
        pass
    return program, out_tree[0]


def exported(fun: Callable, args: tuple, static, compiler_options=None) -> Callable | None:
    """``jax.jit(fun, compiler_options=...)`` for arguments of the shapes and dtypes of ``args`` (a tuple of
    pytrees of host arrays), traced once for every process: the traced program is exported
    (``jax.export``) to the folder :data:`PROGRAMS` of the compilation cache, and a later process loads it
    instead of tracing ``fun`` again (a solver chunk traces in ~5 s; XLA's cache then holds its compiled
    form). ``static`` is everything ``fun`` depends on besides ``args``; the program's name in the folder
    is a digest of :func:`describe` of it, the arguments' structure, shapes and dtypes and
    :func:`_environment`. Returns None where that cannot be done: no cache folder (``TENSEJAX_NO_CACHE=1``),
    a backend not in :data:`EXPORT_BACKENDS`, or a ``static`` without a :func:`describe`."""
    folder = jax.config.jax_compilation_cache_dir
    named = describe(static)
    if not folder or named is None or jax.default_backend() not in EXPORT_BACKENDS:
        return None
    leaves, tree = jax.tree.flatten(args)
    key = (named, str(tree), tuple((np.shape(a), np.asarray(a).dtype.str) for a in leaves), repr(compiler_options))
    if key not in _programs:
        path = Path(folder) / PROGRAMS / f"{hashlib.sha256(repr((_environment(), key)).encode()).hexdigest()}.jaxexport"
        shapes = [jax.ShapeDtypeStruct(np.shape(a), np.asarray(a).dtype) for a in leaves]
        with _locked(path):
            program, out_tree = _load(path) or _export(fun, tree, shapes, path)
            call = jax.jit(program.call, compiler_options=compiler_options)
            call.lower(*shapes).compile()  # into call's own cache (XLA's cache read or written in the lock)
        run = lambda *a: out_tree.unflatten(call(*jax.tree.leaves(a)))  # noqa: E731
        run.text = program.mlir_module  # the program's StableHLO (a method: text on demand)
        _programs[key] = run
    return _programs[key]


@contextlib.contextmanager
def _locked(path: Path):
    """Hold an exclusive lock on ``path.lock`` (``fcntl.flock``; none where that is missing): processes that
    need the same program at once (parallel tests, a multi-process sweep) trace and compile it one at a
    time, and the later ones load what the first has written instead of compiling it as well."""
    try:
        import fcntl

        path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(path.with_suffix(".lock"), "a")  # noqa: SIM115  (closed below; flock ends with it)
    except (ImportError, OSError):
        yield
        return
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield
