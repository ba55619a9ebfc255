"""A described structure as a :class:`~tensejax.analyses.subject.Subject`: its users' arguments (inputs by name,
:class:`~tensejax.models.arrays.StructureParams`, node loads by node) checked and broadcast, for either engine (the
dense one, :class:`~tensejax.analyses.tensegrity.Tensegrity`; the sparse one, :class:`~tensejax.analyses.large.Large`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..engine.batch import broadcast_leaves, broadcast_to
from ..models import arrays
from ..models.nodal import StructureParams
from .subject import Subject


class Described(Subject):
    """A prepared structure (fields ``structure``, ``layout``, ``params``, ``loads``, ``inputs``): inputs
    (..., n_inputs) or a dict name -> value(s), params a :class:`StructureParams` (None: the described ones), node
    loads (..., N, 3) or a dict node -> force (None: the described ones), output points (..., 3) for the inverse
    problem; :meth:`pad` puts them in the engine's form."""

    def arguments(self, target, params, loads, inverse: bool = False):
        target = output_targets(self, target) if inverse else inputs_of(self, target)
        u, p, f, shape = broadcast(self, target, params, node_loads(self, loads))
        return (u, *self.pad(p, f), shape)

    def pad(self, params, loads):
        """Params and node loads in the engine's form (default: as they are)."""
        return params, loads

    def path(self, path):
        return inputs_of(self, path)


def inputs_of(t, inputs) -> jax.Array:
    """Inputs as an array (..., n_inputs) from None (the described ones), a dict name -> value(s) (the
    others stay as described) or an array."""
    names = t.structure.input_names
    if inputs is None:
        return t.inputs
    if isinstance(inputs, dict):
        unknown = set(inputs) - set(names)
        if unknown:
            raise ValueError(f"unknown input {sorted(unknown)[0]!r} (inputs: {', '.join(names) or 'none'})")
        if not inputs:
            return t.inputs
        values = [jnp.asarray(inputs.get(n, t.inputs[k]), dtype=float) for k, n in enumerate(names)]
        shape = jnp.broadcast_shapes(*(v.shape for v in values))
        return jnp.stack([jnp.broadcast_to(v, shape) for v in values], axis=-1)
    u = jnp.asarray(inputs, dtype=float)
    if u.ndim == 0 or u.shape[-1] != len(names):
        raise ValueError(f"inputs must have shape (..., {len(names)}) ({', '.join(names)}), got {u.shape}")
    return u


def node_loads(t, loads) -> jax.Array:
    """Node loads (..., N, 3) from None (the described ones), a dict node -> [fx, fy, fz] (replacing
    the described loads) or an array."""
    if loads is None:
        return t.loads
    if isinstance(loads, dict):
        return jnp.asarray(t.structure.load_array(loads))
    f = jnp.asarray(loads, dtype=float)
    if f.shape[-2:] != t.loads.shape:
        raise ValueError(f"loads must have shape (..., {t.loads.shape[0]}, 3), got {f.shape}")
    return f


def refuse_unbalanced(lay, loads, params: StructureParams) -> None:
    """ValueError where a structure that may move rigidly gets loads that are not self-balanced
    (:func:`tensejax.models.arrays.unbalanced`); traced loads or parameters are not checked."""
    if any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves((loads, params.mass, params.gravity))):
        return
    why = arrays.unbalanced(lay, loads, params.mass, params.gravity)
    if why:
        raise ValueError(why)


def broadcast(t, u, params, loads):
    """Inputs (..., n_inputs), params (None: the described ones) and node loads (..., N, 3) broadcast to
    one batch shape, returned with it (loads that a structure free to move rigidly cannot carry are refused)."""
    params = t.params if params is None else StructureParams(*(jnp.asarray(v, dtype=float) for v in params))
    refuse_unbalanced(t.layout, loads, params)
    shape = jnp.broadcast_shapes(
        u.shape[:-1],
        loads.shape[:-2],
        *(jnp.shape(a)[: jnp.ndim(a) - jnp.ndim(b)] for a, b in zip(params, t.params, strict=True)),
    )
    params = broadcast_leaves(params, shape, StructureParams(*(jnp.ndim(b) for b in t.params)))
    return broadcast_to(u, shape + u.shape[-1:]), params, broadcast_to(loads, shape + loads.shape[-2:]), shape


def output_targets(t, x) -> jax.Array:
    """Output points (..., 3) of inverse statics, checked: the structure must name an output and have as many
    inputs as output coordinates (3)."""
    if not t.structure.output:
        raise ValueError(f"inverse statics needs an output: structure {t.structure.name!r} names no 'output' node")
    if len(t.structure.inputs) != 3:
        raise ValueError(
            f"inverse statics needs 3 inputs (one per output coordinate); {t.structure.name!r} has "
            f"{len(t.structure.inputs)}"
        )
    x = jnp.asarray(x, dtype=float)
    if x.ndim == 0 or x.shape[-1] != 3:
        raise ValueError(f"x must have shape (..., 3), got {x.shape}")
    return x
