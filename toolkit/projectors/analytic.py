"""Analytic projector: the manifold parameterised by the arm's configuration.

``q_H`` (clipped to the range of motion) -> human grasp pose by forward kinematics -> the UR5's
closed-form inverse kinematics -> the in-limit branch nearest the seed's ``q_R``. One step, exact
to machine precision, a few tens of microseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolkit.constraint import finite_state
from toolkit.projectors.base import ProjectionResult, ProjectorBase
from toolkit.robot_ik import RobotIK


@dataclass(eq=False)
class AnalyticProjector(ProjectorBase):
    """Keep the arm where it is, solve the robot in closed form (branch nearest the seed)."""

    name = "analytic"
    ik: RobotIK

    def transform_grasp_human_to_world(self, q_H: np.ndarray) -> np.ndarray:
        """4x4 world pose of ``grasp_human`` for arm angles ``q_H`` (4,) [rad]."""
        x = np.zeros(10)
        x[6:] = q_H
        return self.model.transform_grasp_human_to_world(x).homogeneous

    def robot_for_arm(self, q_H: np.ndarray, seed_q_R: np.ndarray) -> tuple[np.ndarray | None, str]:
        """Robot angles holding the arm at ``q_H`` nearest ``seed_q_R``, or None and a reason."""
        T = self.transform_grasp_human_to_world(q_H)
        branches = self.ik.branches(T)
        if branches.shape[0] == 0:
            return None, "unreachable"
        sol = self.ik.nearest(T, seed_q_R, branches)
        if sol is None:
            return None, "robot_limits"
        return sol.q, ""

    def project(self, x: object) -> ProjectionResult:
        m = self.model
        x = finite_state(m, x)
        q_H = np.clip(x[6:], m.x_lower[6:], m.x_upper[6:])
        q_R, reason = self.robot_for_arm(q_H, x[:6])
        return self.result(np.concatenate([x[:6] if q_R is None else q_R, q_H]), 1, reason)
