"""A plan's or an execution's motion as the UR robot's joint trajectory: the six robot joints
under the UR driver's names, timed by `planners.timing` at a control rate (or at the path's own
waypoints), unwrapped to the robot's measured joints, with the person's four joints and the
planned grasp frame beside it (never in the robot's goal).

`robot_trajectory` builds it from a path; `motion_path` reads the path of a record that
``m4c plan -o`` or ``m4c execute -o`` wrote. The writers (`eval.export.ros2_bag`,
`eval.export.goal_yaml`, `eval.export.csv_table`) take the result as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eval.record_file import read_record, record_states
from toolkit import ArgumentError, CoupledSystem, StateError
from toolkit.human_arm import HUMAN_JOINT_NAMES
from toolkit.model import ROBOT_JOINT_NAMES  # the UR driver's names, without prefix

DEFAULT_RATE_HZ = 125.0  # the CB3 controller's rate
START_TOLERANCE_RAD = 0.01  # MoveIt's default allowed start deviation
TWO_PI = 2.0 * math.pi


class StartMismatchError(StateError):
    """The trajectory's first point is farther from the robot's measured joints than the start
    tolerance (after unwrapping by whole turns): the robot would jump to it.

    Attributes:
        joint: The name of the joint farthest off.
        difference_rad: Its planned minus measured angle [rad].
        tolerance_rad: The tolerance it exceeds [rad].
    """

    def __init__(self, joint: str, difference_rad: float, tolerance_rad: float) -> None:
        self.joint = joint
        self.difference_rad = difference_rad
        self.tolerance_rad = tolerance_rad
        super().__init__(
            f"the trajectory starts {difference_rad:+.4f} rad from the measured {joint} "
            f"(tolerance {tolerance_rad:g} rad): move the robot to the plan's start, or plan "
            "from where it is",
            "--current-joints",
        )


@dataclass(frozen=True)
class RobotTrajectory:
    """The robot's timed joint trajectory and the person's arm beside it.

    Attributes:
        joint_names: The robot's six joint names (with the prefix asked for).
        times_s: Times from the start (n,) [s], strictly increasing, from 0.
        positions_rad: (n, 6), unwrapped to the measured joints where they were given.
        velocities_rad_s: (n, 6); zero at both ends.
        accelerations_rad_s2: (n, 6).
        human_joint_names: The person's four joint names.
        human_positions_rad: (n, 4).
        human_velocities_rad_s: (n, 4).
        grasp_to_world: The planned grasp frame of the robot (n, 4, 4) [m], world frame.
        scene: The scene's name.
        source: What was exported ("plan" or "execution") and from where.
        sampling: ``"rate 125 Hz"`` or ``"knots"``.
        unwrap_turns: Whole turns added to each robot joint (6,) (0 without measured joints).
        start_error_rad: Planned minus measured start (6,) [rad] after unwrapping; None without
            measured joints.
    """

    joint_names: tuple[str, ...]
    times_s: np.ndarray
    positions_rad: np.ndarray
    velocities_rad_s: np.ndarray
    accelerations_rad_s2: np.ndarray
    human_joint_names: tuple[str, ...]
    human_positions_rad: np.ndarray
    human_velocities_rad_s: np.ndarray
    grasp_to_world: np.ndarray
    scene: str
    source: str
    sampling: str
    unwrap_turns: np.ndarray
    start_error_rad: np.ndarray | None

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])


def robot_trajectory(
    system: CoupledSystem,
    path: np.ndarray,
    rate_hz: float | None = DEFAULT_RATE_HZ,
    joint_prefix: str = "",
    current_joints_rad: np.ndarray | None = None,
    start_tolerance_rad: float = START_TOLERANCE_RAD,
    source: str = "plan",
) -> RobotTrajectory:
    """Time ``path`` (n, 10) [rad] on ``system``'s limits and split it into the robot's
    trajectory and the person's joints.

    Args:
        rate_hz: Samples per second; None samples at the path's waypoints (the knots).
        joint_prefix: Put before each UR joint name (the driver's ``tf_prefix``).
        current_joints_rad: The robot's measured joints (6,): each planned angle is shifted by
            whole turns to the measured one, and a start farther than ``start_tolerance_rad``
            is refused.

    Raises:
        ArgumentError: a path or rate that is not one, a prefix with spaces.
        StateError: measured joints of the wrong shape or not finite; a trajectory that leaves
            the robot's joint limits once unwrapped.
        StartMismatchError: the start too far from the measured joints.
        TimingError: the path cannot be timed within the scene's limits.
    """
    from planners.timing import time_parameterize

    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 10 or len(path) < 1 or not np.all(np.isfinite(path)):
        raise ArgumentError("path", f"expected a finite (n, 10) array, got shape {path.shape}")
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ArgumentError("--rate", f"must be a positive number of samples/s, not {rate_hz}")
    if any(c.isspace() for c in joint_prefix):
        raise ArgumentError("--joint-prefix", f"{joint_prefix!r} holds white space")
    if not (math.isfinite(start_tolerance_rad) and start_tolerance_rad >= 0):
        raise ArgumentError("--start-tolerance", f"must be >= 0 rad, not {start_tolerance_rad}")
    if rate_hz is None:
        traj = time_parameterize(system, path, at_knots=True)
        sampling = "knots"
    else:
        traj = time_parameterize(system, path, period_s=1.0 / rate_hz)
        sampling = f"rate {rate_hz:g} Hz"
    times, q = traj.times_s, traj.positions.copy()
    if len(times) < 2:  # a path that does not move: start and end, one period apart
        times = np.array([0.0, 1.0 / (rate_hz or DEFAULT_RATE_HZ)])
        q = np.repeat(q[:1], 2, axis=0)
        qd, qdd = np.zeros_like(q), np.zeros_like(q)
    else:
        qd, qdd = traj.velocities.copy(), traj.accelerations.copy()
    turns, start_error = np.zeros(6), None
    if current_joints_rad is not None:
        current = np.asarray(current_joints_rad, dtype=float)
        if current.shape != (6,) or not np.all(np.isfinite(current)):
            raise StateError(
                f"expected 6 finite joint angles [rad], got shape {current.shape}",
                "--current-joints",
            )
        turns = np.round((current - q[0, :6]) / TWO_PI)
        q[:, :6] += turns * TWO_PI
        start_error = q[0, :6] - current
        worst = int(np.argmax(np.abs(start_error)))
        if abs(start_error[worst]) > start_tolerance_rad:
            raise StartMismatchError(
                joint_prefix + ROBOT_JOINT_NAMES[worst],
                float(start_error[worst]),
                start_tolerance_rad,
            )
    lower, upper = system.model.x_lower[:6], system.model.x_upper[:6]
    outside = np.flatnonzero(((q[:, :6] < lower - 1e-9) | (q[:, :6] > upper + 1e-9)).any(axis=0))
    if len(outside):
        j = int(outside[0])
        raise StateError(
            f"{ROBOT_JOINT_NAMES[j]} leaves its limits [{lower[j]:.4f}, {upper[j]:.4f}] rad once "
            f"unwrapped by {int(turns[j])} turns (from {q[:, j].min():.4f} to "
            f"{q[:, j].max():.4f} rad)",
            "--current-joints",
        )
    m = system.model  # (whole turns do not move a frame)
    grasp = np.array([m.transform_grasp_robot_to_world(x).homogeneous for x in q])
    return RobotTrajectory(
        joint_names=tuple(joint_prefix + n for n in ROBOT_JOINT_NAMES),
        times_s=np.asarray(times, dtype=float),
        positions_rad=q[:, :6],
        velocities_rad_s=qd[:, :6],
        accelerations_rad_s2=qdd[:, :6],
        human_joint_names=HUMAN_JOINT_NAMES,
        human_positions_rad=q[:, 6:],
        human_velocities_rad_s=qd[:, 6:],
        grasp_to_world=grasp,
        scene=system.scene.name,
        source=source,
        sampling=sampling,
        unwrap_turns=turns.astype(int),
        start_error_rad=start_error,
    )


@dataclass(frozen=True)
class MotionRecord:
    """The path of a record and what it names.

    Attributes:
        path: (n, 10) [rad]: a plan's path, or an execution's executed states.
        kind: ``"plan"`` or ``"execution"``.
        scene: The scene the record names ("" if none).
        data: The whole record (`eval.record_file.record_system` finds its scene from it).
    """

    path: np.ndarray
    kind: str
    scene: str
    data: dict[str, Any]


def motion_path(file: str | Path) -> MotionRecord:
    """The path of a plan (``m4c plan -o``: its ``path``) or of an execution (``m4c execute -o``:
    its ``executed_states``, the joints the simulated robot and arm passed through).

    Raises:
        ArgumentError: (named by the file) it cannot be read, is not a plan or an execution,
            holds an unsolved plan, or a path that is not (n, 10) finite angles in
            `JOINT_NAMES` order.
    """
    src = str(file)
    data = read_record(file)
    if "executed_states" in data:
        key, kind = "executed_states", "execution"
    elif "path" in data:
        key, kind = "path", "plan"
    else:
        raise ArgumentError(
            src, "is neither a plan (key 'path') nor an execution (key 'executed_states')"
        )
    if kind == "plan" and not data.get("success", True):
        raise ArgumentError(src, f"holds an unsolved plan ({data.get('reason') or '?'})")
    path = record_states(data[key], key, src)
    return MotionRecord(path, kind, str(data.get("scene") or ""), data)
