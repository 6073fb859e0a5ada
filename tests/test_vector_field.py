"""The vector-field follower: local goal, descent direction, speed cap."""

from __future__ import annotations

import numpy as np

from planners.mppi import MPPIPlanner
from planners.vector_field import VectorFieldFollower, VectorFieldOptions


def follower_for(system, **options) -> tuple[MPPIPlanner, VectorFieldFollower]:
    planner = MPPIPlanner(system)
    follower = VectorFieldFollower(
        planner.distances,
        planner.dynamics.follow,
        VectorFieldOptions(**options),
        planner.cost_pairs,
    )
    return planner, follower


def test_follower_heads_for_the_furthest_reachable_waypoint(supine):
    x = supine.rest_state()
    _, follower = follower_for(supine)
    direction = np.array([0.02, -0.01, 0.015, 0.0, 0.01, -0.02])
    trajectory = np.array([x + np.concatenate([k * direction, np.zeros(4)]) for k in range(6)])
    follower.set_trajectory(trajectory)
    step = follower.command(x)
    assert step.goal_index > 0
    goal = follower.trajectory[step.goal_index, :6]
    cosine = step.dq_R @ (goal - x[:6]) / np.linalg.norm(step.dq_R) / np.linalg.norm(goal - x[:6])
    assert cosine > 0.9  # mostly attraction; the repulsion only bends it
    assert np.linalg.norm(step.dq_R) <= follower.options.max_speed_rad


def test_follower_caps_its_speed_and_stays_without_a_reachable_waypoint(supine):
    x = supine.rest_state()
    _, follower = follower_for(supine, max_speed_rad=0.01, lookahead_margin_m=0.05)
    far = x.copy()
    far[:6] += 0.8  # every control point moves by far more than the clearance ball
    follower.set_trajectory(np.array([far, far]))
    step = follower.command(x)
    assert step.goal_index == -1  # nothing within reach: only the repulsion acts
    follower.set_trajectory(np.array([x, x + np.concatenate([np.full(6, 0.05), np.zeros(4)])]))
    step = follower.command(x)
    assert step.goal_index >= 0 and np.linalg.norm(step.dq_R) <= 0.01 + 1e-12
