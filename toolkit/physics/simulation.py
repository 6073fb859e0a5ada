"""Stepping the MuJoCo model of a scene under a disturbance, and reading it back as our state."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from toolkit.physics.disturbance import Disturbance
from toolkit.physics.mujoco_model import PhysicsModel

INTEGRAL_TIME_S = 0.2  # the robot's PI controller: integral gain = kp / this


class Simulation:
    """One simulated task: the robot tracks joint targets, the arm follows through the weld.

    Attributes:
        physics: The compiled model (`toolkit.physics.build_physics_model`).
        data: Its `mujoco.MjData`.
        disturbance: Applied at every step.
        push: A generalised force applied over a time window, or None (a drift injected on
            purpose).
    """

    def __init__(self, physics: PhysicsModel, disturbance: Disturbance) -> None:
        self.physics = physics
        self.data = mujoco.MjData(physics.model)
        self.disturbance = disturbance
        self._relpose = physics.model.eq_data[physics.weld].copy()
        self._arm_dofs = physics.arm_dofs
        self._robot_dofs = physics.robot_dofs
        self._robot_qpos = physics.robot_qpos
        self._reference = np.zeros(3)
        self._ki = physics.model.actuator_gainprm[physics.position_actuators, 0] / INTEGRAL_TIME_S
        self._error_integral = np.zeros(6)
        self.push: tuple[float, float, np.ndarray] | None = None  # (from [s], to [s], (10,) [N m])

    @property
    def time_s(self) -> float:
        """Simulated time since `reset` [s]."""
        return float(self.data.time)

    @property
    def timestep_s(self) -> float:
        return float(self.physics.model.opt.timestep)

    def reset(self, x: np.ndarray) -> None:
        """Put the system at state ``x`` (10,) [rad], at rest, at time 0."""
        pm = self.physics
        mujoco.mj_resetData(pm.model, self.data)
        self._error_integral = np.zeros(6)
        self.set_state(x)
        self.data.ctrl[pm.position_actuators] = x[:6]
        mujoco.mj_forward(pm.model, self.data)

    def set_state(self, x: np.ndarray) -> None:
        """Set the joint angles (10,) [rad], leaving speeds and time."""
        pm, q = self.physics, self.data.qpos
        q[pm.robot_qpos] = x[:6]
        q[pm.shoulder_qpos : pm.shoulder_qpos + 4] = pm.shoulder.quaternion(x[6:9])
        q[pm.elbow_qpos] = x[9]
        self._reference = np.array(x[6:9], dtype=float)

    def state(self, reference: np.ndarray | None = None) -> np.ndarray:
        """The simulated joint angles in `JOINT_NAMES` order (10,) [rad]; the shoulder's three
        angles are those of the ball joint's orientation nearest ``reference`` (10,) (default:
        the last state read)."""
        pm, q = self.physics, self.data.qpos
        ref = self._reference if reference is None else np.asarray(reference)[6:9]
        shoulder = pm.shoulder.angles(q[pm.shoulder_qpos : pm.shoulder_qpos + 4], ref)
        self._reference = shoulder
        return np.concatenate([q[pm.robot_qpos], shoulder, [q[pm.elbow_qpos]]])

    def velocity(self) -> np.ndarray:
        """The robot's joint speeds (6) [rad/s], the shoulder's angular velocity in the upper
        arm's frame (3) and the elbow's speed (1) [rad/s]."""
        d, pm = self.data, self.physics
        return np.concatenate([d.qvel[pm.robot_dofs], d.qvel[pm.arm_dofs]])

    def step(self, q_robot_rad: np.ndarray, qd_robot_rad_s: np.ndarray) -> None:
        """One step with the robot's PD targets (6,) [rad] and (6,) [rad/s]."""
        d, pm, dist = self.data, self.physics, self.disturbance
        d.ctrl[pm.position_actuators] = dist.robot_target(q_robot_rad, self.timestep_s)
        d.ctrl[pm.velocity_actuators] = qd_robot_rad_s
        d.qfrc_applied[self._arm_dofs] = dist.arm_torque_nm(d.time, d.qvel[self._arm_dofs])
        # Integral action: the arm's weight on the gripper would otherwise leave a steady error.
        self._error_integral += (q_robot_rad - d.qpos[self._robot_qpos]) * self.timestep_s
        d.qfrc_applied[self._robot_dofs] = self._ki * self._error_integral
        if self.push is not None and self.push[0] <= d.time < self.push[1]:
            d.qfrc_applied[np.concatenate([pm.robot_dofs, pm.arm_dofs])] += self.push[2]
        offset = dist.grasp_offset_m(d.time)
        if offset:
            pm.model.eq_data[pm.weld, 3] = self._relpose[3] + offset
        mujoco.mj_step(pm.model, d)

    def grasp_residual(self) -> tuple[float, float]:
        """The simulated grasp gap: position [m] and orientation [rad] of ``grasp_human`` in
        ``grasp_robot`` (after the last step)."""
        d, (r, h) = self.data, self.physics.grasp_bodies
        pos = float(np.linalg.norm(d.xpos[h] - d.xpos[r]))
        R = d.xmat[r].reshape(3, 3).T @ d.xmat[h].reshape(3, 3)
        return pos, float(np.linalg.norm(pin.log3(R)))

    def grasp_force_n(self) -> float:
        """Magnitude of the weld's constraint force at the grasp [N] (after the last step)."""
        d = self.data
        rows = np.flatnonzero(
            (d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
            & (d.efc_id[: d.nefc] == self.physics.weld)
        )
        return float(np.linalg.norm(d.efc_force[rows[:3]])) if rows.size else 0.0

    def close(self) -> None:
        """Restore the weld's relative pose in the shared model (slip moves it)."""
        self.physics.model.eq_data[self.physics.weld] = self._relpose
