"""MPPI baseline: clamped dynamics, batched kinematics in the loop, convergence, certification."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pinocchio as pin
import pytest

from planners import certify_path, plan, sample_goal
from planners.mppi import MPPIOptions, MPPIPlanner
from planners.vector_field import resample
from toolkit import CoupledSystem, UnknownNameError

SMALL = MPPIOptions(samples=64)


def easy_goal(system: CoupledSystem, degrees: float = 10.0) -> np.ndarray:
    """The rest pose with the shoulder moved ``degrees`` (flexion, abduction), robot following."""
    start = system.rest_state()
    q_H = start[6:] + np.radians([degrees, degrees, 0.0, 0.0])
    T = system.model.transform_grasp_human_to_world(np.concatenate([start[:6], q_H]))
    q_R = system.ik.same_branch(T.homogeneous, start[:6])
    goal = np.concatenate([q_R, q_H])
    assert system.is_valid(goal)
    return goal


def test_options_are_checked():
    with pytest.raises(ValueError):
        MPPIOptions(samples=1)
    with pytest.raises(ValueError):
        MPPIOptions(action_smoothing=0.0)
    with pytest.raises(UnknownNameError):
        MPPIOptions(goal_metric="task")


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_rollouts_respect_control_bounds_and_limits(scene, request):
    system: CoupledSystem = request.getfixturevalue(scene)
    m = system.model
    planner = MPPIPlanner(system, options=SMALL)
    rng = np.random.default_rng(0)
    x = system.rest_state()
    # one iteration: nominal controls within the bound, every rollout state within the limits
    U = rng.uniform(-0.2, 0.2, (8, 6))  # a nominal beyond the bound is clipped
    U_new, nominal, *_ = planner.update(x, np.clip(U, -0.05, 0.05), x, rng)
    assert np.abs(U_new).max() <= SMALL.control_limit_rad
    assert np.array_equal(nominal[0], x)
    states, _, _ = planner.dynamics.rollout(x, rng.uniform(-0.05, 0.05, (64, 8, 6)))
    flat = states.reshape(-1, 10)
    assert np.all(flat >= m.x_lower - 1e-12) and np.all(flat <= m.x_upper + 1e-12)
    # even absurd increments leave the robot within its limits and the arm within its ROM
    wild = np.repeat(x[None], 50, axis=0)
    out, _, _ = planner.dynamics(wild, rng.uniform(-10.0, 10.0, (50, 6)), 3, 1)
    assert np.all(out >= m.x_lower - 1e-12) and np.all(out <= m.x_upper + 1e-12)


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_an_executed_step_is_the_command_as_it_is(scene, request):
    """The original executed the follower's command (norm up to 0.3 rad), not clipped to the
    samples' control limit: the easy goal's robot increment nearly reaches it in one step."""
    system: CoupledSystem = request.getfixturevalue(scene)
    planner = MPPIPlanner(system, options=SMALL)
    x, goal = system.rest_state(), easy_goal(system)
    command = goal[:6] - x[:6]
    limit = SMALL.control_limit_rad
    assert np.abs(command).max() > 4 * limit
    new, why = planner.executor.step(x, command)
    clipped, _ = planner.executor.step(x, np.clip(command, -limit, limit))
    assert new is not None and clipped is not None, why
    left = np.abs(new[-1] - goal).max()
    assert left < 0.02 and left < 0.1 * np.abs(clipped[-1] - goal).max()


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_the_nominal_follows_the_guide_to_the_goal_at_the_originals_spacing(scene, request):
    """The original's nominal: differences of the guide's waypoints 1/density rad apart, to the
    goal, one per waypoint; only the samples are clipped to the control limit."""
    system: CoupledSystem = request.getfixturevalue(scene)
    planner = MPPIPlanner(system, options=SMALL)
    x, goal = system.rest_state(), easy_goal(system, 18.0)
    guide = planner.guide.reference_path(x, goal)
    U = planner.guide.controls(x, guide, goal)
    spacing = 1.0 / SMALL.waypoint_density_per_rad
    assert np.abs(x[:6] + U.sum(axis=0) - goal[:6]).max() < 1e-9  # it reaches the goal
    assert np.linalg.norm(U, axis=1).max() <= spacing + 1e-9 and not U[-1].any()
    length = np.linalg.norm(np.diff(resample(guide[:, :6], 500), axis=0), axis=1).sum()
    assert len(U) >= length / spacing and np.abs(U).max() > 2 * SMALL.control_limit_rad
    # an iteration keeps the nominal's steps (only its samples are bounded), so its rollout ends
    # nearer the goal than the same controls clipped to the control limit would
    it = planner.update(x, U, goal, np.random.default_rng(4))
    assert np.abs(it.controls).max() > 1.5 * SMALL.control_limit_rad
    limit = SMALL.control_limit_rad
    clipped, _, _ = planner.dynamics.rollout(x, np.clip(it.controls, -limit, limit)[None], True)
    left = np.linalg.norm(goal[:6] - it.nominal[-1, :6])
    assert left < 0.75 * np.linalg.norm(goal[:6] - clipped[0, -1, :6])


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_the_arm_follows_smoothly_near_the_shoulders_coordinate_singularity(scene, request):
    """At 87 degrees of abduction the flexion and external-rotation axes nearly align; the
    original's damped IK moves the arm a little for a small robot command, where nearly undamped
    steps swung both angles by about a radian (and out on the far side of the range)."""
    system: CoupledSystem = request.getfixturevalue(scene)
    planner = MPPIPlanner(system, options=SMALL)
    x0 = system.rest_state()
    q_H = np.array([0.8, 1.52, 0.2, 0.7])
    T = system.model.transform_grasp_human_to_world(np.concatenate([x0[:6], q_H]))
    x = np.concatenate([system.ik.same_branch(T.homogeneous, x0[:6]), q_H])
    U = np.random.default_rng(5).uniform(-0.05, 0.05, (100, 6))
    n = SMALL.execute_human_ik_iterations
    out, _, _ = planner.dynamics(np.repeat(x[None], 100, axis=0), U, n, 0, step_tol_rad=1e-10)
    moved = np.abs(out[:, 6:] - x[6:]).max(axis=1)
    assert np.median(moved) < 0.1 and moved.max() < 0.3


def test_rollout_states_match_pinocchio_and_stay_near_the_manifold(supine):
    m = supine.model
    planner = MPPIPlanner(supine, options=SMALL)
    rng = np.random.default_rng(1)
    x = supine.rest_state()
    states, e_pos, _ = planner.dynamics.rollout(x, rng.uniform(-0.02, 0.02, (6, 10, 6)))
    flat = states.reshape(-1, 10)
    kin = planner.kinematics
    T_r = kin.transform_frame_to_world(flat, kin.grasp_robot)
    T_h = kin.transform_frame_to_world(flat, kin.grasp_human)
    for i, y in enumerate(flat):
        pin.framesForwardKinematics(m.model, m.data, m.q_from_x(y))
        assert np.abs(m.data.oMf[m.frame_grasp_robot].homogeneous - T_r[i]).max() < 1e-9
        assert np.abs(m.data.oMf[m.frame_grasp_human].homogeneous - T_h[i]).max() < 1e-9
    # the arm follows small robot increments: the rollouts stay close to the contact manifold
    pos, _ = planner.kinematics.contact_error(flat)
    assert pos.max() < 5e-3 and e_pos.max() < 0.02


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_iterations_lower_the_cost_of_a_poor_nominal(scene, request):
    system: CoupledSystem = request.getfixturevalue(scene)
    planner = MPPIPlanner(system, options=SMALL)
    x, goal = system.rest_state(), easy_goal(system)
    rng = np.random.default_rng(2)
    U = -planner.guide.controls(x, planner.guide.reference_path(x, goal), goal)  # away
    costs = []
    for _ in range(8):
        U, _, cost, _, _ = planner.update(x, U, goal, rng)
        costs.append(cost)
    assert costs[-1] < 0.9 * costs[0]
    assert all(b <= 1.01 * a for a, b in itertools.pairwise(costs))


def test_easy_query_distance_decreases_and_goal_is_reached(supine):
    goal = easy_goal(supine, 25.0)
    options = dataclasses.replace(SMALL, replan_every_steps=1, reference_waypoints=2)
    planner = MPPIPlanner(supine, options=options)
    result = planner.solve(supine.rest_state(), [goal], np.random.default_rng(0), 20.0)
    assert result.success, result.reason
    distance = [h.distance for h in planner.history]
    assert len(distance) >= 3
    assert all(b < a for a, b in itertools.pairwise(distance))
    assert np.array_equal(result.path[-1], goal)  # the final approach reached the goal itself
    # the follower tracked the nominal rollout, then the goal, as the original did
    assert np.array_equal(planner.follower.trajectory[-1], goal)
    assert result.stats["executed_steps"] >= len(distance) and result.stats["rejected_steps"] == 0
    assert certify_path(supine, result.path).ok


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_plan_with_mppi_is_certified_and_deterministic(scene, request):
    system: CoupledSystem = request.getfixturevalue(scene)
    start, goal = system.rest_state(), easy_goal(system)
    runs = [
        plan(system, start, goal, planner="mppi", options=SMALL, seed=3, time_limit_s=20.0)
        for _ in range(2)
    ]
    r = runs[0]
    assert r.success, r.reason
    assert r.planner == "mppi" and r.space == "joint" and r.tree_sizes == ()
    cert = certify_path(system, r.path)
    assert cert.ok and cert.max_step_rad <= system.scene.tolerances.max_step_rad + 1e-9
    assert np.allclose(r.path[0], start) and np.allclose(r.path[-1], goal)
    assert r.max_contact_pos_error_m < 1e-6
    assert np.array_equal(r.path, runs[1].path)
    assert r.to_json()["stats"]["iterations"] >= 1


def test_plan_rejects_other_spaces_for_mppi(supine):
    start = supine.rest_state()
    with pytest.raises(UnknownNameError):
        plan(supine, start, easy_goal(supine), planner="mppi", space="chart")


def test_a_table_ii_query_at_the_default_settings(supine):
    """The paper's protocol (rest pose to a sampled goal) with K = 500 and every default."""
    goal = sample_goal(supine, np.random.default_rng(1002))
    r = plan(supine, supine.rest_state(), goal, planner="mppi", seed=2, time_limit_s=30.0)
    assert r.success, r.reason
    assert certify_path(supine, r.path).ok


def test_mppi_stops_at_its_time_limit_inside_an_update(seated) -> None:
    """One MPPI update (500 rollouts of the damped arm IK) took seconds, and the search checked
    its time only between updates: at a 0.5 s limit it planned for 1-8 s (issue 10)."""
    import time

    from planners import plan, sample_goal

    goal = sample_goal(seated, np.random.default_rng(4))
    plan(seated, seated.rest_state(), goal, planner="mppi", time_limit_s=0.05, seed=4)  # warm
    t0 = time.perf_counter()
    r = plan(seated, seated.rest_state(), goal, planner="mppi", time_limit_s=0.5, seed=4)
    assert not r.success and "time limit" in r.reason
    assert time.perf_counter() - t0 < 0.5 + 0.5  # within one rollout step (~0.1 s) and setup
