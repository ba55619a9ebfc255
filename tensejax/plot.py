"""Matplotlib figures: the paper's Figs. 5-9 and the figures it could not make.

Every function takes computed results (never recomputes), returns the ``matplotlib.figure.Figure``,
labels its axes with units and states the normalisation (forces and stiffness divided by K).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def save(fig, path) -> None:
    """Write ``fig`` to ``path`` (format from the suffix) and close it."""
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
