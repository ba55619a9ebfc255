"""Batching: any leading batch shape in, the same shape out, in chunks of bounded memory, sharded
over every available jax device."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.sharding import PartitionSpec

# Points per vmapped chunk. The solver loop holds no LAPACK custom call (see equilibrium.lu_solve), so
# larger chunks no longer wedge the XLA CPU runtime, but they are slower per point on CPU (working set
# beyond the caches; benchmarks/README.md), and a chunk runs as long as its slowest lane (a fold).
DEFAULT_CHUNK = 256


def _pad(flat, n: int, size: int):
    """The n leading points of every leaf, padded to ``size`` with copies of the last point."""
    return jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], size - n, axis=0)]), flat)


def _chunked(fn, flat, n: int, chunk: int):
    """``fn`` over the n leading points of ``flat``, in equal chunks of at most ``chunk`` points
    (``jax.lax.map``). The points are padded to a whole number of chunks rather than leaving a
    remainder, which ``lax.map`` would compile as a second copy of the program."""
    if n <= chunk:
        return jax.vmap(lambda a: fn(*a))(flat)
    count = -(-n // chunk)
    size = -(-n // count)  # the smallest equal chunks: fewer than ``count`` padded points
    out = jax.lax.map(lambda a: fn(*a), _pad(flat, n, count * size), batch_size=size)
    return jax.tree.map(lambda a: a[:n], out)


def map_batched(fn, args, batch_shape: tuple[int, ...], chunk: int = DEFAULT_CHUNK, devices=None):
    """Apply the single-point ``fn(*args)`` to every point of ``args`` (a tuple of pytrees whose
    leaves all have leading shape ``batch_shape``) and restore ``batch_shape`` on every output leaf.

    With several jax devices (``devices``, default ``jax.devices()``: every GPU, or CPU devices made
    by ``XLA_FLAGS=--xla_force_host_platform_device_count``), the points are padded to a multiple of
    the device count and split over a one-axis mesh with ``shard_map``; each device runs its share
    ``chunk`` points at a time. Every point is computed by the same per-point program whatever the
    split, so the results equal the single-device ones.
    """
    n = math.prod(batch_shape)
    flat = jax.tree.map(lambda a: a.reshape((n,) + a.shape[len(batch_shape) :]), args)
    devices = jax.devices() if devices is None else list(devices)
    if len(devices) == 1:
        out = _chunked(fn, flat, n, chunk)
    else:
        k = len(devices)
        per_device = -(-n // k)
        flat = _pad(flat, n, per_device * k)  # copies of the last point, computed and dropped
        mesh = jax.sharding.Mesh(devices, ("batch",))
        local = lambda f: _chunked(fn, f, per_device, chunk)  # noqa: E731
        spec = PartitionSpec("batch")
        # purely local per-device work: no collective, so the replication check is not needed
        out = jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)(flat)
        out = jax.tree.map(lambda a: a[:n], out)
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
