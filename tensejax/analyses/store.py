"""The folder of a streamed sweep (:mod:`tensejax.sweep`): the manifest, one ``.npz`` file per chunk with
its SHA-256, atomic writes, and the coordination of the processes that share the folder (through the
``jax.distributed`` key-value store: process 0 opens the folder, the others wait at barriers).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path

import jax
import numpy as np

_BARRIER_MS = 7 * 24 * 3600 * 1000  # processes wait for each other at most a week (a dead one fails it sooner)
_calls = 0  # sweeps started by this process: names the coordination keys of each (SPMD: same order everywhere)


def chunk_count(size: int, chunk: int) -> int:
    return -(-size // chunk)


def chunk_path(out: Path, k: int) -> Path:
    return out / f"chunk-{k:06d}.npz"


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path, data: bytes, exclusive: bool = False) -> bool:
    """Write ``data`` to a temporary name beside ``path``, fsync, then rename it to ``path`` (replacing it,
    or with ``exclusive`` only if ``path`` does not exist: returns False then). A reader sees the old file
    or the whole new one, never a part."""
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    try:
        if exclusive:
            try:
                os.link(tmp, path)
            except FileExistsError:
                return False
        else:
            os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    _fsync_dir(path.parent)
    return True


def to_json(obj) -> str:
    return json.dumps(obj, indent=1, sort_keys=True, allow_nan=False)


def read_manifest(out: Path) -> dict | None:
    try:
        return json.loads((out / "manifest.json").read_text())
    except FileNotFoundError:
        return None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{out}/manifest.json is not a tensejax sweep manifest ({err})") from None


def _identity(manifest: dict) -> dict:
    return {k: manifest.get(k) for k in ("format", "grid", "config", "chunk", "chunks")}


def recorded_chunks(out: Path, manifest: dict) -> dict[int, set[str]]:
    """Chunk -> the checksums recorded for it: the manifest's, then every process's journal (a line cut
    short by a kill is skipped: that chunk is simply not recorded)."""
    rec: dict[int, set[str]] = {int(k): {v} for k, v in manifest.get("complete", {}).items()}
    for journal in sorted(out.glob("journal-*.jsonl")):
        for line in journal.read_text().splitlines():
            try:
                entry = json.loads(line)
                rec.setdefault(int(entry["chunk"]), set()).add(str(entry["sha256"]))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                continue
    return rec


def read_chunk(out: Path, k: int, checksums: set[str] | None) -> dict[str, np.ndarray] | None:
    """Chunk k's arrays, or None if its file is missing or its SHA-256 is not one recorded for it."""
    try:
        data = chunk_path(out, k).read_bytes()
    except FileNotFoundError:
        return None
    if checksums is not None and hashlib.sha256(data).hexdigest() not in checksums:
        return None
    with np.load(io.BytesIO(data)) as z:
        return {name: z[name] for name in z.files}


def named_leaves(tree) -> dict[str, np.ndarray]:
    """Every leaf of a result pytree by its path (``x``, ``nodes.A``, ``status``), as a NumPy array."""

    def name(key) -> str:
        return str(getattr(key, "name", getattr(key, "key", getattr(key, "idx", key))))

    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {".".join(name(k) for k in path): np.asarray(leaf) for path, leaf in leaves}


def _open(out: Path, manifest: dict, resume: bool) -> str | None:
    """Create the folder and its manifest, or check the one there: the error message, or None if the
    sweep may run."""
    out.mkdir(parents=True, exist_ok=True)
    if write_atomic(out / "manifest.json", to_json(manifest).encode(), exclusive=True):
        for journal in out.glob("journal-*.jsonl"):  # left by a sweep whose manifest was removed: not ours
            journal.unlink()
        return None
    there = read_manifest(out)
    if there is None:  # removed meanwhile
        return f"{out}: manifest.json disappeared while the sweep started; run it again"
    if _identity(there) != _identity(manifest):
        differ = [k for k in ("grid", "config", "chunk", "format") if there.get(k) != manifest.get(k)]
        return (
            f"{out} holds a different sweep ({', '.join(differ)} differ); "
            "choose another --out folder or remove that one"
        )
    if not resume:
        done = len(recorded_chunks(out, there))
        return (
            f"{out} already holds this sweep ({done} of {manifest['chunks']} chunks complete); "
            "pass --resume (resume=True) to continue it, or choose another folder"
        )
    return None


def coordinate(out: Path, manifest: dict, resume: bool) -> None:
    """Process 0 opens the folder and tells the others (through the jax.distributed coordination
    service, no collective); every process raises the same ValueError if the sweep may not run."""
    global _calls
    _calls += 1
    if jax.process_count() == 1:
        error = _open(out, manifest, resume)
    else:
        from jax._src.distributed import global_state

        key = f"tensejax/sweep/{_calls}/open"
        if jax.process_index() == 0:
            error = _open(out, manifest, resume)
            global_state.client.key_value_set(key, error or "")
        else:
            error = global_state.client.blocking_key_value_get(key, _BARRIER_MS) or None
            if error is None and read_manifest(out) is None:
                error = f"{out} is not visible from process {jax.process_index()}: --out must be a shared folder"
    if error:
        raise ValueError(error)


def barrier(name: str) -> None:
    if jax.process_count() > 1:
        from jax._src.distributed import global_state

        global_state.client.wait_at_barrier(f"tensejax/sweep/{_calls}/{name}", _BARRIER_MS)


def consolidate(out: Path, manifest: dict) -> int:
    """Merge the journals into the manifest (one checksum per chunk: the file's, where several were
    recorded) and remove them; returns the number of complete chunks. Run when no process writes."""
    rec = recorded_chunks(out, read_manifest(out) or manifest)
    complete = {}
    for k, sums in sorted(rec.items()):
        if len(sums) > 1:
            try:
                sums = {hashlib.sha256(chunk_path(out, k).read_bytes()).hexdigest()} & sums
            except FileNotFoundError:
                sums = set()
        if sums:
            complete[str(k)] = sums.pop()
    write_atomic(out / "manifest.json", to_json({**manifest, "complete": complete}).encode())
    for journal in out.glob("journal-*.jsonl"):
        journal.unlink()
    return len(complete)
