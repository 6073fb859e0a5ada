"""Timing, the physics model and the executor, against independent references."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from eval.cli import EXIT_USAGE, main
from planners.execution import Push, execute
from planners.goals import sample_goal
from planners.plan import plan
from planners.timing import joint_limits, time_parameterize
from toolkit import ArgumentError, CoupledSystem, SceneError, UnknownNameError
from toolkit.physics import Disturbance, Simulation, build_physics_model

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def supine_plan(supine: CoupledSystem):
    """A short supine plan (goal seed 1) and its goal."""
    goal = sample_goal(supine, np.random.default_rng(1))
    r = plan(supine, supine.rest_state(), goal, seed=1)
    assert r.success, r.reason
    return r, goal


@pytest.fixture(scope="module")
def supine_physics(supine: CoupledSystem):
    return build_physics_model(supine.scene, supine.model.tree)


def test_trajectory_respects_every_limit_at_every_sample(supine, supine_plan) -> None:
    r, _ = supine_plan
    tr = time_parameterize(supine, r.path)
    speed, accel = joint_limits(supine)
    assert np.all(np.abs(tr.velocities) <= speed + 1e-12)
    assert np.all(np.abs(tr.accelerations) <= accel + 1e-12)
    np.testing.assert_array_equal(tr.positions[0], r.path[0])
    np.testing.assert_array_equal(tr.positions[-1], r.path[-1])
    assert np.abs(tr.velocities[[0, -1]]).max() < 1e-6  # at rest at both ends
    # velocities are the positions' derivative (central differences)
    dt = np.diff(tr.times_s)[:-1]
    fd = (tr.positions[2:] - tr.positions[:-2]) / (dt[:, None] * 2)
    assert np.abs(fd[:-1] - tr.velocities[1:-2]).max() < 0.02 * speed.max()
    assert tr.duration_s == tr.times_s[-1] > 0
    # the comfort limits bind somewhere: the trajectory is not needlessly slow
    ratio = max((np.abs(tr.velocities) / speed).max(), (np.abs(tr.accelerations) / accel).max())
    assert ratio > 0.9


def test_a_waypoint_that_barely_changes_the_path_barely_changes_its_timing(
    supine, supine_plan
) -> None:
    """A near-duplicate waypoint, or a last chord a tenth as long, leaves the path as it was;
    its timing must not slow down (a sharp bend of the spline between toppra's grid points, or
    the spline's end, used to slow whole trajectories down by a third to a half)."""
    r, _ = supine_plan
    path = r.path
    base = time_parameterize(supine, path).duration_s
    mid = len(path) // 2
    near_duplicate = np.insert(path, mid + 1, path[mid] + 1e-5, axis=0)
    short_end = path.copy()
    short_end[-1] = path[-2] + 0.1 * (path[-1] - path[-2])
    for variant in (near_duplicate, short_end):
        tr = time_parameterize(supine, variant)
        assert tr.duration_s <= 1.03 * base
        np.testing.assert_array_equal(tr.positions[-1], variant[-1])


def test_physics_model_matches_pinocchio_kinematics(supine, supine_physics) -> None:
    """MuJoCo (shoulder as a ball joint) and Pinocchio (three hinges) put the grasp frames at
    the same poses; the simulation reads the same angles back."""
    pm = supine_physics
    m = pm.model
    sim = Simulation(
        pm, Disturbance("none", supine.scene.disturbances, 1.0, np.random.default_rng(0))
    )
    rng = np.random.default_rng(0)
    robot, human = pm.grasp_bodies
    d = sim.data
    for x in rng.uniform(supine.model.x_lower, supine.model.x_upper, (20, 10)):
        sim.set_state(x)
        mujoco.mj_kinematics(m, d)
        for body, T in (
            (robot, supine.model.transform_grasp_robot_to_world(x)),
            (human, supine.model.transform_grasp_human_to_world(x)),
        ):
            np.testing.assert_allclose(d.xpos[body], T.translation, atol=1e-9)
            np.testing.assert_allclose(d.xmat[body].reshape(3, 3), T.rotation, atol=1e-9)
        if abs(abs(x[7]) - np.pi / 2) > 0.3:  # away from the shoulder's singularity: exact
            np.testing.assert_allclose(sim.state(x + 0.01), x, atol=2e-4)


def test_arm_masses_and_passive_joints_come_from_the_scene(supine, supine_physics) -> None:
    p, h = supine.scene.physics, supine.scene.human
    pm = supine_physics
    m = pm.model
    up = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "human_upper_arm")
    fore = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "human_forearm")
    fr = p.segment_mass_fractions
    assert m.body_mass[up] == pytest.approx(fr[0] * p.body_mass_kg)
    assert m.body_mass[fore] == pytest.approx((fr[1] + fr[2]) * p.body_mass_kg)
    assert -m.body_ipos[up][2] == pytest.approx(p.upper_arm_com_fraction * h.upper_arm_length_m)
    sim = Simulation(
        pm, Disturbance("none", supine.scene.disturbances, 1.0, np.random.default_rng(0))
    )
    x = supine.rest_state()
    x[6] += 0.1  # 0.1 rad of flexion and of elbow flexion from the rest pose
    x[9] += 0.1
    sim.set_state(x)
    mujoco.mj_forward(m, sim.data)
    spring = sim.data.qfrc_spring[pm.arm_dofs]
    assert spring[3] == pytest.approx(-0.1 * p.elbow_stiffness_nm_rad, rel=1e-9)
    assert np.linalg.norm(spring[:3]) == pytest.approx(0.1 * p.shoulder_stiffness_nm_rad, rel=1e-6)


