"""Streaming sweeps: a grid of any size solved chunk by chunk into a folder, resumable, split over processes.

A sweep writes one ``.npz`` file per chunk of the grid (every field of the result, statuses included)
as it goes, so that peak memory depends on the chunk size and not on the grid size; a manifest records
the grid, the solver's configuration (parameters, loads, options), the chunk size and the chunks that
are complete with their SHA-256. A killed sweep resumes from the verified chunks; a half-written or
corrupted chunk is detected and recomputed; a folder holding a different sweep is refused.

Run as N processes (``jax.distributed``, see :func:`initialize`), process i solves the chunks
i, i + N, i + 2N, ... on its local devices and writes them into the same (shared) folder: no collective
operation is involved, every point is computed by the same per-point program, so the results equal a
single-process run's. Layout of the folder (``docs/scale.md``)::

    manifest.json         identity + {"complete": {chunk: sha256}} once a run has finished
    journal-<p>.jsonl     chunks completed by process p during a run (merged into the manifest at its end)
    chunk-000000.npz ...  the results of points [k C, (k + 1) C) in C order of the grid
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from ..engine.batch import DEFAULT_CHUNK as VMAP_CHUNK
from ..engine.solution import Status
from ..models.pups3 import Params
from . import statics, subject
from .store import (
    barrier,
    chunk_count,
    chunk_path,
    consolidate,
    coordinate,
    named_leaves,
    read_chunk,
    read_manifest,
    recorded_chunks,
    to_json,
    write_atomic,
)

FORMAT = "tensejax-sweep/1"
DEFAULT_CHUNK = 4096  # points per chunk file (about 1.5 MB of 3-PUPS results)


class Grid(NamedTuple):
    """A regular grid: the Cartesian product of ``axes``, each ``(start, stop, num)`` as in
    ``np.linspace``; point k is ``unravel_index(k, shape)`` (C order, the last axis fastest)."""

    axes: tuple[tuple[float, float, int], ...]
    names: tuple[str, ...] = ()

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(n for _, _, n in self.axes)

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    def points(self, start: int, stop: int) -> np.ndarray:
        """The points ``start <= k < stop`` as a (stop - start, len(axes)) float64 array, generated from
        the description alone (nothing of size ``self.size`` is ever built)."""
        index = np.unravel_index(np.arange(start, stop), self.shape)
        return np.stack([np.linspace(a, b, n)[i] for (a, b, n), i in zip(self.axes, index, strict=True)], axis=-1)

    def to_json(self) -> dict:
        return {"axes": [list(a) for a in self.axes], "names": list(self.names), "shape": list(self.shape)}


def grid(axes: Iterable, names: Iterable[str] = ()) -> Grid:
    """A validated :class:`Grid` (ValueError on an empty axis, a non-integer count or a non-finite bound)."""
    out = []
    for i, axis in enumerate(axes):
        try:
            a, b, n = axis
        except (TypeError, ValueError):
            raise ValueError(f"grid axis {i} must be (start, stop, num), got {axis!r}") from None
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"grid axis {i}: num must be an integer >= 1, got {n!r}")
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ValueError(f"grid axis {i}: start and stop must be finite, got {a}, {b}")
        out.append((float(a), float(b), int(n)))
    names = tuple(names)
    if not out or (names and len(names) != len(out)):
        raise ValueError(f"a grid needs at least one axis and one name per axis, got {len(out)} axes, names {names}")
    return Grid(tuple(out), names)


def actuator_grid(rho_min: float = 1.5, rho_max: float = 3.0, n: int = 40) -> Grid:
    """The n^3 grid of the actuator cube [rho_min, rho_max]^3 (index order rho1, rho2, rho3), the
    grid of ``tensejax.workspace.actuator_grid``; default: the paper's actuator range (Sec. 4.5)."""
    if not 0 < rho_min <= rho_max:
        raise ValueError(f"need 0 < rho_min <= rho_max, got rho_min={rho_min}, rho_max={rho_max}")
    return grid([(rho_min, rho_max, n)] * 3, ("rho1", "rho2", "rho3"))


