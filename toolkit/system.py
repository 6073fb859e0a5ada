"""`CoupledSystem`: the scene's model, constraint, validity checker and projectors, built once."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from toolkit.constraint import ContactConstraint
from toolkit.errors import StateError
from toolkit.model import CoupledModel
from toolkit.projectors import AnalyticProjector, Projector, build_projector
from toolkit.robot_ik import RobotIK
from toolkit.scene import Scene, load_scene
from toolkit.validity import ValidityChecker, ValidityResult


class CoupledSystem:
    """Everything the planners need about one scene.

    Attributes:
        scene, model, constraint, validity, ik: The scene and the objects built from it.
    """

    def __init__(self, scene: Scene | str | Path) -> None:
        self.scene = scene if isinstance(scene, Scene) else load_scene(scene)
        self.model = CoupledModel(self.scene)
        self.constraint = ContactConstraint(self.model)
        self.validity = ValidityChecker(self.model, self.constraint, self.scene.tolerances)
        self.ik = RobotIK(self.model)
        self._analytic = AnalyticProjector(self.model, self.constraint, self.ik)

    def projector(self, name: str) -> Projector:
        """A new projector by name (one of `PROJECTOR_NAMES`; `UnknownNameError` otherwise)."""
        return build_projector(name, self.model, self.constraint, self.ik)

    def is_valid(self, x: object) -> ValidityResult:
        """Validity of a state (raises `StateError` for a wrong shape or NaN)."""
        arr = self.model.check_state(x, limits=False)
        return self.validity.is_valid(arr)

    def rest_state(self) -> np.ndarray:
        """The scene's rest pose: the arm at rest, the robot on the branch nearest its rest seed."""
        q_H = np.array(self.scene.human.rest_rad)
        q_R, reason = self._analytic.robot_for_arm(q_H, np.array(self.scene.robot.rest_seed_rad))
        if q_R is None:
            raise StateError(f"the robot cannot hold the arm at its rest pose ({reason})", "rest")
        return np.concatenate([q_R, q_H])
