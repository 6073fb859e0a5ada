"""Chart edges checked in batches give the plans of waypoint-by-waypoint checks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planners import CRRTConnectOptions, plan, sample_goal
from planners.crrtc import CRRTConnect
from toolkit import ArgumentError, UnknownNameError
from toolkit.validity import MemoizedValidity


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_batched_edge_checks_give_the_same_plans(scene, request):
    system = request.getfixturevalue(scene)
    start = system.rest_state()
    compared = 0
    for seed in range(6):
        goal = sample_goal(system, np.random.default_rng(100 + seed), reference=start)
        out = {}
        for check in ("single", "batched"):
            opts = CRRTConnectOptions(edge_check=check)
            out[check] = plan(system, start, goal, seed=seed, options=opts, time_limit_s=5.0)
        one, batch = out["single"], out["batched"]
        assert one.success == batch.success
        if one.success:
            compared += 1
            np.testing.assert_array_equal(one.path, batch.path)
            assert (one.projection_calls, one.projection_successes) == (
                batch.projection_calls,
                batch.projection_successes,
            )
            assert one.max_contact_pos_error_m == batch.max_contact_pos_error_m
    assert compared >= 4


def test_edge_check_is_validated(supine):
    with pytest.raises(UnknownNameError, match="edge check"):
        CRRTConnectOptions(edge_check="batch")
    opts = dataclasses.replace(CRRTConnectOptions(), edge_check="batched")
    projector = supine.projector("analytic")
    CRRTConnect(supine, projector, opts, validity=MemoizedValidity(supine.validity))
    other = MemoizedValidity(supine.validity)
    other.checker = object()  # not the system's test
    with pytest.raises(ArgumentError, match="validity"):
        CRRTConnect(supine, projector, opts, validity=other)
