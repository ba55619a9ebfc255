"""What every section of the report shares: the run's context (the paper's parameters and an output
folder), a row of the table, and saving a figure."""

from __future__ import annotations

import os
from typing import NamedTuple

from ..models.pups3 import Params
from ..views import plot


class Context(NamedTuple):
    """What every row and figure shares: the paper's parameters and the output folder (a section may run in
    another process: the context is all it is given)."""

    params: Params
    out: str


def context(out: str) -> Context:
    return Context(Params(), out)


def row(claim, where, paper, ours, agreed: bool, note: str) -> dict:
    return {
        "claim": claim,
        "where": where,
        "paper": paper,
        "tensejax": ours,
        "verdict": "agreed" if agreed else "differs",
        "note": note,
    }


def save(fig, ctx: Context, name: str) -> list[str]:
    """Write ``fig`` as ``name``.png and ``name``.pdf into the output folder."""
    fig.savefig(os.path.join(ctx.out, f"{name}.png"), dpi=130, bbox_inches="tight")
    plot.save(fig, os.path.join(ctx.out, f"{name}.pdf"))
    return [f"{name}.png", f"{name}.pdf"]
