"""Structures as users describe them (``tensejax.structure``): the description format, its validation and the
builder (:mod:`~tensejax.structures.description`), the shipped examples, other tools' formats
(:mod:`~tensejax.structures.formats`), and generators of the classic large
structures (:mod:`~tensejax.structures.generators`).
"""

from .description import (
    EXAMPLES,
    MEMBER_TYPES,
    SUPPORTS,
    Builder,
    Member,
    Structure,
    example_path,
    examples,
    from_dict,
    load,
)
from .formats import from_compas, from_matrices, to_compas, to_matrices
from .generators import dome, net, tower

__all__ = [
    "EXAMPLES",
    "MEMBER_TYPES",
    "SUPPORTS",
    "Builder",
    "Member",
    "Structure",
    "example_path",
    "dome",
    "examples",
    "from_compas",
    "from_dict",
    "from_matrices",
    "load",
    "net",
    "to_compas",
    "to_matrices",
    "tower",
]
