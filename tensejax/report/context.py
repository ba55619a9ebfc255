"""What every section of the report shares: the run's context (the paper's parameters, an output
folder, a sample of unloaded equilibria), a row of the table, and saving a figure."""

from __future__ import annotations

import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import closed, plot, statics
from ..mechanisms.pups3 import Params


class Context(NamedTuple):
    """What every row and figure shares: the paper's parameters, an output folder, a sample of
    actuator inputs inside the workspace and their unloaded equilibria."""

    params: Params
    out: str
    rho: np.ndarray
    eq: object


def context(out: str, n_sample: int = 1000, seed: int = 0) -> Context:
    params = Params()
    rng = np.random.default_rng(seed)
    rho = rng.uniform(1.5, 3.0, (4 * n_sample, 3))
    inside = np.asarray(jax.vmap(closed.S1, (0, None))(jnp.asarray(rho), params.L)) > 0
    rho = rho[inside][:n_sample]
    # reached by the paper's actuator-path continuation from psi_0 = [2, 2, 2] (Sec. 3.1), so the
    # numerical equilibria are not seeded with the closed form they are compared with
    return Context(params, out, rho, statics.solve(rho, params, start=np.full(3, 2.0)))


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
