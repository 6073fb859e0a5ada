"""Planner tests: certified paths, independent residual checks, determinism, typed errors."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from planners import (
    CRRTConnectOptions,
    certify_path,
    densify_path,
    goal_alternatives,
    plan,
    sample_goal,
)
from toolkit import (
    JOINT_NAMES,
    CoupledSystem,
    ProjectionError,
    StateError,
    UnknownNameError,
    export_urdf,
)
from toolkit.robot_ik import branch_flags
from toolkit.scene import Pose


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_plans_are_certified_at_every_waypoint(scene, request, tmp_path, pinocchio_check):
    system = request.getfixturevalue(scene)
    urdf = export_urdf(system.scene, tmp_path / "system.urdf")
    start = system.rest_state()
    solved = 0
    for k in range(4):
        goal = sample_goal(system, np.random.default_rng(2000 + k))
        r = plan(system, start, goal, seed=k, time_limit_s=5.0)
        if not r.success:
            assert r.reason and len(r.path) == 0
            continue
        solved += 1
        path = r.path
        np.testing.assert_array_equal(path[0], start)
        np.testing.assert_allclose(path[-1][6:], goal[6:], atol=1e-9)  # the goal's arm pose
        assert np.abs(np.diff(path, axis=0)).max() <= system.scene.tolerances.max_step_rad + 1e-12
        p, rot, lim = pinocchio_check(urdf, JOINT_NAMES, path)
        assert p <= 1e-3 and rot <= 1e-2 and lim <= 1e-9
        assert r.max_contact_pos_error_m <= 1e-3
        for x in path:  # every waypoint passes every validity test
            assert system.validity.is_valid(x).valid
    assert solved >= 3


def test_same_seed_same_plan(supine):
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(7))
    searched = CRRTConnectOptions(try_direct=False)  # sampled, so the seed matters
    a, b, c = (plan(supine, start, goal, seed=s, options=searched) for s in (3, 3, 4))
    assert a.success and b.success and c.success, (a.reason, b.reason, c.reason)
    np.testing.assert_array_equal(a.path, b.path)
    assert not np.array_equal(a.path, c.path)  # another seed, another plan


def test_sample_goal_is_valid_clear_and_reproducible(seated):
    g1 = sample_goal(seated, np.random.default_rng(11))
    g2 = sample_goal(seated, np.random.default_rng(11))
    np.testing.assert_array_equal(g1, g2)
    assert seated.validity.is_valid(g1).valid
    assert seated.model.human_clearance(g1) >= seated.scene.tolerances.goal_clearance_m


def test_goal_branch_follows_the_start(supine):
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(5))
    np.testing.assert_array_equal(branch_flags(goal[:6]), branch_flags(start[:6]))
    alts = goal_alternatives(supine, start, goal)
    np.testing.assert_array_equal(alts[0], goal)
    for x in alts:
        np.testing.assert_array_equal(x[6:], goal[6:])
        assert supine.validity.is_valid(x).valid


def test_state_goal_mode_reaches_the_goal_exactly(supine):
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(2001))
    r = plan(supine, start, goal, seed=0, goal_mode="state")
    assert r.success, r.reason
    np.testing.assert_array_equal(r.path[-1], goal)
    turned = goal.copy()  # the same robot pose, the last wrist joint a whole turn on
    turned[5] -= np.copysign(2.0 * np.pi, goal[5])
    # arm mode ends a whole turn from this goal; state mode never substitutes that end
    arm = plan(supine, start, turned, seed=0)
    assert arm.success and np.abs(arm.path[-1] - turned).max() == pytest.approx(2.0 * np.pi)
    state = plan(supine, start, turned, seed=0, goal_mode="state", time_limit_s=0.2)
    assert not state.success or np.array_equal(state.path[-1], turned)


def test_chart_step_bound_holds_with_coarse_options(supine):
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(2002))
    coarse = CRRTConnectOptions(extend_step_rad=1.5, try_direct=False)
    r = plan(supine, start, goal, seed=1, options=coarse)
    assert r.success, r.reason
    assert r.stats["iterations"] >= 1 and len(r.path) > 10
    assert np.abs(np.diff(r.path, axis=0)).max() <= 0.05 + 1e-12


def test_certification_rejects_jumps_and_invalid_waypoints(supine):
    start = supine.rest_state()
    far = start.copy()
    far[0] += 0.2
    cert = certify_path(supine, np.array([start, far]))
    assert not cert.ok and "waypoint 1" in cert.reason  # off the manifold
    goal = sample_goal(supine, np.random.default_rng(2003))
    cert = certify_path(supine, np.array([start, goal]))
    assert not cert.ok and "step" in cert.reason


def test_densify_inserts_projected_waypoints(supine):
    start = supine.rest_state()
    end = start.copy()
    end[6:] += np.radians([5.0, 5.0, 0.0, 5.0])
    end = supine.projector("analytic").project(end).x
    dense = densify_path(np.array([start, end]), supine.projector("analytic"), 0.05)
    assert dense is not None and len(dense) > 2
    assert np.abs(np.diff(dense, axis=0)).max() <= 0.05
    for x in dense:
        assert supine.constraint.error(x).pos_m < 1e-9


@pytest.mark.parametrize(
    ("bad", "error"),
    [
        (np.zeros(9), StateError),
        (np.full(10, np.nan), StateError),
    ],
)
def test_bad_states_raise_typed_errors(supine, bad, error):
    with pytest.raises(error):
        plan(supine, bad, supine.rest_state())


def test_out_of_limit_and_unprojectable_states(supine):
    start = supine.rest_state()
    out = start.copy()
    out[6] = np.radians(200.0)  # shoulder flexion beyond its range of motion
    with pytest.raises(StateError, match="human_shoulder_flexion"):
        plan(supine, start, out)


def test_off_manifold_start_is_projected_when_asked(supine):
    start = supine.rest_state()
    nudged = start.copy()
    nudged[:6] += 0.01  # off the manifold by about a centimetre
    assert supine.validity.is_valid(nudged).reason == "contact_residual"
    goal = sample_goal(supine, np.random.default_rng(2005))
    r = plan(supine, nudged, goal, seed=0, project_start=True)
    assert r.success
    assert supine.constraint.error(r.path[0]).pos_m < 1e-9
    assert r.stats["start_change_rad"] == pytest.approx(np.abs(r.path[0] - nudged).max())


def test_unprojectable_start_raises_projection_error(supine):
    far = dataclasses.replace(
        supine.scene,
        robot=dataclasses.replace(supine.scene.robot, base=Pose((3.0, 3.0, 0.5), (0.0, 0.0, 0.0))),
        obstacles=tuple(o for o in supine.scene.obstacles if o.kind != "mount"),
    )
    system = CoupledSystem(far)
    x = np.concatenate([np.zeros(6), far.human.rest_rad])
    with pytest.raises(ProjectionError, match="unreachable"):
        plan(system, x, x, project_start=True)


def test_unknown_names(supine):
    start = supine.rest_state()
    with pytest.raises(UnknownNameError):
        plan(supine, start, start, planner="nope")
    with pytest.raises(UnknownNameError):
        plan(supine, start, start, projector="nope")
    with pytest.raises(UnknownNameError):
        plan(supine, start, start, space="nope")


class RejectEverything:
    """A learned checker that rates every state invalid: no search with it can succeed."""

    threshold = 0.5

    def probability(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(len(np.atleast_2d(x)))


def test_infeasible_query_fails_within_the_time_limit(supine):
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(2004))
    t0 = time.perf_counter()
    r = plan(
        supine,
        start,
        goal,
        seed=0,
        time_limit_s=0.05,
        checker=RejectEverything(),
        # the lattice would answer "unreachable" at once (nothing is valid): the random trees
        # alone search until the limit
        options=CRRTConnectOptions(checker_mode="learned", lattice_exhaustion_answers=False),
    )
    elapsed = time.perf_counter() - t0
    assert not r.success and "time limit" in r.reason and r.path.shape == (0, 10)
    assert r.stats["iterations"] > 1  # it searched until the limit ...
    assert 0.05 <= r.planning_time_s <= elapsed < 1.0  # ... and stopped there


def test_a_scene_file_other_than_the_built_ins_plans_as_well():
    path = Path(__file__).parent / "data" / "seated_custom.toml"
    system = CoupledSystem(path)
    human = system.scene.human
    assert human.reduced_range_group == "B" and human.upper_arm_length_m == 0.26
    assert system.model.x_lower[7] == pytest.approx(np.radians(-30.0 + 32.8))
    start = system.rest_state()
    solved = 0
    for k in range(4):
        goal = sample_goal(system, np.random.default_rng(3000 + k))
        r = plan(system, start, goal, seed=k, time_limit_s=5.0)
        if r.success:
            solved += 1
            assert certify_path(system, r.path).ok
            assert np.all(r.path[:, 6:] >= system.model.x_lower[6:])  # the reduced range holds
            assert np.all(r.path[:, 6:] <= system.model.x_upper[6:])
    assert solved >= 3
