"""The paper-versus-tensejax report: one row per claim of the paper, each computed by the run that
writes it, and the figures of ``tensejax reproduce``.

Each section returns its rows and the names of the figures it wrote. A row is a dict: ``claim``,
``where`` (section / equation / figure), ``paper`` (the paper's value), ``tensejax`` (ours),
``verdict`` (``agreed`` or ``differs``) and ``note`` (how it was computed, why it differs).
"""

from __future__ import annotations

import datetime
import os
import platform
import time
from collections.abc import Callable

import jax

from . import beyond, paper
from .context import Context, context
from .markdown import write_report

SECTIONS: list[Callable[[Context], tuple[list[dict], list[str]]]] = [
    paper.section_closed_forms,
    paper.section_forces,
    paper.section_stiffness,
    paper.section_workspace,
    paper.section_stability,
    beyond.section_beyond_the_paper,
    beyond.section_reinforced,
]


def reproduce(out: str, progress=None) -> dict:
    """Run every row and figure of the report into ``out``; return ``{"rows", "figures", "meta"}``."""
    os.makedirs(out, exist_ok=True)
    start = time.perf_counter()
    ctx = context(out)
    seconds = {"context": time.perf_counter() - start}
    rows, figures = [], []
    for section in SECTIONS:
        start = time.perf_counter()
        r, f = section(ctx)
        seconds[section.__name__.removeprefix("section_")] = time.perf_counter() - start
        rows += r
        figures += f
        if progress is not None:
            progress.update(1)
    meta = {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {jax.devices()[0].platform}",
        "jax": jax.__version__,
        "seconds": {k: round(v, 1) for k, v in seconds.items()},
    }
    write_report(rows, figures, out, meta)
    return {"rows": rows, "figures": figures, "meta": meta}
