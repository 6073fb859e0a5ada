"""The projector interface: map a state onto the contact manifold, report how it went."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from toolkit.constraint import ContactConstraint
from toolkit.model import CoupledModel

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

    def project(self, x: object) -> ProjectionResult:
        """Project ``x``; never raises for an unprojectable state, reports it instead (a state of
        the wrong shape or with NaN or infinite values raises `StateError`)."""
        ...


@dataclass(eq=False)
class ProjectorBase:
    """What every projector holds: the model, the contact constraint and the success tolerances.

    Attributes:
        model, constraint: The coupled model and its contact constraint.
        tol_pos_m: Success tolerance on the contact position error [m].
        tol_rot_rad: Success tolerance on the contact orientation error [rad].
    """

    name: ClassVar[str]
    model: CoupledModel
    constraint: ContactConstraint
    tol_pos_m: float = field(default=1e-6, kw_only=True)
    tol_rot_rad: float = field(default=1e-6, kw_only=True)

    def result(self, x: np.ndarray, iterations: int, reason: str = "") -> ProjectionResult:
        """Outcome at ``x``: a failure for a given ``reason``, else success iff within tolerance."""
        err = self.constraint.error(x)
        ok = not reason and err.pos_m <= self.tol_pos_m and err.rot_rad <= self.tol_rot_rad
        reason = "" if ok else reason or "not_converged"
        return ProjectionResult(x, ok, iterations, err.pos_m, err.rot_rad, reason)
