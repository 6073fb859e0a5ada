"""`m4c export-trajectory` and `eval.export`: the robot's trajectory as a UR driver takes it.

References: the controller's acceptance rules (`goal_violations`, each shown to fire), rosbags
reading back what it wrote, the path the planner certified (the knots), the scene's limits
(`planners.timing.joint_limits`) and the closed loop (the robot's grasp frame where the arm's is).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from eval.cli import main
from eval.export import (
    Point,
    StartMismatchError,
    goal_violations,
    goal_yaml,
    points_of,
    read_csv,
    robot_trajectory,
    write_csv,
)
from eval.export.follow_joint_trajectory import duration
from eval.export.ros2_bag import HUMAN_TOPIC, TF_TOPIC, TRAJECTORY_TOPIC, read_bag, write_bag
from planners import plan, sample_goal
from planners.timing import joint_limits
from toolkit import JOINT_NAMES, ArgumentError, OutputPathError, StateError

UR = list(JOINT_NAMES[:6])


@pytest.fixture(scope="module")
def planned(supine) -> np.ndarray:
    """A supine plan's path (goal seed 1)."""
    goal = sample_goal(supine, np.random.default_rng(1))
    r = plan(supine, supine.rest_state(), goal, seed=1)
    assert r.success, r.reason
    return r.path


@pytest.fixture(scope="module")
def traj(supine, planned):
    return robot_trajectory(supine, planned)


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "plan.json"
    assert main(["plan", "--scene", "supine", "--seed", "1", "-o", str(out)]) == 0
    return out


def test_the_trajectory_keeps_the_scenes_limits_and_rests_at_both_ends(supine, planned, traj):
    speed, accel = joint_limits(supine)
    assert traj.joint_names == tuple(UR) and traj.human_joint_names == tuple(JOINT_NAMES[6:])
    assert traj.times_s[0] == 0.0 and np.all(np.diff(traj.times_s) > 0)
    np.testing.assert_allclose(np.diff(traj.times_s)[:-1], 1 / 125, atol=1e-12)
    assert np.all(np.abs(traj.velocities_rad_s) <= speed[:6] + 1e-12)
    assert np.all(np.abs(traj.accelerations_rad_s2) <= accel[:6] + 1e-9)
    assert np.all(np.abs(traj.human_velocities_rad_s) <= speed[6:] + 1e-12)
    np.testing.assert_array_equal(traj.positions_rad[0], planned[0, :6])
    np.testing.assert_array_equal(traj.positions_rad[-1], planned[-1, :6])
    np.testing.assert_array_equal(traj.human_positions_rad[-1], planned[-1, 6:])
    assert not traj.velocities_rad_s[0].any() and not traj.velocities_rad_s[-1].any()
    # the velocities are the positions' derivative (central differences)
    dt = np.diff(traj.times_s)[:-1]
    fd = (traj.positions_rad[2:-1] - traj.positions_rad[:-3]) / (2 * dt[1:, None])
    assert np.abs(fd - traj.velocities_rad_s[1:-2]).max() < 2e-3


def test_at_the_knots_the_trajectory_passes_the_certified_waypoints(supine, planned):
    knots = robot_trajectory(supine, planned, rate_hz=None)
    keep = np.concatenate([[True], np.abs(np.diff(planned, axis=0)).max(axis=1) > 1e-9])
    assert knots.sampling == "knots" and len(knots.times_s) == keep.sum()
    np.testing.assert_allclose(knots.positions_rad, planned[keep, :6], atol=1e-9)
    np.testing.assert_allclose(knots.human_positions_rad, planned[keep, 6:], atol=1e-9)
    assert np.all(np.diff(knots.times_s) > 0)


def test_the_planned_grasp_frame_is_where_the_arm_is_held(supine, planned, traj):
    """The robot's grasp frame (exported) meets the arm's (computed here from the arm's joints)
    to the contact tolerance at the knots: the closed loop, not a copy of one side."""
    knots = robot_trajectory(supine, planned, rate_hz=None)
    m = supine.model
    for M, q, h in zip(
        knots.grasp_to_world, knots.positions_rad, knots.human_positions_rad, strict=True
    ):
        arm = m.transform_grasp_human_to_world(np.r_[q, h]).homogeneous
        assert np.linalg.norm(M[:3, 3] - arm[:3, 3]) <= supine.scene.tolerances.contact_pos_m


