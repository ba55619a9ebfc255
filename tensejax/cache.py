"""Persistent compilation cache: the ``tensejax`` command reuses compiled solvers across invocations."""

from __future__ import annotations

import importlib.util
import os
import warnings
from pathlib import Path

import jax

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
