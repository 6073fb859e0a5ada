"""The robot's trajectory as a ``control_msgs/action/FollowJointTrajectory`` goal, and the rules by
which ros2_controllers' joint trajectory controller accepts one.

The Universal Robots ROS 2 driver serves the action on
``/scaled_joint_trajectory_controller/follow_joint_trajectory`` (Humble to Kilted; newer
distributions name the controller ``joint_trajectory_controller``). Its controller rejects a
goal unless (`goal_violations` checks each):

- the joint names are the six it commands, each once, and no other;
- there is at least one point, and ``time_from_start`` strictly increases;
- every point has one position per joint; velocities and accelerations are empty or one per
  joint; efforts are empty (the UR driver commands positions);
- (Jazzy on) the last point's velocities are zero.

Values must also be finite (a NaN reaches the robot as a jump). Positions alone are interpolated
linearly, with velocities cubically, with accelerations quintically: the goal carries all three.
Tolerances follow ``control_msgs/JointTolerance``: 0 leaves the controller's default, -1 erases it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from eval.export.robot_trajectory import RobotTrajectory
from toolkit.model import ROBOT_JOINT_NAMES

DEFAULT_ACTION = "/scaled_joint_trajectory_controller/follow_joint_trajectory"
ACTION_TYPE = "control_msgs/action/FollowJointTrajectory"
PATH_TOLERANCE_RAD = 0.2  # the driver's default path tolerance per joint
GOAL_TOLERANCE_RAD = 0.1  # and its goal tolerance
GOAL_TIME_TOLERANCE_S = 0.5


@dataclass(frozen=True)
class Point:
    """One ``trajectory_msgs/JointTrajectoryPoint`` as plain values.

    Attributes:
        positions, velocities, accelerations, effort: Per joint (empty where not given).
        sec, nanosec: Its ``time_from_start``.
    """

    positions: Sequence[float]
    velocities: Sequence[float]
    accelerations: Sequence[float]
    effort: Sequence[float]
    sec: int
    nanosec: int

    @property
    def time_s(self) -> float:
        return self.sec + self.nanosec * 1e-9


def duration(t_s: float) -> tuple[int, int]:
    """``builtin_interfaces/Duration`` (sec, nanosec) of ``t_s`` >= 0 [s], to the nanosecond."""
    total = round(t_s * 1e9)
    return total // 1_000_000_000, total % 1_000_000_000


def points_of(traj: RobotTrajectory) -> list[Point]:
    """The trajectory's samples as points, with positions, velocities and accelerations."""
    out = []
    for t, q, qd, qdd in zip(
        traj.times_s,
        traj.positions_rad,
        traj.velocities_rad_s,
        traj.accelerations_rad_s2,
        strict=True,
    ):
        sec, nanosec = duration(float(t))
        out.append(Point(q.tolist(), qd.tolist(), qdd.tolist(), [], sec, nanosec))
    return out


def goal_violations(
    joint_names: Sequence[str],
    points: Sequence[Point],
    joint_prefix: str = "",
    zero_final_velocity: bool = True,
) -> list[str]:
    """What the joint trajectory controller would reject this goal for (empty: nothing).

    Args:
        joint_prefix: The prefix of the six UR joint names the controller commands.
        zero_final_velocity: Check the last point's velocities are zero (Jazzy on).
    """
    wanted = [joint_prefix + n for n in ROBOT_JOINT_NAMES]
    out = []
    names = list(joint_names)
    missing = [n for n in wanted if n not in names]
    unknown = [n for n in names if n not in wanted]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if missing:
        out.append(f"joint names: missing {missing}")
    if unknown:
        out.append(f"joint names: unknown {unknown}")
    if repeated:
        out.append(f"joint names: repeated {repeated}")
    if not points:
        out.append("no points")
    n = len(names)
    last = -math.inf
    for i, p in enumerate(points):
        t = p.time_s
        if not (p.sec >= 0 and 0 <= p.nanosec < 1_000_000_000) or not t > last:
            out.append(f"point {i}: time_from_start {t:.9f} s does not strictly increase")
        last = t
        if len(p.positions) != n:
            out.append(f"point {i}: {len(p.positions)} positions for {n} joints")
        for key in ("velocities", "accelerations"):
            if len(getattr(p, key)) not in (0, n):
                out.append(f"point {i}: {len(getattr(p, key))} {key} for {n} joints")
        if len(p.effort):
            out.append(f"point {i}: efforts given (the controller commands positions)")
        values = [*p.positions, *p.velocities, *p.accelerations]
        if not np.all(np.isfinite(np.asarray(values, dtype=float))):
            out.append(f"point {i}: a value is NaN or infinite")
    if zero_final_velocity and points and any(v != 0.0 for v in points[-1].velocities):
        out.append("last point: velocities are not zero")
    return out


def _flow(values: Sequence[float]) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def goal_yaml(
    traj: RobotTrajectory,
    action_name: str = DEFAULT_ACTION,
    path_tolerance_rad: float = PATH_TOLERANCE_RAD,
    goal_tolerance_rad: float = GOAL_TOLERANCE_RAD,
    goal_time_tolerance_s: float = GOAL_TIME_TOLERANCE_S,
    file_name: str = "goal.yaml",
) -> str:
    """The goal as the YAML ``ros2 action send_goal ACTION TYPE "$(cat goal.yaml)"`` takes, the
    command in a comment at its top (floats written exactly, by ``repr``)."""
    lines = [
        f"# {traj.source} on scene {traj.scene}: {len(traj.times_s)} points ({traj.sampling}), "
        f"{traj.duration_s:.3f} s",
        f'# ros2 action send_goal {action_name} {ACTION_TYPE} "$(cat {file_name})"',
        "trajectory:",
        "  joint_names: [" + ", ".join(traj.joint_names) + "]",
        "  points:",
    ]
    for p in points_of(traj):
        lines += [
            f"  - positions: {_flow(p.positions)}",
            f"    velocities: {_flow(p.velocities)}",
            f"    accelerations: {_flow(p.accelerations)}",
            f"    time_from_start: {{sec: {p.sec}, nanosec: {p.nanosec}}}",
        ]
    for key, tol in (
        ("path_tolerance", path_tolerance_rad),
        ("goal_tolerance", goal_tolerance_rad),
    ):
        lines.append(f"{key}:")
        lines += [
            f"  - {{name: {n}, position: {float(tol)!r}, velocity: 0.0, acceleration: 0.0}}"
            for n in traj.joint_names
        ]
    sec, nanosec = duration(goal_time_tolerance_s)
    lines.append(f"goal_time_tolerance: {{sec: {sec}, nanosec: {nanosec}}}")
    return "\n".join(lines) + "\n"
