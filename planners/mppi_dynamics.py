"""`ArmFollowingDynamics`: MPPI's model of the loop ("clamp by human"): the robot moves, the arm
follows the grasp.

Controls are robot joint increments ``u`` (6,) (the samples' at most ``control_limit_rad`` per
joint and step): ``q_R <- clip(q_R + u)`` to the robot's limits; the arm follows the grasp:
damped-least-squares steps of the human IK (`NumpyKinematics.human_ik`, warm-started at the
previous ``q_H``, clipped to the range of motion) toward the robot's ``grasp_robot`` pose; then
damped-least-squares steps of the robot toward the arm's ``grasp_human`` pose, as the original
re-solved the robot after the human (robot FK, human IK, human FK, robot IK). The arm's IK is the
original's PyBullet IK: a radian weighed as a metre (``human_ik_orientation_weight_m``), damped as
Buss's damped least squares (``human_ik_damping``), 50 steps. The damping matters near the
shoulder's coordinate singularity (90 degrees of abduction, where the flexion and
external-rotation axes align): nearly undamped steps there swing both angles by about a radian
for a 0.05 rad robot command, and the arm can come out on the far side of its range. Batched over
any number of states.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np

from planners.mppi_options import MPPIOptions

if TYPE_CHECKING:
    from toolkit.geometry import NumpyKinematics

CONVERGED_ROBOT_ITERATIONS = 10  # robot re-solve steps of a converged rollout (the nominal's)


class RolloutDeadlineError(Exception):
    """A rollout reached the search's deadline (`ArmFollowingDynamics.deadline`)."""


class ArmFollowingDynamics:
    """States after robot increments, the arm following (see the module docstring).

    Args:
        kinematics: The model's batched kinematics.
        x_lower, x_upper: The state's limits (10,) [rad].
        options: The MPPI settings (orientation weight, rollout IK iterations).
    """

    def __init__(
        self,
        kinematics: NumpyKinematics,
        x_lower: np.ndarray,
        x_upper: np.ndarray,
        options: MPPIOptions,
    ) -> None:
        self.kinematics = kinematics
        self._lo, self._hi = x_lower[:6].copy(), x_upper[:6].copy()
        self.options = options
        self.deadline = math.inf  # `time.perf_counter` value at which a rollout stops

    def __call__(
        self,
        x: np.ndarray,
        u: np.ndarray,
        human_iterations: int,
        robot_iterations: int,
        step_tol_rad: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States (N, 10) after robot increments ``u`` (N, 6) [rad], and the grasp mismatch.

        Returns ``(x_next, e_pos_m, e_rot_rad)``: the mismatch (N,) between the commanded robot
        grasp pose and the arm's after it followed, before the robot re-solve. Rollouts run a
        fixed number of IK steps (``step_tol_rad = 0``); an executed step stops the human IK once
        its steps fall below ``step_tol_rad``.
        """
        kin = self.kinematics
        out = np.array(x, dtype=float)
        out[:, :6] = np.clip(out[:, :6] + u, self._lo, self._hi)
        R_r, p_r = kin.grasp_robot_pose(out)
        ik = kin.human_ik(
            out,
            R_r,
            p_r,
            iterations=human_iterations,
            orientation_weight_m=self.options.human_ik_orientation_weight_m,
            damping=self.options.human_ik_damping,
            tol_pos_m=0,
            tol_rot_rad=0,
            step_tol_rad=step_tol_rad,
        )
        out[:, 6:] = ik.q
        if robot_iterations > 0:
            rk = kin.robot_ik(
                out,
                ik.R,
                ik.p,
                iterations=robot_iterations,
                tol_pos_m=0,
                tol_rot_rad=0,
                evaluate_last=False,
            )
            out[:, :6] = rk.q
        return out, ik.pos_error_m, ik.rot_error_rad

    def follow(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States (N, 10) after increments ``u`` (N, 6) with the rollouts' IK iterations."""
        o = self.options
        return self(x, u, o.rollout_human_ik_iterations, o.rollout_robot_iterations)[0]

    def rollout(
        self, x0: np.ndarray, V: np.ndarray, converged: bool = False
    ) -> tuple[np.ndarray, ...]:
        """States (K, H, 10) and grasp mismatches (K, H) of control sequences ``V`` (K, H, 6).

        Samples run the rollouts' few IK iterations; ``converged`` runs the arm's IK as an
        executed step does (as the original's clamp always did) and `CONVERGED_ROBOT_ITERATIONS`
        robot re-solve steps: for the nominal, whose steps are the guide's, not the samples'.
        """
        o = self.options
        K, H, _ = V.shape
        states = np.empty((K, H, 10))
        e_pos = np.empty((K, H))
        e_rot = np.empty((K, H))
        x = np.repeat(np.asarray(x0, dtype=float)[None], K, axis=0)
        human, robot, tol = o.rollout_human_ik_iterations, o.rollout_robot_iterations, 0.0
        if converged:
            human, robot, tol = o.execute_human_ik_iterations, CONVERGED_ROBOT_ITERATIONS, 1e-10
        for t in range(H):
            if time.perf_counter() > self.deadline:  # one update can take seconds
                raise RolloutDeadlineError
            x, e_pos[:, t], e_rot[:, t] = self(x, V[:, t], human, robot, step_tol_rad=tol)
            states[:, t] = x
        return states, e_pos, e_rot
