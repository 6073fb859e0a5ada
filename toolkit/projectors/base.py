"""The projector interface: map a state onto the contact manifold, report how it went."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

FAILURE_REASONS: tuple[str, ...] = (
    "unreachable",  # no robot inverse-kinematics branch reaches the human grasp pose
    "robot_limits",  # every branch that reaches it is outside the robot's joint limits
    "not_converged",  # iterations ran out above the tolerance
)


@dataclass(frozen=True)
class ProjectionResult:
    """Outcome of one projection.

    Attributes:
        x: The projected state (10,) [rad]; the last iterate when ``success`` is False.
        success: True when the contact residual is below the projector's tolerance.
        iterations: Outer iterations used.
        residual_pos_m: Final contact position error [m].
        residual_rot_rad: Final contact orientation error [rad].
        reason: ``""`` on success, else one of `FAILURE_REASONS`.
    """

    x: np.ndarray
    success: bool
    iterations: int
    residual_pos_m: float
    residual_rot_rad: float
    reason: str = ""


class Projector(Protocol):
    """Maps a state (10,) onto the contact manifold, keeping every joint within its limits."""

    name: str

    def project(self, x: np.ndarray) -> ProjectionResult:
        """Project ``x``; never raises for an unprojectable state, reports it instead."""
        ...
