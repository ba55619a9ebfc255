"""The paper-versus-tensejax report: one row per claim of the paper, each computed by the run that
writes it, and the figures of ``tensejax reproduce``.

Each section returns its rows and the names of the figures it wrote. A row is a dict: ``claim``,
``where`` (section / equation / figure), ``paper`` (the paper's value), ``tensejax`` (ours),
``verdict`` (``agreed`` or ``differs``) and ``note`` (how it was computed, why it differs).
"""

from __future__ import annotations

import concurrent.futures
import datetime
import multiprocessing
import os
import platform
import time
from collections.abc import Callable

import jax

from ..engine import cache
from . import beyond, paper
from .context import Context, context
from .markdown import write_report

Section = Callable[[Context], tuple[list[dict], list[str]]]

#: the sections in the report's order
SECTIONS: list[Section] = [
    paper.section_closed_forms,
    paper.section_forces,
    paper.section_stiffness,
    paper.section_workspace,
    paper.section_stability,
    beyond.section_beyond_the_paper,
    beyond.section_reinforced,
]
#: the sections in groups that share most of their programs, each group run one after the other in one
#: process: the sections on the 3-PUPS hand model (each alone in a fresh process takes about twice as
#: long as after the others: they solve, differentiate and bracket the same model), and the reinforced
#: 3-PUPS (its two structures' programs)
GROUPS: list[list[Section]] = [SECTIONS[:6], SECTIONS[6:]]


def reproduce(out: str, progress=None, jobs: int | None = None) -> dict:
    """Run every row and figure of the report into ``out``; return ``{"rows", "figures", "meta"}``.

    The groups of :data:`GROUPS` run side by side: the first in this process, each other one in a process of
    its own (which compiles the programs it needs, or loads them from the caller's persistent compilation
    cache), ``jobs`` processes in all (default: one per core, at most one per group); ``jobs=1`` runs every
    section in this process. ``progress`` (a :class:`~tensejax.cli.progress.Progress`) advances by one per
    section done."""
    if jobs is not None and jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    jobs = min(len(GROUPS), jobs or os.cpu_count() or 1)
    os.makedirs(out, exist_ok=True)
    start = time.perf_counter()
    ctx = context(out)
    if jobs == 1:
        done = _run(SECTIONS, ctx, progress)
    else:
        spawn = multiprocessing.get_context("spawn")  # a forked process would inherit JAX's threads
        folder = jax.config.jax_compilation_cache_dir
        with concurrent.futures.ProcessPoolExecutor(jobs - 1, spawn, _start, (folder,)) as pool:
            others = [pool.submit(_run, group, ctx) for group in GROUPS[1:]]
            done = _run(GROUPS[0], ctx, progress)
            for future in concurrent.futures.as_completed(others):
                group = future.result()
                done |= group
                if progress is not None:
                    progress.update(len(group))
    rows, figures, seconds = [], [], {}
    for section in SECTIONS:
        name = section.__name__.removeprefix("section_")
        r, f, seconds[name] = done[name]
        rows += r
        figures += f
    seconds["total"] = time.perf_counter() - start
    meta = {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {jax.devices()[0].platform}",
        "jax": jax.__version__,
        "jobs": jobs,
        "seconds": {k: round(v, 1) for k, v in seconds.items()},
    }
    write_report(rows, figures, out, meta)
    return {"rows": rows, "figures": figures, "meta": meta}


def _start(folder: str | None) -> None:
    """A section process's set-up: the caller's persistent compilation cache, if it has one."""
    if folder:
        os.environ["TENSEJAX_CACHE_DIR"] = folder
        cache.enable_persistent_cache()


def _run(sections: list[Section], ctx: Context, progress=None) -> dict[str, tuple[list[dict], list[str], float]]:
    """Each section's rows, figures and seconds, by name (``section_`` left out)."""
    done = {}
    for section in sections:
        start = time.perf_counter()
        rows, figures = section(ctx)
        done[section.__name__.removeprefix("section_")] = rows, figures, time.perf_counter() - start
        if progress is not None:
            progress.update(1)
    return done
