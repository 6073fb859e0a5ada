"""Stepping the MuJoCo model of a scene under a disturbance, and reading it back as our state."""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pinocchio as pin

from toolkit.errors import ArgumentError, PhysicsError
from toolkit.physics.disturbance import Disturbance
from toolkit.physics.mujoco_model import PhysicsModel

INTEGRAL_TIME_S = 0.2  # the robot's PI controller: integral gain = kp / this


class Simulation:
    """One simulated task: the robot tracks joint targets, the arm follows through the weld.

    The simulation runs on its own copy of the compiled model (a slipping cuff moves the weld's
    relative pose in it), so two simulations of one `PhysicsModel` never interfere and the shared
    model is never changed.

    Attributes:
        physics: The compiled model (`toolkit.physics.build_physics_model`).
        model: This simulation's own copy of ``physics.model``.
        data: Its `mujoco.MjData`.
        disturbance: Applied at every step.
        push: A generalised force applied over a time window, or None (a drift injected on
            purpose).
    """

    def __init__(self, physics: PhysicsModel, disturbance: Disturbance) -> None:
        self.physics = physics
        self.model = copy.deepcopy(physics.model)
        self.data = mujoco.MjData(self.model)
        self.disturbance = disturbance
        self._relpose = self.model.eq_data[physics.weld].copy()
        self._arm_dofs = physics.arm_dofs
        self._robot_dofs = physics.robot_dofs
        self._robot_qpos = physics.robot_qpos
        self._reference = np.zeros(3)
        self._ki = self.model.actuator_gainprm[physics.position_actuators, 0] / INTEGRAL_TIME_S
        self._error_integral = np.zeros(6)
        self.shoulder_range_error_rad = 0.0  # of the last bounded `state` read [rad]
        self._bad = 0  # MuJoCo's count of unstable accelerations at the last reset
        self.push: tuple[float, float, np.ndarray] | None = None  # (from [s], to [s], (10,) [N m])
        self._target = np.zeros(6)  # the robot's last position target [rad]

    @property
    def time_s(self) -> float:
        """Simulated time since `reset` [s]."""
        return float(self.data.time)

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    def reset(self, x: np.ndarray) -> None:
        """Put the system at state ``x`` (10,) [rad], at rest, at time 0."""
        pm = self.physics
        mujoco.mj_resetData(self.model, self.data)
        self._bad = int(self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self._error_integral = np.zeros(6)
        self.set_state(x)
        self.data.ctrl[pm.position_actuators] = x[:6]
        self._target = np.array(x[:6], dtype=float)
        if pm.second is not None:  # the second robot at its rest, holding it
            self.data.qpos[pm.second.qpos] = pm.second.rest_rad
            self.command_second(pm.second.rest_rad, np.zeros(len(pm.second.qpos)))
        mujoco.mj_forward(self.model, self.data)

    def command_second(self, q_rad: np.ndarray, qd_rad_s: np.ndarray) -> None:
        """The second robot's PD targets (its joints) [rad], [rad/s], kept until changed.

        Raises:
            ArgumentError: the model has no second robot (also of `second_position` and
                `second_contact_force_n`).
        """
        second = self._second()
        self.data.ctrl[second.position_actuators] = q_rad
        self.data.ctrl[second.velocity_actuators] = qd_rad_s

    def second_position(self) -> np.ndarray:
        """The second robot's measured joint angles [rad]."""
        return self.data.qpos[self._second().qpos].copy()

    def second_contact_force_n(self) -> float:
        """The normal force of the second robot's touching links on the arm [N] (after the
        last step): the sum over their contacts."""
        second, d = self._second(), self.data
        total, f = 0.0, np.empty(6)
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in second.touch_set and g2 in second.arm_set) or (
                g2 in second.touch_set and g1 in second.arm_set
            ):
                mujoco.mj_contactForce(self.model, d, i, f)
                total += float(f[0])
        return total

    def _second(self):
        if self.physics.second is None:
            raise ArgumentError("simulation", "its model has no second robot")
        return self.physics.second

    def set_state(self, x: np.ndarray) -> None:
        """Set the joint angles (10,) [rad], leaving speeds and time."""
        pm, q = self.physics, self.data.qpos
        q[pm.robot_qpos] = x[:6]
        q[pm.shoulder_qpos : pm.shoulder_qpos + 4] = pm.shoulder.quaternion(x[6:9])
        q[pm.elbow_qpos] = x[9]
        self._reference = np.array(x[6:9], dtype=float)

    def state(
        self,
        reference: np.ndarray | None = None,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
    ) -> np.ndarray:
        """The simulated joint angles in `JOINT_NAMES` order (10,) [rad]; the shoulder's three
        angles are those of the ball joint's orientation nearest ``reference`` (10,) (default:
        the last state read), inside ``lower``..``upper`` (10,) where angles there reproduce it
        (`toolkit.physics.shoulder.ShoulderAngles.angles`)."""
        pm, q = self.physics, self.data.qpos
        ref = self._reference if reference is None else np.asarray(reference)[6:9]
        lo = None if lower is None else np.asarray(lower)[6:9]
        hi = None if upper is None else np.asarray(upper)[6:9]
        quat = q[pm.shoulder_qpos : pm.shoulder_qpos + 4]
        shoulder = pm.shoulder.angles(quat, ref, lo, hi)
        error = pm.shoulder.range_error_rad
        if lo is not None and error > 1e-4 and reference is not None:
            # the reference may be far (after a hold): start from the last reading as well
            again = pm.shoulder.angles(quat, self._reference, lo, hi)
            if pm.shoulder.range_error_rad < error:
                shoulder, error = again, pm.shoulder.range_error_rad
            pm.shoulder.range_error_rad = error
        self._reference = shoulder
        self.shoulder_range_error_rad = pm.shoulder.range_error_rad if lo is not None else 0.0
        return np.concatenate([q[pm.robot_qpos], shoulder, [q[pm.elbow_qpos]]])

    def shoulder_range_error_ahead_rad(
        self, ahead_s: float, lower: np.ndarray, upper: np.ndarray
    ) -> float:
        """How far past ``lower``..``upper`` (10,) the shoulder will be in ``ahead_s`` [s] at
        its present angular velocity [rad]: the orientation extrapolated, read as `state` reads
        it (near 90 degrees of abduction the angles' room says nothing of the orientation's)."""
        pm = self.physics
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.data.qpos[pm.shoulder_qpos : pm.shoulder_qpos + 4])
        omega = self.data.qvel[self._arm_dofs][:3]  # the ball joint's: in the upper arm's frame
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, (R.reshape(3, 3) @ pin.exp3(omega * ahead_s)).reshape(-1))
        pm.shoulder.angles(quat, self._reference, lower[6:9], upper[6:9])
        return pm.shoulder.range_error_rad

    def velocity(self) -> np.ndarray:
        """The robot's joint speeds (6) [rad/s], the shoulder's angular velocity in the upper
        arm's frame (3) and the elbow's speed (1) [rad/s]."""
        d, pm = self.data, self.physics
        return np.concatenate([d.qvel[pm.robot_dofs], d.qvel[pm.arm_dofs]])

    def step(
        self, q_robot_rad: np.ndarray, qd_robot_rad_s: np.ndarray, integrate: bool = True
    ) -> None:
        """One step with the robot's PD targets (6,) [rad] and (6,) [rad/s].

        ``integrate=False`` freezes the integral action for this step (it is there for the
        arm's steady weight; a controller that integrated the person's pushes would wind up
        against them and push back once they stop)."""
        d, pm, dist = self.data, self.physics, self.disturbance
        self._target = np.array(q_robot_rad, dtype=float)
        target = dist.robot_target(q_robot_rad, self.timestep_s)
        d.ctrl[pm.position_actuators] = target
        d.ctrl[pm.velocity_actuators] = qd_robot_rad_s
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, d.qpos[pm.shoulder_qpos : pm.shoulder_qpos + 4])
        d.qfrc_applied[self._arm_dofs] = dist.arm_torque_nm(
            d.time, d.qvel[self._arm_dofs], float(d.qpos[pm.elbow_qpos]), R.reshape(3, 3)
        )
        # Integral action: the arm's weight on the gripper would otherwise leave a steady error.
        # (of the target the actuators see: a lagging one must not wind the integral up)
        if integrate:
            self._error_integral += (target - d.qpos[self._robot_qpos]) * self.timestep_s
        d.qfrc_applied[self._robot_dofs] = self._ki * self._error_integral
        if self.push is not None and self.push[0] <= d.time < self.push[1]:
            d.qfrc_applied[np.concatenate([pm.robot_dofs, pm.arm_dofs])] += self.push[2]
        offset = dist.grasp_offset_m(d.time)
        if offset:
            self.model.eq_data[pm.weld, 3] = self._relpose[3] + offset
        mujoco.mj_step(self.model, d)
        if d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > self._bad:
            raise PhysicsError(f"the simulation became unstable at t = {d.time:.3f} s", d.time)

    @property
    def slip_m(self) -> float:
        """How far the cuff has slipped along the forearm so far [m] (the simulation's truth)."""
        return float(self.model.eq_data[self.physics.weld, 3] - self._relpose[3])

    def grasp_residual(self) -> tuple[float, float]:
        """The simulated grasp gap: position [m] and orientation [rad] of ``grasp_human`` in
        ``grasp_robot`` (after the last step)."""
        d, (r, h) = self.data, self.physics.grasp_bodies
        pos = float(np.linalg.norm(d.xpos[h] - d.xpos[r]))
        R = d.xmat[r].reshape(3, 3).T @ d.xmat[h].reshape(3, 3)
        return pos, float(np.linalg.norm(pin.log3(R)))

    def grasp_offset_in_robot_frame_m(self) -> np.ndarray:
        """Where ``grasp_human`` is in the ``grasp_robot`` frame (3,) [m]: what a cuff sensor
        measures (x runs along the forearm toward the wrist)."""
        d, (r, h) = self.data, self.physics.grasp_bodies
        return d.xmat[r].reshape(3, 3).T @ (d.xpos[h] - d.xpos[r])

    def robot_jacobian(self) -> np.ndarray:
        """The grasp point's linear (3) and angular (3) velocity per robot joint speed (6, 6),
        world frame."""
        jp = np.zeros((3, self.model.nv))
        jr = np.zeros((3, self.model.nv))
        body = self.physics.grasp_bodies[0]
        mujoco.mj_jacBody(self.model, self.data, jp, jr, body)
        return np.vstack([jp[:, self._robot_dofs], jr[:, self._robot_dofs]])

    def robot_target(self) -> np.ndarray:
        """The robot's last position target (6,) [rad], as commanded (before the disturbance's
        tracking error)."""
        return self._target.copy()

    def robot_position(self) -> np.ndarray:
        """The robot's measured joint angles (6,) [rad]."""
        return self.data.qpos[self._robot_qpos].copy()

    def robot_velocity(self) -> np.ndarray:
        """The robot's measured joint speeds (6,) [rad/s]."""
        return self.data.qvel[self._robot_dofs].copy()

    def step_floating(self, max_speed_rad_s: np.ndarray | None = None) -> None:
        """One step with the robot floating: its PD targets are where it is and how it moves and
        its integral action is cleared, so that it offers the arm nothing but its own
        gravity-compensated inertia (a robot yielding to the person: force control with a zero
        force target)."""
        self._error_integral[:] = 0.0
        qd = self.robot_velocity()
        if max_speed_rad_s is not None:  # faster than this is damped: a bump does not swing it
            qd = np.clip(qd, -max_speed_rad_s, max_speed_rad_s)
        self.step(self.robot_position(), qd)

    def grasp_force_n(self) -> float:
        """Magnitude of the weld's constraint force at the grasp [N] (after the last step)."""
        d = self.data
        n = d.nefc
        rows = np.flatnonzero(
            (d.efc_type[:n] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
            & (d.efc_id[:n] == self.physics.weld)
        )
        if not rows.size:
            return 0.0
        f = d.efc_force[rows[:3]]
        return math.sqrt(float(f @ f))
