"""The scene's execution data: timing limits, the physics model, disturbances, the monitor.

These sections (``[timing]``, ``[physics]``, ``[disturbances]``, ``[execution]``) are optional in
a scene file: planning needs none of them; time parameterisation needs ``[timing]`` and execution
all four (`require`). Inside a section every key is required, with its unit in its name.

Where the built-in scenes' values come from is written beside them in ``urdf/scenes/*.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from toolkit.errors import SceneError

if TYPE_CHECKING:
    from toolkit.scene import Scene, _Table

SECTIONS: tuple[str, ...] = ("timing", "physics", "disturbances", "execution")
# The named disturbances (`toolkit.physics.Disturbance`), here so that naming one (the CLI's
# choices) does not import MuJoCo.
DISTURBANCES: tuple[str, ...] = ("none", "tremor", "resist", "slip", "tracking")
DEFAULT_DISTURBANCE = "tremor"


@dataclass(frozen=True)
class TimingSpec:
    """Speed and acceleration limits of the time parameterisation.

    Attributes:
        robot_speed_care_factor: Fraction of the UR5 model's joint speed limits used (0, 1].
        robot_max_accel_rad_s2: Robot joint acceleration limit (the model has none) [rad/s^2].
        arm_max_speed_rad_s: Comfort speed limit per arm joint (4) [rad/s].
        arm_max_accel_rad_s2: Comfort acceleration limit per arm joint (4) [rad/s^2].
        sample_period_s: Spacing of the trajectory's samples [s].
    """

    robot_speed_care_factor: float
    robot_max_accel_rad_s2: float
    arm_max_speed_rad_s: tuple[float, ...]
    arm_max_accel_rad_s2: tuple[float, ...]
    sample_period_s: float


@dataclass(frozen=True)
class PhysicsSpec:
    """The physics model: arm inertia, passive joints, the grasp, the robot's controller.

    Attributes:
        timestep_s: Simulation step [s].
        body_mass_kg: The person's body mass [kg].
        segment_mass_fractions: Upper arm, forearm, hand mass as fractions of body mass.
        upper_arm_com_fraction: Upper-arm centre of mass from the shoulder, of its length.
        forearm_com_fraction: Forearm centre of mass from the elbow, of its length.
        hand_com_from_wrist_m: Hand centre of mass beyond the wrist along the forearm axis [m].
        gyration_fractions: Radii of gyration of upper arm and forearm about their centres of
            mass, transverse and longitudinal, as fractions of segment length (4).
        shoulder_stiffness_nm_rad, elbow_stiffness_nm_rad: Passive stiffness toward the rest
            pose [N m/rad] (the shoulder is one ball joint in the physics model).
        shoulder_damping_nms_rad, elbow_damping_nms_rad: Passive damping [N m s/rad].
        grasp_time_constant_s: Time constant of the compliant weld at the grasp [s].
        grasp_damping_ratio: Damping ratio of the weld.
        grasp_torque_scale: Weight of the weld's rotation residual against its translation
            residual [m/rad] (MuJoCo's ``torquescale``): how much more the cuff resists twist.
        robot_kp_nm_rad: Robot joint PD stiffness (6) [N m/rad] (gravity compensated).
        robot_kd_nms_rad: Robot joint PD damping (6) [N m s/rad].
        max_grasp_force_n: Limit on the interaction force at the grasp [N].
    """

    timestep_s: float
    body_mass_kg: float
    segment_mass_fractions: tuple[float, ...]
    upper_arm_com_fraction: float
    forearm_com_fraction: float
    hand_com_from_wrist_m: float
    gyration_fractions: tuple[float, ...]
    shoulder_stiffness_nm_rad: float
    elbow_stiffness_nm_rad: float
    shoulder_damping_nms_rad: float
    elbow_damping_nms_rad: float
    grasp_time_constant_s: float
    grasp_damping_ratio: float
    grasp_torque_scale: float
    robot_kp_nm_rad: tuple[float, ...]
    robot_kd_nms_rad: tuple[float, ...]
    max_grasp_force_n: float


@dataclass(frozen=True)
class DisturbanceSpec:
    """Magnitudes of the named disturbances (`toolkit.physics.DISTURBANCES`).

    Attributes:
        tremor_torque_nm: Amplitude of the periodic torque at each arm joint [N m].
        tremor_frequency_hz: Its frequency [Hz].
        resist_torque_nm: Peak torque of a push-back pulse, against the joint's motion [N m].
        resist_pulse_s: Length of one pulse [s].
        resist_interval_s: Mean time between pulses [s].
        slip_rate_m_s: Speed at which the grasp creeps along the forearm [m/s].
        slip_max_m: How far it creeps at most [m].
        tracking_lag_s: Time constant of the robot's actuator lag [s].
        tracking_noise_rad: Standard deviation of the noise on the robot's joint targets [rad].
    """

    tremor_torque_nm: float
    tremor_frequency_hz: float
    resist_torque_nm: float
    resist_pulse_s: float
    resist_interval_s: float
    slip_rate_m_s: float
    slip_max_m: float
    tracking_lag_s: float
    tracking_noise_rad: float


@dataclass(frozen=True)
class ExecutionSpec:
    """The monitor, its repair thresholds and the task's end.

    Attributes:
        monitor_rate_hz: How often the executor checks the simulated state [Hz].
        drift_contact_pos_m: Grasp position error that triggers a repair [m].
        drift_contact_rot_rad: Grasp orientation error that triggers a repair [rad].
        drift_joint_rad: Deviation of any joint from the planned trajectory that triggers a
            repair [rad].
        goal_tolerance_m: Grasp point within this distance of the goal's ends the task [m].
        goal_tolerance_rad: ... and the grasp frame's orientation within this of the goal's [rad]
            (with the elbow bent, the forearm's pose fixes the whole arm; the arm's coordinates
            themselves are ill-defined at the shoulder's gimbal singularity).
        rom_tolerance_rad: An arm joint further than this past its range is a violation [rad]
            (MuJoCo's joint limits are stiff springs: an arm driven against its anatomical stop
            enters it by a few milliradians).
        planning_collision_margin_m: Collision margin the execution's plans keep, wider than the
            scene's test so that tracking errors do not touch [m].
        replan_hold_s: Simulated time the robot holds still while it replans [s].
        max_replans: Replanning budget of one task.
        task_time_limit_s: Simulated time after which the task has failed [s].
    """

    monitor_rate_hz: float
    drift_contact_pos_m: float
    drift_contact_rot_rad: float
    drift_joint_rad: float
    goal_tolerance_m: float
    goal_tolerance_rad: float
    rom_tolerance_rad: float
    planning_collision_margin_m: float
    replan_hold_s: float
    max_replans: int
    task_time_limit_s: float


def _radians(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(math.radians(v) for v in values)


def read_timing(t: _Table) -> TimingSpec:
    t.expect(
        "robot_speed_care_factor",
        "robot_max_accel_rad_s2",
        "arm_max_speed_deg_s",
        "arm_max_accel_deg_s2",
        "sample_period_s",
    )
    spec = TimingSpec(
        robot_speed_care_factor=t.number("robot_speed_care_factor", 1e-3, 1.0),
        robot_max_accel_rad_s2=t.number("robot_max_accel_rad_s2", 1e-3, 100.0),
        arm_max_speed_rad_s=_radians(t.vector("arm_max_speed_deg_s", 4, 0.1, 720.0)),
        arm_max_accel_rad_s2=_radians(t.vector("arm_max_accel_deg_s2", 4, 0.1, 7200.0)),
        sample_period_s=t.number("sample_period_s", 1e-4, 0.5),
    )
    t.done()
    return spec


def read_physics(t: _Table) -> PhysicsSpec:
    t.expect(*PhysicsSpec.__dataclass_fields__)
    spec = PhysicsSpec(
        timestep_s=t.number("timestep_s", 1e-5, 0.01),
        body_mass_kg=t.number("body_mass_kg", 1.0, 300.0),
        segment_mass_fractions=t.vector("segment_mass_fractions", 3, 1e-4, 0.2),
        upper_arm_com_fraction=t.number("upper_arm_com_fraction", 0.0, 1.0),
        forearm_com_fraction=t.number("forearm_com_fraction", 0.0, 1.0),
        hand_com_from_wrist_m=t.number("hand_com_from_wrist_m", 0.0, 0.3),
        gyration_fractions=t.vector("gyration_fractions", 4, 0.01, 1.0),
        shoulder_stiffness_nm_rad=t.number("shoulder_stiffness_nm_rad", 0.0, 1e3),
        elbow_stiffness_nm_rad=t.number("elbow_stiffness_nm_rad", 0.0, 1e3),
        shoulder_damping_nms_rad=t.number("shoulder_damping_nms_rad", 0.0, 1e3),
        elbow_damping_nms_rad=t.number("elbow_damping_nms_rad", 0.0, 1e3),
        grasp_time_constant_s=t.number("grasp_time_constant_s", 1e-4, 1.0),
        grasp_damping_ratio=t.number("grasp_damping_ratio", 0.01, 10.0),
        grasp_torque_scale=t.number("grasp_torque_scale", 1e-3, 1e3),
        robot_kp_nm_rad=t.vector("robot_kp_nm_rad", 6, 0.0, 1e6),
        robot_kd_nms_rad=t.vector("robot_kd_nms_rad", 6, 0.0, 1e5),
        max_grasp_force_n=t.number("max_grasp_force_n", 1.0, 1e4),
    )
    t.done()
    return spec


def read_disturbances(t: _Table) -> DisturbanceSpec:
    t.expect(*DisturbanceSpec.__dataclass_fields__)
    spec = DisturbanceSpec(
        **{
            k: t.number(k, 0.0, 1e3)
            for k in DisturbanceSpec.__dataclass_fields__
            if k not in ("tremor_frequency_hz", "resist_pulse_s", "resist_interval_s")
        },
        tremor_frequency_hz=t.number("tremor_frequency_hz", 0.01, 100.0),
        resist_pulse_s=t.number("resist_pulse_s", 1e-3, 10.0),
        resist_interval_s=t.number("resist_interval_s", 1e-2, 100.0),
    )
    t.done()
    return spec


def read_execution(t: _Table) -> ExecutionSpec:
    t.expect(*ExecutionSpec.__dataclass_fields__)
    replans = t.number("max_replans", 0, 1000)
    if replans != int(replans):
        raise t.error("max_replans", f"expected a whole number, got {replans}")
    spec = ExecutionSpec(
        monitor_rate_hz=t.number("monitor_rate_hz", 1.0, 1000.0),
        drift_contact_pos_m=t.number("drift_contact_pos_m", 1e-6, 0.1),
        drift_contact_rot_rad=t.number("drift_contact_rot_rad", 1e-6, 1.0),
        drift_joint_rad=t.number("drift_joint_rad", 1e-4, 1.0),
        goal_tolerance_m=t.number("goal_tolerance_m", 1e-4, 1.0),
        goal_tolerance_rad=t.number("goal_tolerance_rad", 1e-4, math.pi),
        rom_tolerance_rad=t.number("rom_tolerance_rad", 0.0, 0.1),
        planning_collision_margin_m=t.number("planning_collision_margin_m", 0.0, 0.1),
        replan_hold_s=t.number("replan_hold_s", 0.0, 60.0),
        max_replans=int(replans),
        task_time_limit_s=t.number("task_time_limit_s", 0.1, 3600.0),
    )
    t.done()
    return spec


READERS = {
    "timing": read_timing,
    "physics": read_physics,
    "disturbances": read_disturbances,
    "execution": read_execution,
}


def require(scene: Scene, *sections: str) -> None:
    """Raise `SceneError` naming the first of ``sections`` the scene does not have."""
    for name in sections:
        if getattr(scene, name) is None:
            raise SceneError(
                f"missing table [{name}]: this scene cannot be executed without it "
                "(see urdf/scenes/supine.toml)",
                key=name,
                source=scene.source,
            )
