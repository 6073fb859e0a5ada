"""Projectors onto the contact manifold, behind one interface and chosen by name."""

from toolkit.projectors.analytic import AnalyticProjector
from toolkit.projectors.base import FAILURE_REASONS, ProjectionResult, Projector
from toolkit.projectors.dls import DLSProjector
from toolkit.projectors.handshake import HandshakeProjector

PROJECTOR_NAMES: tuple[str, ...] = ("analytic", "dls", "handshake")

__all__ = [
    "FAILURE_REASONS",
    "PROJECTOR_NAMES",
    "AnalyticProjector",
    "DLSProjector",
    "HandshakeProjector",
    "ProjectionResult",
    "Projector",
]
