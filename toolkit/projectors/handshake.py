"""The paper's alternating "handshake" projector.

robot FK -> human IK toward the robot-implied contact (damped least squares on the 4 arm joints,
clipped to the range of motion, position weighted over orientation) -> human FK -> robot IK for the
human-implied grasp pose -> repeat until the residual and the update are below tolerance. The robot
IK step uses the UR5's closed form (branch nearest the current ``q_R``) where the original ran 50
numerical iterations; the human IK is numerical, as in the original.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from toolkit.constraint import finite_state
from toolkit.geometry.numpy_kinematics import DLSEvaluation, damped_least_squares
from toolkit.projectors.base import ProjectionResult, ProjectorBase
from toolkit.robot_ik import RobotIK


@dataclass(eq=False)
class HandshakeProjector(ProjectorBase):
    """Alternate human IK and robot IK until the grasp frames agree."""

    name = "handshake"
    ik: RobotIK
    max_outer: int = 10
    human_ik_iterations: int = 50
    orientation_weight_m: float = 0.05
    damping: float = 1e-4
    _h_cols: np.ndarray = field(init=False, repr=False)  # the arm's velocity columns

    def __post_init__(self) -> None:
        self._h_cols = self.model.v_index[6:]

    def human_ik(self, q_H: np.ndarray, T_target: pin.SE3, q_R: np.ndarray) -> np.ndarray:
        """Arm angles whose grasp frame best matches ``T_target`` (weighted), within the ROM:
        `damped_least_squares` on the grasp frame's local error ``log6(T_h^-1 T_target)``."""
        m = self.model
        x = np.concatenate([q_R, q_H])

        def evaluate(q: np.ndarray) -> DLSEvaluation:
            x[6:] = q[0]
            pin.computeJointJacobians(m.model, m.data, m.q_from_x(x))
            pin.updateFramePlacements(m.model, m.data)
            e = pin.log6(m.data.oMf[m.frame_grasp_human].actInv(T_target)).vector
            J = pin.getFrameJacobian(m.model, m.data, m.frame_grasp_human, pin.LOCAL)
            norms = np.array([[np.linalg.norm(e[:3])], [np.linalg.norm(e[3:])]])
            return DLSEvaluation(norms[0], norms[1], e[None], J[None, :, self._h_cols], None)

        q, _, _ = damped_least_squares(
            evaluate,
            q_H[None],
            m.x_lower[6:],
            m.x_upper[6:],
            iterations=self.human_ik_iterations,
            orientation_weight_m=self.orientation_weight_m,
            damping=self.damping,
            tol_pos_m=0.1 * self.tol_pos_m,
            tol_rot_rad=1e-9,
            step_tol_rad=1e-10,
        )
        return q[0]

    def project(self, x: object) -> ProjectionResult:
        m = self.model
        cur = finite_state(m, x).copy()
        cur[6:] = np.clip(cur[6:], m.x_lower[6:], m.x_upper[6:])
        for it in range(1, self.max_outer + 1):
            T_r = m.transform_grasp_robot_to_world(cur)
            q_H = self.human_ik(cur[6:], T_r, cur[:6])
            hx = np.concatenate([cur[:6], q_H])
            T_h = m.transform_grasp_human_to_world(hx).homogeneous
            branches = self.ik.branches(T_h)
            if branches.shape[0] == 0:
                return self.result(cur, it, "unreachable")
            sol = self.ik.nearest(T_h, cur[:6], branches)
            if sol is None:
                return self.result(cur, it, "robot_limits")
            new = np.concatenate([sol.q, q_H])
            update = np.abs(new - cur).max()
            cur = new
            err = self.constraint.error(cur)
            if err.pos_m <= self.tol_pos_m and err.rot_rad <= self.tol_rot_rad and update < 1e-6:
                return ProjectionResult(cur, True, it, err.pos_m, err.rot_rad)
        return self.result(cur, self.max_outer)
