"""The engine: the model interface (:mod:`~tensejax.engine.model`), the KKT system and its linear algebra,
load continuation, the one-point solve with its implicit derivatives, batching and sharding, and the
persistent caches. It knows no mechanism: every function takes a :class:`~tensejax.engine.model.Model`.
"""
