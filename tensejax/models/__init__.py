"""The models the engine solves: the 3-PUPS of Arsenault and Gosselin (:mod:`~tensejax.models.pups3`, with the
closed forms of Sec. 4 in :mod:`~tensejax.models.pups3_closed`) and the nodal model of any described
structure (:mod:`~tensejax.models.nodal`).
"""
