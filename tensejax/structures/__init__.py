"""Structures as users describe them: the description format and its validation, the builder
(:mod:`~tensejax.structures.description`, also ``tensejax.structure``) and the shipped examples.
"""
