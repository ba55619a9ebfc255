"""The report's files: ``report.md`` (the table, then the notes and the figures) and ``report.json``."""

from __future__ import annotations

import json
import math
import os

import numpy as np


def _fmt(v) -> str:
    """A table cell: numbers to 6 significant digits, pipes escaped for Markdown."""
    text = f"{v:.6g}" if isinstance(v, float) else str(v)
    return text.replace("|", "\\|")


def write_report(rows: list[dict], figures: list[str], out: str, meta: dict) -> None:
    """``report.md`` (a table, then the notes) and ``report.json`` in ``out``."""
    with open(os.path.join(out, "report.json"), "w") as f:
        json.dump({"meta": meta, "rows": rows, "figures": figures}, f, indent=2, default=_json_default)
    lines = [
        "# tensejax versus Arsenault & Gosselin, 3-PUPS",
        "",
        f"Computed by `tensejax reproduce` ({meta['date']}, {meta['machine']}, jax {meta['jax']}, "
        f"{meta['jobs']} processes); every number below was computed by this run. Seconds per section: "
        + ", ".join(f"{k} {v:g}" for k, v in meta["seconds"].items())
        + ".",
        "",
        "| # | claim | where | paper | tensejax | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows, 1):
        lines.append(
            f"| {i} | {r['claim']} | {r['where']} | {_fmt(r['paper'])} | {_fmt(r['tensejax'])} | {r['verdict']} |"
        )
    lines += ["", "## Notes", ""]
    lines += [f"{i}. **{r['claim']}** ({r['where']}): {r['note']}" for i, r in enumerate(rows, 1)]
    lines += ["", "## Figures", ""] + [f"- `{name}`" for name in figures]
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write("\n".join(lines) + "\n")


def _json_default(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    raise TypeError(type(v))