def test_the_exported_goal_passes_every_acceptance_rule(traj):
    assert goal_violations(traj.joint_names, points_of(traj)) == []
    prefixed = dataclasses.replace(traj, joint_names=tuple("left_" + n for n in UR))
    assert goal_violations(prefixed.joint_names, points_of(prefixed), "left_") == []
    assert goal_violations(prefixed.joint_names, points_of(prefixed)) != []  # prefix not given


def _point(**change) -> Point:
    base = Point([0.0] * 6, [0.0] * 6, [0.0] * 6, [], 1, 0)
    return dataclasses.replace(base, **change)


@pytest.mark.parametrize(
    ("names", "points", "expected"),
    [
        (UR[:5], [_point(positions=[0.0] * 5, velocities=[], accelerations=[])], "missing"),
        ([*UR, "human_elbow_flexion"], [_point(positions=[0.0] * 7, velocities=[],
                                               accelerations=[])], "unknown"),
        ([*UR, UR[0]], [_point(positions=[0.0] * 7, velocities=[], accelerations=[])],
         "repeated"),
        (UR, [], "no points"),
        (UR, [_point(), _point()], "strictly increase"),
        (UR, [_point(sec=2), _point(sec=1, nanosec=999_999_999)], "strictly increase"),
        (UR, [_point(positions=[0.0] * 5)], "positions for 6"),
        (UR, [_point(velocities=[0.0] * 3)], "velocities for 6"),
        (UR, [_point(accelerations=[0.0] * 7)], "accelerations for 6"),
        (UR, [_point(effort=[0.0] * 6)], "efforts"),
        (UR, [_point(positions=[math.nan] + [0.0] * 5)], "NaN"),
        (UR, [_point(), _point(sec=2, velocities=[0.0] * 5 + [1e-3])], "not zero"),
    ],
)  # fmt: skip
def test_each_acceptance_rule_rejects_what_it_names(names, points, expected):
    found = goal_violations(names, points)
    assert len(found) == 1 and expected in found[0], found


def test_a_trajectory_whose_last_velocity_is_not_zero_is_refused(traj):
    v = traj.velocities_rad_s.copy()
    v[-1, 3] = 1e-6
    moving = dataclasses.replace(traj, velocities_rad_s=v)
    assert goal_violations(moving.joint_names, points_of(moving)) == [
        "last point: velocities are not zero"
    ]
    # empty velocities are allowed (linear interpolation), and then nothing is checked
    bare = [dataclasses.replace(p, velocities=[], accelerations=[]) for p in points_of(traj)]
    assert goal_violations(traj.joint_names, bare) == []


def test_a_bag_reads_back_with_the_same_samples_names_and_times(tmp_path, supine, traj):
    out = write_bag(traj, tmp_path / "bag")
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 8 and meta["storage_identifier"] == "mcap"
    topics = read_bag(out)
    assert set(topics) == {TRAJECTORY_TOPIC, HUMAN_TOPIC, TF_TOPIC}
    (_, msg), = topics[TRAJECTORY_TOPIC]  # fmt: skip
    assert list(msg.joint_names) == UR
    pts = [
        Point(p.positions, p.velocities, p.accelerations, p.effort, p.time_from_start.sec,
              p.time_from_start.nanosec)
        for p in msg.points
    ]  # fmt: skip
    assert goal_violations(msg.joint_names, pts) == []
    np.testing.assert_array_equal([p.positions for p in pts], traj.positions_rad)
    np.testing.assert_array_equal([p.velocities for p in pts], traj.velocities_rad_s)
    np.testing.assert_array_equal([p.accelerations for p in pts], traj.accelerations_rad_s2)
    assert [(p.sec, p.nanosec) for p in pts] == [duration(t) for t in traj.times_s]
    assert all(p.positions.dtype == np.float64 and p.effort.dtype == np.float64 for p in msg.points)
    human = topics[HUMAN_TOPIC]
    assert len(human) == len(traj.times_s) == len(topics[TF_TOPIC])
    assert [t for t, _ in human] == [round(t * 1e9) for t in traj.times_s]
    assert all(list(m.name) == list(JOINT_NAMES[6:]) for _, m in human)
    np.testing.assert_array_equal([m.position for _, m in human], traj.human_positions_rad)
    _, tf = topics[TF_TOPIC][-1]
    tr = tf.transforms[0].transform.translation
    np.testing.assert_allclose([tr.x, tr.y, tr.z], traj.grasp_to_world[-1][:3, 3], atol=1e-12)
    # nothing lands on a controller's command topic
    assert not any(t.endswith(("/joint_trajectory", "/follow_joint_trajectory")) for t in topics)


