"""Chart edges checked in batches give the plans of waypoint-by-waypoint checks."""

from __future__ import annotations

import dataclasses
import types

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


def test_batched_edges_leave_certification_nothing_to_check_again(supine, monkeypatch):
    """The valid waypoints a batch finds are remembered for the query: the path's certification
    runs the one-state test only on the few states no batch saw (start, goal, densified ones),
    where waypoint-by-waypoint planning ran it on every waypoint."""
    from toolkit.validity import ValidityChecker

    calls = {"n": 0}
    one_state = ValidityChecker.is_valid

    def counting(self, x):
        calls["n"] += 1
        return one_state(self, x)

    monkeypatch.setattr(ValidityChecker, "is_valid", counting)
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(100), reference=start)
    counts = {}
    for check in ("single", "batched"):
        calls["n"] = 0
        r = plan(supine, start, goal, seed=0, options=CRRTConnectOptions(edge_check=check))
        assert r.success and len(r.path) >= 20
        counts[check] = calls["n"]
    assert counts["single"] >= len(r.path) and counts["batched"] <= 10


def test_remembered_states_are_answered_without_the_test(supine):
    memo = MemoizedValidity(supine.validity)
    x = supine.rest_state()
    memo.remember(x, 1e-13, 2e-13)
    # the test is not consulted for a remembered state (a stand-in without one)
    memo.checker = types.SimpleNamespace(model=supine.model)
    v = memo.is_valid(x.copy())
    assert v.valid and v.reason == "ok" and (v.contact_pos_m, v.contact_rot_rad) == (1e-13, 2e-13)
    assert memo.hits == 1
