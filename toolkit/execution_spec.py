"""The scene's execution data: timing limits, the physics model, disturbances, the monitor.

These sections (``[timing]``, ``[physics]``, ``[disturbances]``, ``[execution]``) are optional in
a scene file: planning needs none of them; time parameterisation needs ``[timing]`` and execution
all four (`toolkit.scene.Scene.require`). Inside a section every key is required, with its unit
in its name; each field declares its bounds once (`toolkit.table.bounded`), and angles are
given in degrees in the file (``_deg``) and held in radians.

Where the built-in scenes' values come from is written beside them in ``urdf/scenes/*.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from toolkit.errors import UnknownNameError
from toolkit.table import bounded

# The named disturbances (`toolkit.physics.Disturbance`), here so that naming one (the CLI's
# choices) does not import MuJoCo.
DISTURBANCES: tuple[str, ...] = (
    "none",
    "tremor",
    "spasticity",
    "resist",
    "spasm",
    "slip",
    "tracking",
)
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

    robot_speed_care_factor: float = bounded(1e-3, 1.0)
    robot_max_accel_rad_s2: float = bounded(1e-3, 100.0)
    arm_max_speed_rad_s: tuple[float, ...] = bounded(0.1, 720.0, n=4, degrees=True)
    arm_max_accel_rad_s2: tuple[float, ...] = bounded(0.1, 7200.0, n=4, degrees=True)
    sample_period_s: float = bounded(1e-4, 0.5)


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
        max_grasp_force_n: Quasi-static limit on the interaction force at the grasp [N].
        transient_grasp_force_n: Limit for transient peaks at the grasp [N] (ISO/TS 15066:
            twice the quasi-static one).
    """

    timestep_s: float = bounded(1e-5, 0.01)
    body_mass_kg: float = bounded(1.0, 300.0)
    segment_mass_fractions: tuple[float, ...] = bounded(1e-4, 0.2, n=3)
    upper_arm_com_fraction: float = bounded(0.0, 1.0)
    forearm_com_fraction: float = bounded(0.0, 1.0)
    hand_com_from_wrist_m: float = bounded(0.0, 0.3)
    gyration_fractions: tuple[float, ...] = bounded(0.01, 1.0, n=4)
    shoulder_stiffness_nm_rad: float = bounded(0.0, 1e3)
    elbow_stiffness_nm_rad: float = bounded(0.0, 1e3)
    shoulder_damping_nms_rad: float = bounded(0.0, 1e3)
    elbow_damping_nms_rad: float = bounded(0.0, 1e3)
    grasp_time_constant_s: float = bounded(1e-4, 1.0)
    grasp_damping_ratio: float = bounded(0.01, 10.0)
    grasp_torque_scale: float = bounded(1e-3, 1e3)
    robot_kp_nm_rad: tuple[float, ...] = bounded(0.0, 1e6, n=6)
    robot_kd_nms_rad: tuple[float, ...] = bounded(0.0, 1e5, n=6)
    max_grasp_force_n: float = bounded(1.0, 1e4)
    transient_grasp_force_n: float = bounded(1.0, 1e4)


@dataclass(frozen=True)
class DisturbanceSpec:
    """Magnitudes of the disturbance components (`toolkit.physics.Disturbance`).

    Torques are the elbow's; each of the shoulder's three rotation axes gets
    ``shoulder_fraction`` of them (tremor and resistance are smaller at the shoulder).

    Attributes:
        shoulder_fraction: Shoulder torque as a fraction of the elbow's.
        tremor_torque_nm: Amplitude of the tremor torque at the elbow [N m].
        tremor_frequency_hz: Its frequency [Hz].
        spasticity_damping_nms_rad: Velocity-dependent resistance of the elbow [N m s/rad].
        spasticity_reflex_stiffness_nm_rad: Stretch-reflex stiffness past the threshold [N m/rad].
        spasticity_threshold_rad: Elbow flexion below which a slow stretch meets the reflex [rad].
        spasticity_threshold_slope_s: Rise of that threshold per rad/s of stretch speed [s].
        resist_torque_nm: Peak of a voluntary hold against being moved, elbow [N m].
        resist_stiffness_nm_rad: Stiffness of that hold toward the pose where it began
            [N m/rad].
        resist_damping_nms_rad: Its damping [N m s/rad].
        resist_ramp_s: Range (2) of the time the push takes to build up, drawn per push [s].
        resist_hold_s: How long a push stays at its peak [s].
        resist_interval_s: Mean time between pushes [s].
        spasm_torque_nm: Peak of a flexor spasm at the elbow [N m].
        spasm_duration_s: Length of a spasm [s].
        spasm_interval_s: Mean time between spasms [s].
        slip_rate_m_s: Speed at which the cuff creeps along the forearm [m/s].
        slip_max_m: How far it creeps at most [m].
        tracking_lag_s: Time constant of the robot's actuator lag [s].
        tracking_noise_rad: Standard deviation of the noise on the robot's joint targets [rad].
    """

    shoulder_fraction: float = bounded(0.0, 1.0)
    tremor_torque_nm: float = bounded(0.0, 100.0)
    tremor_frequency_hz: float = bounded(0.01, 100.0)
    spasticity_damping_nms_rad: float = bounded(0.0, 100.0)
    spasticity_reflex_stiffness_nm_rad: float = bounded(0.0, 1e3)
    spasticity_threshold_rad: float = bounded(-180, 180, degrees=True)
    spasticity_threshold_slope_s: float = bounded(0.0, 10.0)
    resist_torque_nm: float = bounded(0.0, 200.0)
    resist_stiffness_nm_rad: float = bounded(0.0, 1e4)
    resist_damping_nms_rad: float = bounded(0.0, 1e3)
    resist_ramp_s: tuple[float, float] = bounded(1e-3, 10.0, n=2)
    resist_hold_s: float = bounded(0.0, 60.0)
    resist_interval_s: float = bounded(1e-2, 100.0)
    spasm_torque_nm: float = bounded(0.0, 200.0)
    spasm_duration_s: float = bounded(1e-3, 10.0)
    spasm_interval_s: float = bounded(1e-2, 1000.0)
    slip_rate_m_s: float = bounded(0.0, 1.0)
    slip_max_m: float = bounded(0.0, 0.05)
    tracking_lag_s: float = bounded(0.0, 1.0)
    tracking_noise_rad: float = bounded(0.0, 0.1)

    def problem(self) -> tuple[str, str] | None:
        """What ties the fields together: the ramp is ``[shortest, longest]``."""
        if self.resist_ramp_s[0] > self.resist_ramp_s[1]:
            return "resist_ramp_s", f"expected [shortest, longest], got {list(self.resist_ramp_s)}"
        return None