def test_a_bag_never_overwrites_and_a_command_topic_is_refused(tmp_path, traj):
    (tmp_path / "taken").mkdir()
    with pytest.raises(OutputPathError, match="exists"):
        write_bag(traj, tmp_path / "taken")
    with pytest.raises(ArgumentError, match="command topic"):
        write_bag(traj, tmp_path / "b", human_topic="/scaled_jtc/joint_trajectory")
    assert not (tmp_path / "b").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_the_goal_yaml_is_the_trajectory_with_its_tolerances(traj):
    text = goal_yaml(traj, "/joint_trajectory_controller/follow_joint_trajectory", 0.3, 0.05)
    assert "ros2 action send_goal /joint_trajectory_controller/follow_joint_trajectory " in text
    goal = yaml.safe_load(text)
    t = goal["trajectory"]
    assert t["joint_names"] == UR
    pts = [
        Point(p["positions"], p["velocities"], p["accelerations"], [],
              p["time_from_start"]["sec"], p["time_from_start"]["nanosec"])
        for p in t["points"]
    ]  # fmt: skip
    assert goal_violations(t["joint_names"], pts) == []
    np.testing.assert_array_equal([p.positions for p in pts], traj.positions_rad)  # exact floats
    np.testing.assert_array_equal([p.accelerations for p in pts], traj.accelerations_rad_s2)
    assert [d["position"] for d in goal["path_tolerance"]] == [0.3] * 6
    assert [d["position"] for d in goal["goal_tolerance"]] == [0.05] * 6
    assert [d["name"] for d in goal["goal_tolerance"]] == UR


def test_csv_round_trip(tmp_path, traj):
    names, t, q, qd, qdd = read_csv(write_csv(traj, tmp_path / "t.csv"))
    assert names == UR
    header = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "q_shoulder_pan_joint"] and header[-1] == "qdd_wrist_3_joint"
    np.testing.assert_array_equal(t, traj.times_s)
    np.testing.assert_array_equal(q, traj.positions_rad)
    np.testing.assert_array_equal(qd, traj.velocities_rad_s)
    np.testing.assert_array_equal(qdd, traj.accelerations_rad_s2)


def test_a_measured_state_a_turn_away_is_unwrapped_and_one_far_off_refused(supine, planned, traj):
    measured = planned[0, :6].copy()
    assert planned[0, 0] < 0 and planned[0, 5] > 0
    measured[0] += 2 * math.pi  # the same posture, as the robot may report it
    measured[4] += 0.004  # within the start tolerance
    wrapped = robot_trajectory(supine, planned, current_joints_rad=measured)
    assert list(wrapped.unwrap_turns) == [1, 0, 0, 0, 0, 0]
    np.testing.assert_allclose(wrapped.positions_rad[:, 0], traj.positions_rad[:, 0] + 2 * math.pi)
    np.testing.assert_array_equal(wrapped.positions_rad[:, 1:], traj.positions_rad[:, 1:])
    assert abs(wrapped.start_error_rad[4] + 0.004) < 1e-12
    np.testing.assert_allclose(wrapped.grasp_to_world, traj.grasp_to_world, atol=1e-9)
    beyond = planned[0, :6].copy()
    beyond[5] += 2 * math.pi  # a turn on, past the joint's limit of 2 pi: no such robot state
    with pytest.raises(StateError, match="wrist_3_joint leaves its limits"):
        robot_trajectory(supine, planned, current_joints_rad=beyond)
    far = planned[0, :6].copy()
    far[2] += 0.05
    with pytest.raises(StartMismatchError, match="elbow_joint") as err:
        robot_trajectory(supine, planned, current_joints_rad=far)
    assert err.value.joint == "elbow_joint" and abs(err.value.difference_rad + 0.05) < 1e-12


