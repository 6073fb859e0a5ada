"""``m4c export-trajectory PLAN_OR_EXECUTION.json --format F -o OUT``: the robot's six joints as
a trajectory that a UR robot's ROS 2 driver takes (`eval.export`)."""

from __future__ import annotations

import argparse

from eval import arguments as arg

FORMATS = ("ros2-bag", "follow-joint-trajectory", "csv")


def _rate(text: str) -> float | None:
    if text == "knots":
        return None
    return arg.positive(text)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from eval.export import (
        DEFAULT_ACTION,
        DEFAULT_RATE_HZ,
        GOAL_TOLERANCE_RAD,
        PATH_TOLERANCE_RAD,
        START_TOLERANCE_RAD,
    )
    from eval.export.ros2_bag import HUMAN_TOPIC

    p.add_argument(
        "motion", metavar="PLAN_OR_EXECUTION.json", help="m4c plan -o or m4c execute -o output"
    )
    p.add_argument(
        "--format",
        required=True,
        choices=FORMATS,
        help="ros2-bag: a rosbag2 directory (MCAP; needs the 'ros' extra); "
        "follow-joint-trajectory: the action goal as YAML for ros2 action send_goal; "
        "csv: t, q_*, qd_*, qdd_* in s and rad",
    )
    p.add_argument("-o", "--output", required=True, help="file (or, for ros2-bag, new directory)")
    p.add_argument("--scene", help="supine, seated, or a scene TOML path (default: the file's)")
    p.add_argument(
        "--rate",
        type=_rate,
        default=DEFAULT_RATE_HZ,
        help="samples per second, or 'knots' for the path's own waypoints "
        f"(default: {DEFAULT_RATE_HZ:g}, the CB3 control rate)",
    )
    p.add_argument("--joint-prefix", default="", help="before each UR joint name (tf_prefix)")
    p.add_argument(
        "--current-joints",
        metavar="V1,...,V6",
        help="the robot's measured joints [rad]: each planned angle is unwrapped by whole turns "
        "to it, and a start farther than --start-tolerance is refused",
    )
    p.add_argument(
        "--start-tolerance",
        type=arg.nonnegative,
        default=START_TOLERANCE_RAD,
        help=f"[rad] (default: {START_TOLERANCE_RAD:g}, MoveIt's)",
    )
    p.add_argument("--human-topic", default=HUMAN_TOPIC, help="ros2-bag: the person's joints")
    p.add_argument("--action-name", default=DEFAULT_ACTION, help="follow-joint-trajectory")
    p.add_argument(
        "--path-tolerance",
        type=arg.positive,
        default=PATH_TOLERANCE_RAD,
        help="follow-joint-trajectory: per joint [rad]",
    )
    p.add_argument(
        "--goal-tolerance",
        type=arg.positive,
        default=GOAL_TOLERANCE_RAD,
        help="follow-joint-trajectory: per joint [rad]",
    )


def run(args: argparse.Namespace) -> int:
    """Export; print what was written and how the start compares with the measured joints."""
    from pathlib import Path

    from eval.export import goal_violations, goal_yaml, motion_path, points_of, robot_trajectory
    from eval.output import check_new_directory, check_output_path, write_atomic
    from eval.record_file import record_system
    from toolkit import StateError

    if args.format == "ros2-bag":
        from eval.export.ros2_bag import check_topic

        check_new_directory(args.output, "-o")
        check_topic(args.human_topic)
    else:
        check_output_path(args.output, "-o")
    current = None
    if args.current_joints is not None:
        current = arg.state_vector(args.current_joints, "--current-joints")
        if current.shape != (6,):
            raise StateError(
                f"expected 6 joint angles [rad], got {len(current)}", "--current-joints"
            )
    record = motion_path(args.motion)
    system = record_system(record.data, args.scene, args.motion)
    traj = robot_trajectory(
        system,
        record.path,
        rate_hz=args.rate,
        joint_prefix=args.joint_prefix,
        current_joints_rad=current,
        start_tolerance_rad=args.start_tolerance,
        source=f"{record.kind} {Path(args.motion).name}",
    )
    rejected = goal_violations(traj.joint_names, points_of(traj), args.joint_prefix)
    if rejected:  # a bug of ours: never hand the robot what its controller refuses
        raise RuntimeError(f"the exported trajectory breaks the controller's rules: {rejected}")
    if args.format == "ros2-bag":
        from eval.export.ros2_bag import write_bag

        out = write_bag(traj, args.output, human_topic=args.human_topic)
    elif args.format == "follow-joint-trajectory":
        text = goal_yaml(
            traj,
            args.action_name,
            args.path_tolerance,
            args.goal_tolerance,
            file_name=Path(args.output).name,
        )
        out = write_atomic(args.output, text, "-o")
    else:
        from eval.export import write_csv

        out = write_csv(traj, args.output)
    print(
        f"wrote {out} ({args.format}): {len(traj.times_s)} points ({traj.sampling}) over "
        f"{traj.duration_s:.3f} s, joints {', '.join(traj.joint_names)}"
    )
    if traj.start_error_rad is not None:
        turns = [
            f"{n} {int(k):+d} turn{'s' if abs(k) != 1 else ''}"
            for n, k in zip(traj.joint_names, traj.unwrap_turns, strict=True)
            if k
        ]
        worst = float(max(abs(traj.start_error_rad)))
        print(
            f"start within {worst:.4f} rad of the measured joints (tolerance "
            f"{args.start_tolerance:g}); unwrapped: {', '.join(turns) or 'none'}"
        )
    else:
        print("no --current-joints: the start is not checked against the robot")
    return 0
