"""Structures as users describe them (``tensejax.structure``): the description format, its validation and the
builder (:mod:`~tensejax.structures.description`), the shipped examples, and generators of the classic large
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
from .generators import net, tower

__all__ = [
    "EXAMPLES",
    "MEMBER_TYPES",
    "SUPPORTS",
    "Builder",
    "Member",
    "Structure",
    "example_path",
    "examples",
    "from_dict",
    "load",
    "net",
    "tower",
]