class ChunkSolver(NamedTuple):
    """What a sweep needs of a front end: ``solve(points)`` maps a (c, d) float64 array of grid points
    to a pytree whose every leaf has leading axis c (solved on ``jax.local_devices()``), and ``config``
    (JSON) is everything else that determines the results: a sweep resumes only with the same one."""

    solve: Callable[[np.ndarray], Any]
    config: dict


def subject_solver(who, params, loads, opts, config: dict, inputs=None) -> ChunkSolver:
    """The direct problem of any :class:`~tensejax.analyses.subject.Subject` at every point of a grid (its
    chunk program, on this process's devices only: under jax.distributed, jax.devices() lists every process's),
    the same params, loads and options everywhere; ``inputs(points)`` turns a chunk of grid points into the
    subject's inputs (default: the points themselves)."""

    def solve(points: np.ndarray):
        u, p, f, shape = who.arguments(points if inputs is None else inputs(points), params, loads)
        return who.result(who.solved(u, p, f, shape, opts, VMAP_CHUNK, devices=jax.local_devices()))

    return ChunkSolver(solve, {**config, "options": opts._asdict()})


def pups3(params=None, *, forces=None, tripod=None, options=None, criterion: str | None = None) -> ChunkSolver:
    """The 3-PUPS direct problem (``tensejax.solve``, Sec. 3.1) at every point (rho1, rho2, rho3) of a grid,
    with the same parameters, loads (forces (3, 3) on C1..C3, tripod (3,)) and options everywhere."""

    params = statics.validate_params(Params() if params is None else params)
    forces = np.zeros((3, 3)) if forces is None else np.asarray(forces, dtype=float)
    tripod = np.zeros(3) if tripod is None else np.asarray(tripod, dtype=float)
    if forces.shape != (3, 3) or tripod.shape != (3,) or not np.all(np.isfinite(np.r_[forces.ravel(), tripod])):
        raise ValueError(f"a sweep takes finite forces (3, 3) and tripod (3,), got {forces.shape} and {tripod.shape}")
    config = {
        "solver": "tensejax.solve (3-PUPS direct problem)",
        "params": {k: float(v) for k, v in params._asdict().items()},
        "forces": forces.tolist(),
        "tripod": tripod.tolist(),
    }
    opts = subject.solver_options(options, criterion=criterion)
    return subject_solver(statics.PUPS3, params, (forces, tripod), opts, config)


def structure(t, names=None, *, inputs=None, loads=None, options=None, criterion: str | None = None) -> ChunkSolver:
    """A described structure's direct problem (``tensegrity.solve``) at every point of a grid over its inputs
    ``names`` (the grid's axes in that order; default every input; the others as described or as ``inputs``, a
    dict name -> value), under its described parameters and node ``loads`` (an (N, 3) array or a dict node ->
    force; default the described ones), on the dense engine or the sparse solver as it was prepared."""
    from .described import node_loads

    names = list(t.structure.input_names if names is None else names)
    held = {k: float(v) for k, v in (inputs or {}).items() if k not in names}
    known = ", ".join(t.structure.input_names) or "none"
    for name in [*names, *held]:
        if name not in t.structure.input_names:
            raise ValueError(f"unknown input {name!r} (inputs: {known})")
    if not names:
        raise ValueError(f"a structure's sweep spans at least one of its inputs ({known})")
    f = np.asarray(node_loads(t, loads), dtype=float)
    if f.shape != t.loads.shape or not np.all(np.isfinite(f)):
        raise ValueError(f"a sweep takes finite node loads {t.loads.shape}, got {f.shape}")
    config = {"solver": "tensegrity.solve", "structure": t.structure.to_dict(), "axes": names, "inputs": held,
              "loads": f.tolist()}  # fmt: skip
    opts = subject.solver_options(options, criterion=criterion)
    return subject_solver(t, None, f, opts, config, lambda points: {**held, **dict(zip(names, points.T, strict=True))})


