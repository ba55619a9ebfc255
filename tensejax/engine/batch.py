"""Batching: any leading batch shape in, the same shape out, in chunks of bounded memory, sharded
over every available jax device, and one compiled program for every batch shape."""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec

from .cache import exported

# Points per vmapped chunk. The solver loop holds no LAPACK custom call (see linalg.lu_solve), so
# larger chunks no longer wedge the XLA CPU runtime, but they are slower per point on CPU (working set
# beyond the caches; benchmarks/README.md), and a chunk runs as long as its slowest lane (a fold).
DEFAULT_CHUNK = 256

# The smaller chunks a batch of fewer points than a chunk runs in (:func:`fitted_chunk`), one compiled
# program each: one point runs alone (unbatched: 1.3 ms eager against 2.6 ms in 16 lanes, benchmarks/README.md,
# "One equilibrium at a time"), a handful in 16 lanes, not 256.
SMALL_CHUNKS = (1, 16)


def fitted_chunk(n: int, devices: int, chunk: int) -> int:
    """The chunk that ``n`` points on ``devices`` devices run in: the smallest of :data:`SMALL_CHUNKS`
    that holds each device's share, else ``chunk``."""
    share = -(-n // max(devices, 1))
    return next((c for c in SMALL_CHUNKS if share <= c < chunk), chunk)


def memory_available() -> int:
    """Bytes of memory the system has available (``MemAvailable`` of /proc/meminfo; elsewhere the free
    physical pages), or 0 where neither can be read."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 0


# Chunks of one batch run at once (Python threads, each calling the compiled program and waiting for its
# result, the GIL released meanwhile): one XLA:CPU execution keeps ~1.5 of 2 cores busy (a while loop's
# steps are sequential), two at once ~1.9, 1.4-1.8x the points per second (benchmarks/README.md). The
# usable cores, or the environment's TENSEJAX_RUNNERS (e.g. 1 for each of several processes sharing the
# cores); edit before a batch to change it. A program with a LAPACK custom call runs its chunks one at a
# time: concurrent runs of those hang the XLA:CPU runtime (docs/engine.md).
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _runners() -> int:
    value = os.environ.get("TENSEJAX_RUNNERS", "").strip()
    if not value:
        return CORES
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"TENSEJAX_RUNNERS must be a positive whole number, got {value!r}")
    return int(value)


RUNNERS = _runners()

# XLA:CPU options of every tensejax program: the LLVM-IR fusion emitters instead of the MLIR ones and
# no expensive LLVM passes compile the solver in 55-60 % of the default time at the same throughput
# (benchmarks/README.md). Applied only when the default backend is the CPU; edit before the first call.
CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False, "xla_llvm_disable_expensive_passes": True}


def jit(fun=None, **kwargs):
    """``jax.jit(fun, **kwargs)`` (also as ``@jit(static_argnames=...)``) with :data:`CPU_COMPILER_OPTIONS`
    when the default backend is the CPU and the call is not traced: XLA takes compile options only for a
    top-level program, so under jit, grad or vmap of the caller's code the plain ``jax.jit`` runs (wrap
    the outermost function in this ``jit`` to compile all of it with the options). The backend is looked
    up at the first call, not at import, so that ``jax.distributed.initialize`` can still run after
    ``import tensejax``."""
    if fun is None:
        return functools.partial(jit, **kwargs)
    return _Jit(fun, kwargs)


class _Jit:
    def __init__(self, fun, kwargs):
        functools.update_wrapper(self, fun, updated=())  # not fun.__dict__ (a wrapped _Jit's programs)
        self.plain = jax.jit(fun, **kwargs)
        self._fun, self._kwargs = fun, kwargs

    @functools.cached_property
    def jitted(self):
        """The ``jax.jit`` object of top-level calls (``lower``, ``trace``, ``clear_cache``, ...)."""
        if jax.default_backend() != "cpu":
            return self.plain
        return jax.jit(self._fun, compiler_options=CPU_COMPILER_OPTIONS, **self._kwargs)

    def __call__(self, *args, **kwargs):
        return (self.plain if traced((args, kwargs)) else self.jitted)(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self.jitted.lower(*args, **kwargs)


def traced(tree) -> bool:
    """Whether any leaf of ``tree`` is traced (under jit, grad or vmap): its values are then unknown."""
    return any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves(tree))


def _pad(flat, n: int, size: int):
    """The n leading points of every leaf, padded to ``size`` with copies of the last point."""
    return jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], size - n, axis=0)]), flat)


def _chunked(fn, flat, n: int, chunk: int):
    """``fn`` over the n leading points of ``flat``, in equal chunks of at most ``chunk`` points
    (``jax.lax.map``). The points are padded to a whole number of chunks rather than leaving a
    remainder, which ``lax.map`` would compile as a second copy of the program."""
    if n == 1:  # one point: unbatched, so that its branches (lax.cond) run one side only
        return jax.tree.map(lambda a: a[None], fn(*jax.tree.map(lambda a: a[0], flat)))
    if n <= chunk:
        return jax.vmap(lambda a: fn(*a))(flat)
    count = -(-n // chunk)
    size = -(-n // count)  # the smallest equal chunks: fewer than ``count`` padded points
    out = jax.lax.map(lambda a: fn(*a), _pad(flat, n, count * size), batch_size=size)
    return jax.tree.map(lambda a: a[:n], out)


def map_batched(fn, args, batch_shape: tuple[int, ...], chunk: int = DEFAULT_CHUNK, devices=None, shared=()):
    """Apply the single-point ``fn(*shared, *args)`` to every point of ``args`` (a tuple of pytrees whose
    leaves all have leading shape ``batch_shape``) and restore ``batch_shape`` on every output leaf.
    ``shared`` (a tuple of pytrees) is the same for every point: one copy, not one per point (a
    structure's arrays, :class:`~tensejax.engine.model.Model`).

    With several jax devices (``devices``, default ``jax.devices()``: every GPU, or CPU devices made
    by ``XLA_FLAGS=--xla_force_host_platform_device_count``), the points are padded to a multiple of
    the device count and split over a one-axis mesh with ``shard_map`` (``shared`` replicated); each
    device runs its share ``chunk`` points at a time. Every point is computed by the same per-point
    program whatever the split, so the results equal the single-device ones.
    """
    n = math.prod(batch_shape)
    flat = jax.tree.map(lambda a: a.reshape((n,) + a.shape[len(batch_shape) :]), args)
    devices = jax.devices() if devices is None else list(devices)
    local = lambda s, f, k: _chunked(lambda *a: fn(*s, *a), f, k, chunk)  # noqa: E731
    if len(devices) == 1:
        out = local(shared, flat, n)
    else:
        k = len(devices)
        per_device = -(-n // k)
        flat = _pad(flat, n, per_device * k)  # copies of the last point, computed and dropped
        mesh = jax.sharding.Mesh(devices, ("batch",))
        specs = (PartitionSpec(), PartitionSpec("batch"))
        # purely local per-device work: no collective, so the replication check is not needed
        run = jax.shard_map(
            lambda s, f: local(s, f, per_device), mesh=mesh, in_specs=specs, out_specs=specs[1], check_vma=False
        )
        out = jax.tree.map(lambda a: a[:n], run(shared, flat))
    return jax.tree.map(lambda a: a.reshape(batch_shape + a.shape[1:]), out)


def broadcast_to(a, shape: tuple[int, ...]):
    """``jnp.broadcast_to(a, shape)``; a concrete array is broadcast on the host (a numpy view), so that a new
    batch shape compiles no program (jnp's eager broadcast compiles one per shape) and the batch goes to the
    devices once, chunk by chunk, in :func:`map_points`."""
    if isinstance(a, jax.core.Tracer):
        return jnp.broadcast_to(a, shape)
    return np.broadcast_to(np.asarray(a), shape)


def broadcast_leaves(tree, batch_shape: tuple[int, ...], point_ndim):
    """Broadcast every leaf of ``tree`` to ``batch_shape + point_shape``; ``point_ndim`` is a pytree
    (or one int) giving how many trailing axes of each leaf belong to one point."""
    if isinstance(point_ndim, int):
        point_ndim = jax.tree.map(lambda _: point_ndim, tree)
    return jax.tree.map(
        lambda a, k: broadcast_to(a, batch_shape + jnp.shape(a)[jnp.ndim(a) - k :]),
        tree,
        point_ndim,
    )


class Point(NamedTuple):
    """A per-point function ``fn(*static, *arrays)`` with its static arguments bound: hashable by
    value (``fn`` a module-level function, ``static`` hashable), so that jit recognises it again. The
    arrays are the shared ones (:func:`map_points`), then the point's own."""

    fn: Callable
    static: tuple = ()

    def __call__(self, *arrays):
        return self.fn(*self.static, *arrays)


@jit(static_argnames=("point", "chunk", "devices"))
def _program(point: Point, shared, flat, chunk: int, devices: tuple):
    n = jax.tree.leaves(flat)[0].shape[0]
    return map_batched(point, flat, (n,), chunk, devices, shared)


def _compiled(point: Point, shared, points, chunk: int, devices: tuple, chunks: int = 2) -> tuple[Callable, int]:
    """:func:`_program` of ``point`` compiled for chunks like ``points`` and shared arrays like ``shared`` (on
    one device, the program exported to the cache, :func:`tensejax.engine.cache.exported`: traced once for every
    process; else jitted, jax's caches holding its trace and compiled form for the next call) and how many
    of ``chunks`` chunks it may run at once: :data:`RUNNERS`, or 1 for a program with a LAPACK custom call
    (they hang concurrent runs)."""
    one = devices == tuple(jax.local_devices()[:1])  # one device of this process
    args = ("map_points", point, chunk), CPU_COMPILER_OPTIONS
    program = lambda s, p: map_batched(point, p, (chunk,), chunk, devices, s)  # noqa: E731
    run = exported(program, (shared, points), *args) if one else None
    if run is None:
        lowered = _program.lower(point, shared, points, chunk, devices)
        run, text = lowered.compile(), lowered.as_text
    else:
        text = run.text
    if chunks == 1 or RUNNERS == 1:
        return run, 1
    leaves, tree = jax.tree.flatten((shared, points))
    key = (point, chunk, devices, tree, tuple((np.shape(a), np.result_type(a)) for a in leaves))
    if key not in _RUNNERS:
        _RUNNERS[key] = 1 if "custom_call @lapack" in text() else RUNNERS
    return run, min(_RUNNERS[key], RUNNERS)


_RUNNERS: dict = {}  # chunks at once for each program of _compiled


def map_points(point: Point, args, batch_shape: tuple[int, ...], chunk: int = DEFAULT_CHUNK, devices=None, shared=()):
    """:func:`map_batched` of ``point`` as one compiled program of ``chunk`` points per device, whatever
    the batch shape: the points are flattened and padded on the host (copies of the last point,
    computed and dropped) and run :data:`RUNNERS` chunks at a time, so a new batch shape costs no
    compilation; a batch of fewer points runs in the smallest chunk that holds it (:func:`fitted_chunk`).
    ``shared`` (a tuple of pytrees, the same for every point: a model's data) is an argument of the
    program, so that another value of it of the same shapes costs no compilation either.

    Under a transformation (inputs traced by jit, grad or vmap) or for an empty batch, the points go
    through the same jitted :func:`map_batched` as one program of the batch's own shape instead."""
    devices = tuple(jax.devices() if devices is None else devices)
    n = math.prod(batch_shape)
    leaves, tree = jax.tree.flatten(args)
    flat = lambda a, xp: xp.reshape(a, (n,) + xp.shape(a)[len(batch_shape) :])  # noqa: E731
    if n == 0 or traced((leaves, shared)):
        out = _program(point, shared, tree.unflatten([flat(a, jnp) for a in leaves]), chunk, devices)
        return jax.tree.map(lambda a: a.reshape(batch_shape + a.shape[1:]), out)
    chunk = fitted_chunk(n, len(devices), chunk)
    size = chunk * len(devices)
    pick = np.minimum(np.arange(-(-n // size) * size), n - 1)
    host = [flat(np.asarray(a), np)[pick] for a in leaves]
    points = lambda i: tree.unflatten([a[i : i + size] for a in host])  # noqa: E731
    starts = range(0, len(pick), size)
    run, runners = _compiled(point, shared, points(0), chunk, devices, len(starts))
    ran = lambda i: jax.tree.map(np.asarray, jax.block_until_ready(run(shared, points(i))))  # noqa: E731
    if len(starts) == 1:  # one chunk: no thread; its outputs back on the device in one call
        out, out_tree = jax.tree.flatten(ran(0))
        return out_tree.unflatten(jax.device_put([o[:n].reshape(batch_shape + o.shape[1:]) for o in out]))
    out, out_tree = None, None
    # chunk by chunk into host arrays, ``runners`` chunks at a time, each waited for in its own thread
    with ThreadPoolExecutor(min(runners, len(starts))) as pool:
        for i, part in zip(starts, pool.map(ran, starts), strict=True):
            part, out_tree = jax.tree.flatten(part)
            if out is None:
                out = [np.empty((len(pick),) + a.shape[1:], a.dtype) for a in part]
            for o, a in zip(out, part, strict=True):
                o[i : i + size] = a
    # device_put, not jnp.asarray: no program to compile for each new batch shape (one call for every leaf)
    return out_tree.unflatten(jax.device_put([o[:n].reshape(batch_shape + o.shape[1:]) for o in out]))
