"""The robot's trajectory as a rosbag2 (MCAP storage, version 8 metadata, which Humble and later
read) written by ``rosbags`` without a ROS install (``pip install -e ".[ros]"``).

Topics (none is a controller's command topic, so replaying the bag moves no robot):

- `TRAJECTORY_TOPIC`: one ``trajectory_msgs/msg/JointTrajectory``, the robot's six joints
  with positions, velocities and accelerations at every sample;
- the person's four joints as ``sensor_msgs/msg/JointState``, one per sample
  (``/human_arm/joint_states`` by default), never in the robot's trajectory;
- ``/tf``: the planned grasp frame of the robot, ``tf2_msgs/msg/TFMessage`` per sample, from
  `WORLD_FRAME` to `GRASP_FRAME`.

Message times are ``start_ns`` plus the sample's time (0 by default: the same input gives the
same bag).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from eval.export.follow_joint_trajectory import duration
from eval.export.robot_trajectory import RobotTrajectory
from eval.output import check_new_directory
from toolkit import ArgumentError

TRAJECTORY_TOPIC = "/manip4care/planned_trajectory"
HUMAN_TOPIC = "/human_arm/joint_states"
TF_TOPIC = "/tf"
WORLD_FRAME = "world"
GRASP_FRAME = "manip4care_grasp_planned"
BAG_VERSION = 8  # Humble's rosbag2 does not load version 9 metadata
COMMAND_TOPIC_ENDINGS = ("/joint_trajectory", "/commands", "/follow_joint_trajectory")


def _typestore() -> Any:
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:  # the optional extra
        raise ArgumentError("--format ros2-bag", 'needs rosbags: pip install -e ".[ros]"') from exc
    return get_typestore(Stores.ROS2_HUMBLE)


def _f64(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(-1)  # empty ones too


def check_topic(topic: str, flag: str = "--human-topic") -> str:
    """A ROS 2 topic name that is not a controller's command topic."""
    ok = topic.startswith("/") and all(c.isalnum() or c in "/_" for c in topic)
    if not ok or "//" in topic or topic.endswith("/"):
        raise ArgumentError(flag, f"{topic!r} is not a ROS 2 topic name such as /human_arm/js")
    if topic.endswith(COMMAND_TOPIC_ENDINGS) or topic in (TRAJECTORY_TOPIC, TF_TOPIC):
        raise ArgumentError(
            flag, f"{topic} is a command topic or taken: a replay must move nothing"
        )
    return topic


def write_bag(
    traj: RobotTrajectory,
    out: str | Path,
    human_topic: str = HUMAN_TOPIC,
    start_ns: int = 0,
    flag: str = "-o",
) -> Path:
    """Write the bag directory ``out`` (which must not exist) and return it; written in a
    temporary directory beside it and renamed, so a failure leaves nothing behind.

    Raises:
        OutputPathError: ``out`` exists or its parent cannot be written.
        ArgumentError: rosbags is not installed; a topic that is not one.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _typestore()
    check_topic(human_topic)
    out = check_new_directory(out, flag)
    parent = out.parent if str(out.parent) else Path(".")
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Duration = T["builtin_interfaces/msg/Duration"]

    def header(t_ns: int, frame: str = "") -> Any:
        return Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame)

    stamps = [start_ns + round(float(t) * 1e9) for t in traj.times_s]
    points = []
    for t, q, qd, qdd in zip(
        traj.times_s, traj.positions_rad, traj.velocities_rad_s, traj.accelerations_rad_s2,
        strict=True,
    ):  # fmt: skip
        sec, nanosec = duration(float(t))
        points.append(
            T["trajectory_msgs/msg/JointTrajectoryPoint"](
                positions=_f64(q),
                velocities=_f64(qd),
                accelerations=_f64(qdd),
                effort=_f64([]),
                time_from_start=Duration(sec=sec, nanosec=nanosec),
            )
        )
    trajectory = T["trajectory_msgs/msg/JointTrajectory"](
        header=header(start_ns), joint_names=list(traj.joint_names), points=points
    )
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    bag = tmp / out.name
    try:
        with Writer(bag, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as w:
            c_traj = w.add_connection(TRAJECTORY_TOPIC, trajectory.__msgtype__, typestore=ts)
            w.write(c_traj, start_ns, ts.serialize_cdr(trajectory, trajectory.__msgtype__))
            js_type, tf_type = "sensor_msgs/msg/JointState", "tf2_msgs/msg/TFMessage"
            c_human = w.add_connection(human_topic, js_type, typestore=ts)
            c_tf = w.add_connection(TF_TOPIC, tf_type, typestore=ts)
            for k, stamp in enumerate(stamps):
                js = T[js_type](
                    header=header(stamp),
                    name=list(traj.human_joint_names),
                    position=_f64(traj.human_positions_rad[k]),
                    velocity=_f64(traj.human_velocities_rad_s[k]),
                    effort=_f64([]),
                )
                w.write(c_human, stamp, ts.serialize_cdr(js, js_type))
                w.write(
                    c_tf,
                    stamp,
                    ts.serialize_cdr(
                        _tf(T, header(stamp, WORLD_FRAME), traj.grasp_to_world[k]), tf_type
                    ),
                )
        os.replace(bag, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _tf(T: Any, head: Any, M: np.ndarray) -> Any:
    import pinocchio as pin

    q = pin.Quaternion(np.asarray(M[:3, :3]))
    transform = T["geometry_msgs/msg/Transform"](
        translation=T["geometry_msgs/msg/Vector3"](
            x=float(M[0, 3]), y=float(M[1, 3]), z=float(M[2, 3])
        ),
        rotation=T["geometry_msgs/msg/Quaternion"](x=q.x, y=q.y, z=q.z, w=q.w),
    )
    stamped = T["geometry_msgs/msg/TransformStamped"](
        header=head, child_frame_id=GRASP_FRAME, transform=transform
    )
    return T["tf2_msgs/msg/TFMessage"](transforms=[stamped])


def read_bag(path: str | Path) -> dict[str, list[tuple[int, Any]]]:
    """Every message of a bag by topic, as (timestamp [ns], message), in the order written."""
    from rosbags.rosbag2 import Reader

    ts = _typestore()
    out: dict[str, list[tuple[int, Any]]] = {}
    with Reader(path) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, ts.deserialize_cdr(raw, conn.msgtype)))
    return out
