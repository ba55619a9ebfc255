"""Shared test helpers: central differences with every perturbed point in one batch."""

import numpy as np


def plus_minus(x, h: float) -> np.ndarray:
    """The 2n points x + h e_0, x - h e_0, x + h e_1, ... (x of shape (n,)) as one batch (2n, n)."""
    x = np.asarray(x, dtype=float)
    return np.tile(x, (2 * len(x), 1)) + np.kron(np.eye(len(x)), [[h], [-h]])


def central_differences(f_batch, x, h: float) -> np.ndarray:
    """d f / d x by central differences, shape f(x).shape + (n,): ``f_batch`` maps the batch
    :func:`plus_minus` (2n, n) to its 2n values (a leading axis of 2n) in one call. Error
    O(h^2 |f'''|) from truncation plus O(eps |f| / h) from rounding."""
    y = np.asarray(f_batch(plus_minus(x, h)))
    return np.moveaxis((y[0::2] - y[1::2]) / (2 * h), 0, -1)
