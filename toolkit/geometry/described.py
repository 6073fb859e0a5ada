"""What the geometry backends read of a model of both chains, as a protocol.

`toolkit.CoupledModel` is one; the backends name this protocol instead of the model, so that the
model builds its descriptions from its Pinocchio models (`KinematicTree.from_pinocchio`,
`CollisionSet.from_geometry`) and the arrow between the two runs one way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from toolkit.geometry.collision_set import CollisionSet
from toolkit.geometry.tree import KinematicTree


class Described(Protocol):
    """A model of both chains as the geometry backends see it.

    Attributes:
        tree: Its kinematic tree.
        collision_set: Its collision bodies and checked pairs.
        geom_model: Its coal geometry (a ``pinocchio.GeometryModel``), one object per body.
        pairs: The checked pairs (``.first``, ``.second``: owner names), in `collision_set` order.
        scene: The scene (its ``obstacles`` have a ``name`` and a ``kind``).
    """

    @property
    def tree(self) -> KinematicTree: ...

    @property
    def collision_set(self) -> CollisionSet: ...

    geom_model: Any
    pairs: Sequence[Any]
    scene: Any
