"""Projectors onto the contact manifold, behind one interface and chosen by name."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from toolkit.constraint import ContactConstraint
from toolkit.errors import UnknownNameError
from toolkit.model import CoupledModel
from toolkit.projectors.analytic import AnalyticProjector
from toolkit.projectors.base import FAILURE_REASONS, ProjectionResult, Projector
from toolkit.projectors.dls import DLSProjector
from toolkit.projectors.handshake import HandshakeProjector
from toolkit.robot_ik import RobotIK

ProjectorBuilder = Callable[[CoupledModel, ContactConstraint, RobotIK], Projector]
PROJECTORS: Mapping[str, ProjectorBuilder] = MappingProxyType(
    {
        "analytic": AnalyticProjector,
        "dls": lambda model, constraint, _ik: DLSProjector(model, constraint),
        "handshake": HandshakeProjector,
    }
)
PROJECTOR_NAMES: tuple[str, ...] = tuple(sorted(PROJECTORS))


def build_projector(
    name: str, model: CoupledModel, constraint: ContactConstraint, ik: RobotIK
) -> Projector:
    """A new projector by name (one of `PROJECTOR_NAMES`); raises `UnknownNameError` otherwise."""
    if name not in PROJECTORS:
        raise UnknownNameError("projector", name, PROJECTOR_NAMES)
    return PROJECTORS[name](model, constraint, ik)


__all__ = [
    "FAILURE_REASONS",
    "PROJECTORS",
    "PROJECTOR_NAMES",
    "AnalyticProjector",
    "DLSProjector",
    "HandshakeProjector",
    "ProjectionResult",
    "Projector",
    "ProjectorBuilder",
    "build_projector",
]