def test_without_disturbance_execution_tracks_the_plan(supine, supine_plan) -> None:
    r, goal = supine_plan
    e = execute(supine, supine.rest_state(), goal, seed=1, disturbance="none")
    assert e.success, e.reason
    assert e.replans == 0 and e.repairs == 0
    tol = supine.scene.tolerances
    # independent of the executor's own bookkeeping: recompute the residual of every state
    errs = [supine.constraint.error(x) for x in e.executed_states]
    assert max(er.pos_m for er in errs) < tol.contact_pos_m
    assert max(er.rot_rad for er in errs) < tol.contact_rot_rad
    tr = time_parameterize(supine, r.path)
    robot_dev = [
        np.abs(x[:6] - tr.sample(t)[0][:6]).max()
        for t, x in zip(e.executed_times_s, e.executed_states, strict=True)
    ]
    assert max(robot_dev) < supine.scene.execution.drift_joint_rad
    assert np.abs(e.executed_states[-1] - r.path[-1]).max() < 0.01
    assert 0 < e.peak_grasp_force_n < supine.scene.physics.max_grasp_force_n
    assert e.executed_time_s >= tr.duration_s
    j = e.to_json()
    for key in (
        "success",
        "reason",
        "scene",
        "seed",
        "disturbance",
        "joint_names",
        "executed_states",
        "executed_times_s",
        "replans",
        "repairs",
        "initial_planning_time_s",
        "total_planning_time_s",
        "executed_time_s",
        "max_contact_pos_error_m",
        "max_contact_rot_error_rad",
        "min_clearance_m",
        "max_rom_overshoot_rad",
        "peak_grasp_force_n",
        "peak_arm_speed_rad_s",
    ):
        assert key in j
    json.dumps(j)


@pytest.mark.parametrize("disturbance", ("none", "tremor", "resist", "tracking"))
def test_an_injected_push_is_detected_repaired_and_the_task_succeeds(
    supine, supine_plan, disturbance
) -> None:
    _, goal = supine_plan
    bump = Push(1.0, 0.3, (100.0,) + (0.0,) * 9)  # someone leans on the robot's base joint
    e = execute(supine, supine.rest_state(), goal, seed=1, disturbance=disturbance, push=bump)
    assert e.repairs >= 1, e.events
    assert e.success, e.reason
    # the push shows as a drift off the plan, or as a force the robot yields to
    seen = [ev for ev in e.events if ev.action in ("yield", "hold") and ev.time_s >= 1.0]
    assert seen and seen[0].time_s < 1.0 + 0.3 + 0.1, e.events


def test_same_seed_same_record(supine, supine_plan) -> None:
    _, goal = supine_plan
    a = execute(supine, supine.rest_state(), goal, seed=1, disturbance="resist", hold_s=0.1)
    b = execute(supine, supine.rest_state(), goal, seed=1, disturbance="resist", hold_s=0.1)
    np.testing.assert_array_equal(a.executed_states, b.executed_states)
    assert a.peak_grasp_force_n == b.peak_grasp_force_n