def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None) -> tuple[int, int]:  # fmt: skip
    """Join a multi-process run (``jax.distributed.initialize``) when there is one; call it before any
    other jax work. Explicit arguments win, then ``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES``,
    ``JAX_PROCESS_ID``, then a SLURM step of several tasks (``srun``: JAX reads SLURM_* itself). Without
    any of these, nothing happens (one process). Returns (jax.process_index(), jax.process_count())."""
    env = os.environ
    coordinator_address = coordinator_address or env.get("JAX_COORDINATOR_ADDRESS")
    if num_processes is None and env.get("JAX_NUM_PROCESSES"):
        num_processes = int(env["JAX_NUM_PROCESSES"])
    if process_id is None and env.get("JAX_PROCESS_ID"):
        process_id = int(env["JAX_PROCESS_ID"])
    slurm = "SLURM_STEP_NODELIST" in env and int(env.get("SLURM_NTASKS", "1")) > 1
    if not jax.distributed.is_initialized() and (coordinator_address or slurm):
        jax.distributed.initialize(coordinator_address, num_processes, process_id)
    return jax.process_index(), jax.process_count()


# --- the sweep and the loader ------------------------------------------------------------------------


def sweep(
    out,
    grid: Grid,
    solver: ChunkSolver | None = None,
    *,
    chunk: int = DEFAULT_CHUNK,
    resume: bool = False,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Solve every point of ``grid`` with ``solver`` (default :func:`pups3`: the 3-PUPS with the paper's
    parameters) into the folder ``out``, ``chunk`` points per file; returns a summary (keys of
    ``tensejax sweep --json``). ``progress(1)`` is called per chunk of this process's share.

    resume: skip the chunks whose file matches a recorded checksum and recompute the others (missing,
    half-written, corrupted). Without it a folder already holding this sweep is refused, as is (always)
    a folder holding a sweep of another grid, configuration or chunk size (ValueError).
    Under ``jax.distributed`` each process solves chunks p, p + N, ... (``out`` on a shared file system).
    """
    t0 = time.perf_counter()
    solver = pups3() if solver is None else solver
    if not isinstance(grid, Grid) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"sweep needs a tensejax.sweep.Grid and an integer chunk >= 1, got {type(grid)}, {chunk!r}")
    chunk = int(chunk)  # not clamped to a small grid: a padded chunk costs less than compiling another shape
    n = chunk_count(grid.size, chunk)
    out = Path(out)
    manifest = {"format": FORMAT, "grid": grid.to_json(), "config": solver.config, "chunk": chunk, "chunks": n}
    manifest = json.loads(to_json(manifest))  # as it reads back from disk (tuples to lists)
    coordinate(out, manifest, resume)
    rank, size = jax.process_index(), jax.process_count()
    recorded = recorded_chunks(out, read_manifest(out) or manifest) if resume else {}
    counts: dict[int, int] = {}
    written = skipped = redone = 0
    with open(out / f"journal-{rank}.jsonl", "a") as journal:
        for k in range(rank, n, size):
            path, tmp = chunk_path(out, k), chunk_path(out, k).with_suffix(".npz.tmp")
            arrays = read_chunk(out, k, recorded.get(k, set())) if resume else None
            if arrays is None:
                redone += int(resume and (path.exists() or tmp.exists()))
                tmp.unlink(missing_ok=True)
                a, b = k * chunk, min((k + 1) * chunk, grid.size)
                points = grid.points(a, b)
                points = np.concatenate([points, np.repeat(points[-1:], chunk - (b - a), axis=0)])  # one shape
                arrays = {name: v[: b - a] for name, v in named_leaves(solver.solve(points)).items()}
                buffer = io.BytesIO()
                np.savez(buffer, **arrays)
                data = buffer.getvalue()
                write_atomic(path, data)
                journal.write(json.dumps({"chunk": k, "sha256": hashlib.sha256(data).hexdigest()}) + "\n")
                journal.flush()
                os.fsync(journal.fileno())
                written += 1
            else:
                skipped += 1
            if "status" in arrays:
                for code, c in zip(*np.unique(arrays["status"], return_counts=True), strict=True):
                    counts[int(code)] = counts.get(int(code), 0) + int(c)
            if progress is not None:
                progress(1)
    barrier("done")
    complete = consolidate(out, manifest) if rank == 0 else None

    return {
        "out": str(out),
        "points": grid.size,
        "chunk": chunk,
        "chunks": n,
        "written": written,
        "skipped": skipped,
        "redone": redone,
        "complete": complete == n if rank == 0 else None,
        "statuses": {Status(c).name.lower(): counts[c] for c in sorted(counts)},
        "seconds": time.perf_counter() - t0,
        "process_index": rank,
        "process_count": size,
    }


def load(out, *, mmap: bool = False, verify: bool = True) -> dict[str, np.ndarray]:
    """The whole grid's results of the sweep in ``out``: field name (``x``, ``nodes.A``, ``status``, ...)
    -> array of shape ``grid.shape + field shape``. ``verify`` checks every chunk's SHA-256 (ValueError
    naming the chunk if one is missing or corrupted). With ``mmap`` the arrays are assembled once,
    chunk by chunk, into ``out/arrays/<field>.npy`` and returned memory-mapped (read-only): memory stays
    bounded whatever the grid size."""
    out = Path(out)
    manifest = read_manifest(out)
    if manifest is None or manifest.get("format") != FORMAT:
        raise ValueError(f"{out} holds no tensejax sweep (no manifest.json of format {FORMAT})")
    shape, n, chunk = tuple(manifest["grid"]["shape"]), manifest["chunks"], manifest["chunk"]
    size = math.prod(shape)
    rec = recorded_chunks(out, manifest)
    missing = [k for k in range(n) if k not in rec]
    if missing:
        raise ValueError(
            f"{out}: the sweep is incomplete ({len(missing)} of {n} chunks missing, first {missing[0]}); "
            "run it again with --resume"
        )
    stamp = hashlib.sha256(to_json({str(k): sorted(v) for k, v in sorted(rec.items())}).encode()).hexdigest()
    target = out / "arrays"
    if mmap and _read_stamp(target) == stamp:
        return {p.stem: np.load(p, mmap_mode="r") for p in sorted(target.glob("*.npy"))}
    build = out / f"arrays.tmp-{os.getpid()}" if mmap else None
    result: dict[str, np.ndarray] = {}
    for k in range(n):
        arrays = read_chunk(out, k, rec[k] if verify else None)
        if arrays is None:
            raise ValueError(
                f"{out}: chunk {k} is missing or corrupted (checksum mismatch); run the sweep again with --resume"
            )
        if not result:
            if build is not None:
                shutil.rmtree(build, ignore_errors=True)
                build.mkdir()
            for name, v in arrays.items():
                full = shape + v.shape[1:]
                if build is not None:
                    result[name] = np.lib.format.open_memmap(build / f"{name}.npy", "w+", v.dtype, full)
                else:
                    result[name] = np.empty(full, v.dtype)
        for name, v in arrays.items():
            result[name].reshape((size,) + v.shape[1:])[k * chunk : k * chunk + len(v)] = v
    if build is None:
        return result
    for v in result.values():
        v.flush()
    del result
    (build / "stamp").write_text(stamp)
    with contextlib.suppress(FileNotFoundError):
        shutil.rmtree(target)
    os.replace(build, target)
    return {p.stem: np.load(p, mmap_mode="r") for p in sorted(target.glob("*.npy"))}


def _read_stamp(target: Path) -> str | None:
    try:
        return (target / "stamp").read_text()
    except FileNotFoundError:
        return None
