"""Getting a motion onto a robot: the robot's timed joint trajectory (`robot_trajectory`) written
as a rosbag2 (`write_bag`), a ``FollowJointTrajectory`` goal (`goal_yaml`) or CSV (`write_csv`);
``m4c export-trajectory`` is the command (`eval.cli.export_trajectory`)."""

from eval.export.csv_table import read_csv, write_csv
from eval.export.follow_joint_trajectory import (
    DEFAULT_ACTION,
    GOAL_TOLERANCE_RAD,
    PATH_TOLERANCE_RAD,
    Point,
    goal_violations,
    goal_yaml,
    points_of,
)
from eval.export.robot_trajectory import (
    DEFAULT_RATE_HZ,
    START_TOLERANCE_RAD,
    MotionRecord,
    RobotTrajectory,
    StartMismatchError,
    motion_path,
    robot_trajectory,
)

__all__ = [
    "DEFAULT_ACTION",
    "DEFAULT_RATE_HZ",
    "GOAL_TOLERANCE_RAD",
    "PATH_TOLERANCE_RAD",
    "START_TOLERANCE_RAD",
    "MotionRecord",
    "Point",
    "RobotTrajectory",
    "StartMismatchError",
    "goal_violations",
    "goal_yaml",
    "motion_path",
    "points_of",
    "read_csv",
    "robot_trajectory",
    "write_csv",
]