def test_disturbances_act_as_named(supine, supine_physics) -> None:
    spec = supine.scene.disturbances
    rng = np.random.default_rng(0)
    tremor = Disturbance("tremor", spec, 2.0, rng)
    torques = np.array([tremor.arm_torque_nm(t, np.zeros(4), 1.0) for t in np.linspace(0, 1, 400)])
    amp = np.abs(torques).max(axis=0)
    assert amp[3] == pytest.approx(2.0 * spec.tremor_torque_nm, rel=1e-3)  # the elbow
    np.testing.assert_allclose(amp[:3], spec.shoulder_fraction * amp[3], rtol=2e-3)
    slip = Disturbance("slip", spec, 1.0, rng)
    assert slip.grasp_offset_m(1e6) == pytest.approx(spec.slip_max_m)
    sim = Simulation(supine_physics, slip)
    x = supine.rest_state()
    sim.reset(x)
    for _ in range(int(3.0 / sim.timestep_s)):  # the cuff creeps: the grasp residual grows
        sim.step(x[:6], np.zeros(6))
    assert supine.constraint.error(sim.state()).pos_m == pytest.approx(spec.slip_max_m, rel=0.2)


def test_bad_execution_input_is_a_typed_error(supine, supine_plan) -> None:
    _, goal = supine_plan
    with pytest.raises(UnknownNameError, match="disturbance"):
        execute(supine, supine.rest_state(), goal, disturbance="earthquake")
    with pytest.raises(ArgumentError, match="scale"):
        execute(supine, supine.rest_state(), goal, disturbance_scale=-1.0)
    custom = CoupledSystem(str(DATA / "seated_custom.toml"))
    with pytest.raises(SceneError, match="timing"):
        execute(custom, custom.rest_state(), custom.rest_state())


def test_m4c_execute(capsys, tmp_path) -> None:
    out = tmp_path / "run.json"
    code = main(
        [
            "execute",
            "--scene",
            "supine",
            "--seed",
            "1",
            "--disturbance",
            "none",
            "--json",
            "-o",
            str(out),
        ]
    )
    printed = json.loads(capsys.readouterr().out)
    assert code == 0 and printed["success"] and json.loads(out.read_text()) == printed
    assert len(printed["executed_states"][0]) == 10
    assert main(["execute", "--disturbance", "quake"]) == EXIT_USAGE
    assert main(["execute", "--disturbance-scale", "-2"]) == EXIT_USAGE
    assert "disturbance" in capsys.readouterr().err


def test_m4c_plan_timed_exports_the_trajectory(supine, capsys) -> None:
    code = main(["plan", "--scene", "supine", "--seed", "1", "--timed", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    tr = out["trajectory"]
    speed, accel = joint_limits(supine)
    assert np.all(np.abs(np.array(tr["velocities"])) <= speed + 1e-12)
    assert np.all(np.abs(np.array(tr["accelerations"])) <= accel + 1e-12)
    assert tr["positions"][-1] == out["path"][-1] and tr["times_s"][-1] == tr["duration_s"]


def test_rest_to_rest_timing_respects_the_limits_and_follows_the_path(supine, supine_plan) -> None:
    """The fallback for paths toppra cannot parameterise: straight segments, rest to rest."""
    from planners.timing import _rest_to_rest

    r, _ = supine_plan
    speed, accel = joint_limits(supine)
    tr = _rest_to_rest(r.path, speed, accel, 0.01)
    assert np.all(np.abs(tr.velocities) <= speed + 1e-12)
    assert np.all(np.abs(tr.accelerations) <= accel + 1e-12)
    np.testing.assert_array_equal(tr.positions[[0, -1]], r.path[[0, -1]])
    # every sample lies on the straight segment between two consecutive waypoints
    for x in tr.positions[:: max(1, len(tr.positions) // 50)]:
        a, b = r.path[:-1], r.path[1:]
        u = np.clip(np.einsum("ij,ij->i", x - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0, 1)
        assert np.min(np.abs(a + u[:, None] * (b - a) - x).max(axis=1)) < 1e-9
