"""The original Manip4Care's goal filter, on our model (the MPPI row's paper configuration)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from planners import sample_goal
from planners.goals import ORIGINAL_MAX_TURN_RAD, ORIGINAL_ROBOT_CLEARANCE_M, original_goal_filter
from toolkit.model import ROBOT_LINKS


def _robot_clearance(system, x) -> float:
    """Plain Pinocchio's distances over every robot-to-body/furniture pair of the model."""
    m = system.model
    kinds = {o.name for o in system.scene.obstacles if o.kind in ("body", "furniture")}
    data = pin.GeometryData(m.geom_model)
    pin.computeDistances(m.model, m.model.createData(), m.geom_model, data, m.q_from_x(x))
    best = math.inf
    for k, cp in enumerate(m.geom_model.collisionPairs):
        a, b = (m.owners[g] for g in (cp.first, cp.second))
        if (a in ROBOT_LINKS and b in kinds) or (b in ROBOT_LINKS and a in kinds):
            best = min(best, data.distanceResults[k].min_distance)
    return best


def test_a_goal_at_the_start_turns_nothing(supine) -> None:
    x = supine.rest_state()
    v = original_goal_filter(supine, x, x)
    assert v.max_turn_rad == 0.0
    # coal's GJK on primitives depends on its earlier calls by micrometres
    assert v.robot_clearance_m == pytest.approx(_robot_clearance(supine, x), abs=1e-5)
    assert v.admitted == (v.robot_clearance_m >= ORIGINAL_ROBOT_CLEARANCE_M)


def test_verdicts_follow_their_measures_and_the_filter_discriminates(seated) -> None:
    start = seated.rest_state()
    verdicts = []
    for seed in range(6):
        goal = sample_goal(seated, np.random.default_rng(seed))
        v = original_goal_filter(seated, start, goal)
        if math.isnan(v.max_turn_rad):
            assert not v.admitted and "IK chain" in v.reason
            continue
        ok = v.max_turn_rad <= ORIGINAL_MAX_TURN_RAD and v.robot_clearance_m >= 0.05
        assert v.admitted == ok and (v.reason == "") == ok
        verdicts.append(v.admitted)
    assert True in verdicts and False in verdicts
