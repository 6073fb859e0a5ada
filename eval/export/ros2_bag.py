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

import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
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


def typestore(flag: str = "--format ros2-bag") -> Any:
    """The ROS 2 (Humble) message types of rosbags (``flag``: the option that needs them).

    Raises:
        ArgumentError: rosbags is not installed (the 'ros' extra).
    """
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:  # the optional extra
        raise ArgumentError(flag, 'needs rosbags: pip install -e ".[ros]"') from exc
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


@contextmanager
def _bag(out: str | Path, flag: str) -> Iterator[tuple[Any, Any]]:
    """A rosbag2 writer (MCAP, version 8) and the typestore, for the new directory ``out``:
    written in a temporary directory beside it and renamed at the end, so that a failure
    leaves nothing behind."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = typestore(flag)
    out = check_new_directory(out, flag)
    parent = out.parent if str(out.parent) else Path(".")
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=parent))
    try:
        bag = tmp / out.name
        with Writer(bag, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as writer:
            yield writer, ts
        os.replace(bag, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _at_ns(start_ns: int, t_s: float) -> int:
    """The message time [ns] of a sample ``t_s`` [s] after ``start_ns``."""
    return start_ns + round(float(t_s) * 1e9)


def _stamp(T: Any, t_ns: int) -> Any:
    return T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def _header(T: Any, t_ns: int, frame: str = "") -> Any:
    return T["std_msgs/msg/Header"](stamp=_stamp(T, t_ns), frame_id=frame)


def _joint_state(T: Any, t_ns: int, names: Any, q: Any, qd: Any) -> Any:
    return T["sensor_msgs/msg/JointState"](
        header=_header(T, t_ns), name=list(names), position=_f64(q), velocity=_f64(qd),
        effort=_f64([]),
    )  # fmt: skip


def write_bag(
    traj: RobotTrajectory,
    out: str | Path,
    human_topic: str = HUMAN_TOPIC,
    start_ns: int = 0,
    flag: str = "-o",
) -> Path:
    """Write the bag directory ``out`` (which must not exist) and return it.

    Raises:
        OutputPathError: ``out`` exists or its parent cannot be written.
        ArgumentError: rosbags is not installed; a topic that is not one.
    """
    check_topic(human_topic)
    js_type, tf_type = "sensor_msgs/msg/JointState", "tf2_msgs/msg/TFMessage"
    with _bag(out, flag) as (w, ts):
        T = ts.types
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
                    time_from_start=T["builtin_interfaces/msg/Duration"](sec=sec, nanosec=nanosec),
                )
            )
        trajectory = T["trajectory_msgs/msg/JointTrajectory"](
            header=_header(T, start_ns), joint_names=list(traj.joint_names), points=points
        )
        c_traj = w.add_connection(TRAJECTORY_TOPIC, trajectory.__msgtype__, typestore=ts)
        w.write(c_traj, start_ns, ts.serialize_cdr(trajectory, trajectory.__msgtype__))
        c_human = w.add_connection(human_topic, js_type, typestore=ts)
        c_tf = w.add_connection(TF_TOPIC, tf_type, typestore=ts)
        for k, t in enumerate(traj.times_s):
            stamp = _at_ns(start_ns, t)
            js = _joint_state(
                T, stamp, traj.human_joint_names, traj.human_positions_rad[k],
                traj.human_velocities_rad_s[k],
            )  # fmt: skip
            w.write(c_human, stamp, ts.serialize_cdr(js, js_type))
            tf = _tf(T, _header(T, stamp, WORLD_FRAME), traj.grasp_to_world[k])
            w.write(c_tf, stamp, ts.serialize_cdr(tf, tf_type))
    return Path(out)


# the monitor's actions as log levels (`planners.execution.actions`)
EVENT_LEVELS = {"abort": 40, "note": 20, "resume": 20, "speed restored": 20}  # else WARN (30)
ROBOT_STATES_TOPIC = "/joint_states"
FORCE_TOPIC = "/manip4care/grasp_force"
EVENTS_TOPIC = "/manip4care/monitor_events"


def recording_path(path: str | Path) -> Path:
    """The bag directory of ``--record NAME.mcap``: ``NAME/`` beside it, holding ``NAME.mcap``
    and ``metadata.yaml`` (what ``ros2 bag play NAME`` reads; Foxglove opens ``NAME.mcap``)."""
    p = Path(path)
    return p.with_suffix("") if p.suffix == ".mcap" else p


def write_recording(
    execution: Mapping[str, Any], out: str | Path, start_ns: int = 0, flag: str = "--record"
) -> Path:
    """The executed run of ``execution`` (an `ExecutionResult.to_json` object) as a rosbag2 at
    `recording_path` of ``out``, at the monitor's rate: the robot's joints on `/joint_states`,
    the person's on `HUMAN_TOPIC` (``sensor_msgs/JointState``, velocities by differences), the
    grasp force [N] on `FORCE_TOPIC` (``std_msgs/Float64``), and the monitor's events on
    `EVENTS_TOPIC` (``rcl_interfaces/Log``: aborts as errors, holds, yields, repairs and replans
    as warnings). Returns the ``.mcap`` file's path.

    Raises:
        OutputPathError: the bag directory exists or its parent cannot be written.
        ArgumentError: rosbags is not installed.
    """
    from toolkit.human_arm import HUMAN_JOINT_NAMES
    from toolkit.model import ROBOT_JOINT_NAMES

    states = np.asarray(execution["executed_states"], dtype=float).reshape(-1, 10)
    times = np.asarray(execution["executed_times_s"], dtype=float)
    force = np.array([math.nan if f is None else f for f in execution["executed_grasp_force_n"]])
    speeds = np.zeros_like(states)
    if len(states) > 1:
        speeds[1:] = np.diff(states, axis=0) / np.maximum(np.diff(times), 1e-9)[:, None]
    bag = recording_path(out)
    js, f64, log = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64", "rcl_interfaces/msg/Log"
    with _bag(bag, flag) as (w, ts):
        T = ts.types
        c_robot = w.add_connection(ROBOT_STATES_TOPIC, js, typestore=ts)
        c_human = w.add_connection(HUMAN_TOPIC, js, typestore=ts)
        c_force = w.add_connection(FORCE_TOPIC, f64, typestore=ts)
        c_events = w.add_connection(EVENTS_TOPIC, log, typestore=ts)
        for x, v, t, f in zip(states, speeds, times, force, strict=True):
            stamp = _at_ns(start_ns, t)
            robot = _joint_state(T, stamp, ROBOT_JOINT_NAMES, x[:6], v[:6])
            human = _joint_state(T, stamp, HUMAN_JOINT_NAMES, x[6:], v[6:])
            w.write(c_robot, stamp, ts.serialize_cdr(robot, js))
            w.write(c_human, stamp, ts.serialize_cdr(human, js))
            if math.isfinite(f):
                w.write(c_force, stamp, ts.serialize_cdr(T[f64](data=float(f)), f64))
        for t, action, detail in execution.get("events", []):
            stamp = _at_ns(start_ns, t)
            msg = T[log](
                stamp=_stamp(T, stamp),
                level=EVENT_LEVELS.get(action, 30),
                name="manip4care.monitor",
                msg=f"{action}: {detail}" if detail else action,
                file="",
                function="",
                line=0,
            )
            w.write(c_events, stamp, ts.serialize_cdr(msg, log))
    return bag / f"{bag.name}.mcap"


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

    ts = typestore()
    out: dict[str, list[tuple[int, Any]]] = {}
    with Reader(path) as reader:
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append((stamp, ts.deserialize_cdr(raw, conn.msgtype)))
    return out
