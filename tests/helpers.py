"""Shared test helpers: central differences with every perturbed point in one batch; what a call traces and
compiles."""

import jax
import numpy as np

TRACE, COMPILE = "/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/backend_compile_duration"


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


def central_differences_4(f_batch, x, h: float) -> np.ndarray:
    """As :func:`central_differences` with the fourth-order stencil (f(x - 2h) - 8 f(x - h) + 8 f(x + h)
    - f(x + 2h)) / 12 h, the batch x +- h e_i then x +- 2h e_i (4n, n) in one call. Error O(h^4 |f^(5)|)
    from truncation plus O(eps |f| / h) from rounding: h ~ 1e-3 reaches ~1e-12 where h^2 needs 1e-5."""
    y = np.asarray(f_batch(np.concatenate([plus_minus(x, h), plus_minus(x, 2 * h)])))
    near, far = y[: 2 * len(x)], y[2 * len(x) :]
    return np.moveaxis((8 * (near[0::2] - near[1::2]) - (far[0::2] - far[1::2])) / (12 * h), 0, -1)


def compiled_by(f, *args, **kwargs) -> tuple[object, list[str]]:
    """``f(*args, **kwargs)`` and the names of the JAX monitoring events it caused among :data:`TRACE` and
    :data:`COMPILE` (empty: every program it ran was already traced and compiled in this process)."""
    events = []
    listener = lambda name, seconds, **_: events.append(name) if name in (TRACE, COMPILE) else None  # noqa: E731
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        return f(*args, **kwargs), events
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