def disturbance_components(name: str) -> tuple[str, ...]:
    """The components of a disturbance name (``tremor+spasticity``), checked.

    Raises:
        UnknownNameError: a component that is not one of `DISTURBANCES`.
    """
    parts = tuple(p.strip() for p in str(name).split("+"))
    for p in parts:
        if p not in DISTURBANCES:
            raise UnknownNameError("disturbance", p, DISTURBANCES)
    if len(parts) > 1 and "none" in parts:
        raise UnknownNameError("disturbance", name, DISTURBANCES)
    return tuple(p for p in parts if p != "none")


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
        planning_rom_margin_rad: Plans keep the arm this far inside its range of motion, so that
            a tremor at a boundary does not cross it [rad].
        planning_gimbal_margin_rad: ... and at least this much of the shoulder's orientation
            (`toolkit.gimbal`: near 90 degrees of abduction a margin in the coordinates is
            almost none in orientation) [rad].
        rom_guard_rad: The monitor holds when an arm joint comes this near its limit while
            pushed outward, beyond where the plan has it [rad].
        clearance_guard_m: The monitor holds and repairs when the smallest clearance falls
            below this [m].
        force_slow_fraction: Above this fraction of ``physics.max_grasp_force_n`` the
            trajectory is slowed (time scaling).
        force_yield_fraction: Above this fraction, for ``yield_delay_s``, the robot yields (it
            floats).
        yield_delay_s: How long the force must stay above the yield level before the robot
            yields [s]; a shorter peak is a transient it carries (at most ``QUASI_STATIC_S``
            of `planners.execution.record` minus this above the limit is carried).
        force_resume_fraction: Below this fraction, for ``yield_dwell_s``, it resumes.
        yield_dwell_s: How long the force must stay low before the robot resumes [s].
        max_yield_s: Yielding longer than this in one episode ends the task as "person
            resisting" [s].
        regrasp_step_m: A gap along the forearm this much beyond the estimated slip moves the
            estimate (a re-grasp estimate) [m].
        max_replans: Replanning budget of one task.
        task_time_limit_s: Simulated time after which the task has failed [s].
    """

    monitor_rate_hz: float = bounded(1.0, 1000.0)
    drift_contact_pos_m: float = bounded(1e-6, 0.1)
    drift_contact_rot_rad: float = bounded(1e-6, 1.0)
    drift_joint_rad: float = bounded(1e-4, 1.0)
    goal_tolerance_m: float = bounded(1e-4, 1.0)
    goal_tolerance_rad: float = bounded(1e-4, math.pi)
    rom_tolerance_rad: float = bounded(0.0, 0.1)
    planning_collision_margin_m: float = bounded(0.0, 0.1)
    planning_rom_margin_rad: float = bounded(0.0, 0.5)
    planning_gimbal_margin_rad: float = bounded(0.0, 0.1)
    rom_guard_rad: float = bounded(0.0, 0.5)
    clearance_guard_m: float = bounded(0.0, 0.1)
    force_slow_fraction: float = bounded(0.05, 1.0)
    force_yield_fraction: float = bounded(0.05, 1.0)
    yield_delay_s: float = bounded(0.0, 0.5)
    force_resume_fraction: float = bounded(0.01, 1.0)
    yield_dwell_s: float = bounded(0.0, 10.0)
    max_yield_s: float = bounded(0.1, 3600.0)
    regrasp_step_m: float = bounded(1e-5, 1.0)
    max_replans: int = bounded(0, 1000, whole=True)
    task_time_limit_s: float = bounded(0.1, 3600.0)

    def problem(self) -> tuple[str, str] | None:
        """What ties the fields together: the force thresholds in their order."""
        if not self.force_resume_fraction < self.force_slow_fraction <= self.force_yield_fraction:
            return (
                "force_slow_fraction",
                "expected force_resume_fraction < force_slow_fraction <= force_yield_fraction, "
                f"got {self.force_resume_fraction}, {self.force_slow_fraction}, "
                f"{self.force_yield_fraction}",
            )
        return None


# a section's name in the scene file -> its dataclass (`toolkit.table.read_fields` reads it)
SPECS: dict[str, type] = {
    "timing": TimingSpec,
    "physics": PhysicsSpec,
    "disturbances": DisturbanceSpec,
    "execution": ExecutionSpec,
}
