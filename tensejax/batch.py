"""Batching: any leading batch shape in, the same shape out, in chunks of bounded memory."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

# Chunks above ~500 points can wedge the XLA CPU runtime inside the solver's while loop (all threads
# idle in block_until_ready; seen with jax 0.10.2 on 2 cores): keep vmapped chunks small.
DEFAULT_CHUNK = 256


def map_batched(fn, args, batch_shape: tuple[int, ...], chunk: int = DEFAULT_CHUNK):
    """Apply the single-point ``fn(*args)`` to every point of ``args`` (a tuple of pytrees whose
    leaves all have leading shape ``batch_shape``), ``chunk`` points at a time (``jax.lax.map`` with
    ``batch_size``), and restore ``batch_shape`` on every output leaf."""
    n = math.prod(batch_shape)
    flat = jax.tree.map(lambda a: a.reshape((n,) + a.shape[len(batch_shape) :]), args)
    if n <= chunk:
        out = jax.vmap(lambda a: fn(*a))(flat)
    else:
        out = jax.lax.map(lambda a: fn(*a), flat, batch_size=chunk)
    return jax.tree.map(lambda a: a.reshape(batch_shape + a.shape[1:]), out)


def broadcast_leaves(tree, batch_shape: tuple[int, ...], point_ndim):
    """Broadcast every leaf of ``tree`` to ``batch_shape + point_shape``; ``point_ndim`` is a pytree
    (or one int) giving how many trailing axes of each leaf belong to one point."""
    if isinstance(point_ndim, int):
        point_ndim = jax.tree.map(lambda _: point_ndim, tree)
    return jax.tree.map(
        lambda a, k: jnp.broadcast_to(a, batch_shape + jnp.shape(a)[jnp.ndim(a) - k :]),
        tree,
        point_ndim,
    )