def test_the_command_writes_each_format_and_accepts_negative_angles(tmp_path, plan_file, capsys):
    data = json.loads(plan_file.read_text())
    start = np.array(data["path"][0][:6])
    assert (start < 0).any()  # a leading minus, as every real UR5 state has
    joints = ",".join(repr(float(v)) for v in start)
    for fmt, out in (("csv", "t.csv"), ("follow-joint-trajectory", "g.yaml"), ("ros2-bag", "b")):
        argv = ["export-trajectory", str(plan_file), "--format", fmt, "-o", str(tmp_path / out)]
        assert main([*argv, "--current-joints", joints]) == 0, capsys.readouterr().err
    assert "start within 0.0000 rad" in capsys.readouterr().out
    _, _, q, _, _ = read_csv(tmp_path / "t.csv")
    np.testing.assert_array_equal(q[0], start)
    off = ",".join(repr(float(v)) for v in start + np.array([0, 0, 0.05, 0, 0, 0]))
    argv = ["export-trajectory", str(plan_file), "--format", "csv", "-o", str(tmp_path / "x.csv")]
    assert main([*argv, "--current-joints", off]) == 2
    err = capsys.readouterr().err
    assert "elbow_joint" in err and "+0.0500" not in err and "-0.0500 rad" in err
    assert not (tmp_path / "x.csv").exists()
    argv = ["export-trajectory", str(plan_file), "--format", "ros2-bag", "-o", str(tmp_path / "b")]
    assert main(argv) == 2
    assert "exists" in capsys.readouterr().err


def test_an_execution_recording_holds_every_channel_at_the_monitor_rate(tmp_path, supine, capsys):
    """``m4c execute --record``: read back with the ``mcap`` library (not the writer's): the ROS 2
    profile, CDR messages, one joint state per executed state for each chain, the grasp force
    per tick, and one log message per monitor event (a push makes some)."""
    from mcap.reader import make_reader

    from planners.execution import Push, execute

    goal = sample_goal(supine, np.random.default_rng(1))
    bump = Push(1.0, 0.3, (100.0,) + (0.0,) * 9)
    e = execute(supine, supine.rest_state(), goal, seed=1, disturbance="none", push=bump)
    assert e.events and e.disturbance_scale == 1.0
    doc = json.loads(json.dumps(e.to_json(), allow_nan=False))  # as m4c execute -o writes it
    assert np.nanmax(e.executed_grasp_force_n) == e.peak_grasp_force_n
    assert len(e.executed_grasp_force_n) == len(e.executed_states)
    from eval.export.ros2_bag import (
        EVENTS_TOPIC,
        FORCE_TOPIC,
        ROBOT_STATES_TOPIC,
        write_recording,
    )

    mcap_file = write_recording(doc, tmp_path / "run.mcap")
    assert (
        mcap_file == tmp_path / "run" / "run.mcap" and (tmp_path / "run" / "metadata.yaml").exists()
    )
    with mcap_file.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        counts = {
            c.topic: summary.statistics.channel_message_counts.get(cid, 0)
            for cid, c in summary.channels.items()
        }
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    n = len(e.executed_states)
    assert counts == {
        ROBOT_STATES_TOPIC: n,
        HUMAN_TOPIC: n,
        FORCE_TOPIC: int(np.isfinite(e.executed_grasp_force_n).sum()),
        EVENTS_TOPIC: len(e.events),
    }
    assert schemas[EVENTS_TOPIC] == "rcl_interfaces/msg/Log"
    topics = read_bag(tmp_path / "run")
    (_, last), = topics[ROBOT_STATES_TOPIC][-1:]  # fmt: skip
    np.testing.assert_array_equal(last.position, e.executed_states[-1, :6])
    levels = [m.level for _, m in topics[EVENTS_TOPIC]]
    info = ("note", "resume", "speed restored")
    assert levels == [40 if ev.action == "abort" else 20 if ev.action in info else 30
                      for ev in e.events]  # fmt: skip
