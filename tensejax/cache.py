"""Persistent compilation cache: the ``tensejax`` command reuses compiled solvers across invocations."""

from __future__ import annotations

import os
from pathlib import Path

import jax


def enable_persistent_cache() -> str | None:
    """Keep compiled XLA programs on disk so that a later process skips compilation.

    Folder: ``$TENSEJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/tensejax/jax``, else ``~/.cache/tensejax/jax``.
    ``TENSEJAX_NO_CACHE=1`` turns the cache off. Returns the folder, or None when off or not writable.
    """
    if os.environ.get("TENSEJAX_NO_CACHE", "") not in ("", "0"):
        return None
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "tensejax" / "jax"
    path = Path(os.environ.get("TENSEJAX_CACHE_DIR") or base)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return str(path)
