"""The planner registry: every argument of `plan` and `m4c plan` acts or raises a typed error."""

from __future__ import annotations

import dataclasses
import json
import multiprocessing

import numpy as np
import pytest

import learn.checker
from eval.cli import EXIT_USAGE, main
from planners import (
    PLANNERS,
    CRRTConnectOptions,
    MPPIOptions,
    OMPLOptions,
    PlannerSpec,
    SearchResult,
    plan,
    planner_names,
    sample_goal,
)
from planners.checker_mode import checker_mode
from toolkit import ArgumentError, CoupledSystem, UnknownNameError


class ConstantChecker:
    """A learned checker stand-in: the same probability for every state, and a call count.

    The count is in shared memory, so calls made in OMPL's forked worker process count too.
    """

    def __init__(self, probability: float, *args: object, **kwargs: object) -> None:
        self.p = probability
        self.threshold = 0.5
        self._states = multiprocessing.get_context("fork").Value("q", 0, lock=False)

    @property
    def states(self) -> int:
        return int(self._states.value)

    def probability(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        self._states.value += len(x)
        return np.full(len(x), self.p)


def near_goal(system: CoupledSystem) -> np.ndarray:
    """The rest pose with the shoulder moved 10 degrees (flexion, abduction), robot following."""
    start = system.rest_state()
    q_H = start[6:] + np.radians([10.0, 10.0, 0.0, 0.0])
    T = system.model.transform_grasp_human_to_world(np.concatenate([start[:6], q_H]))
    return np.concatenate([system.ik.same_branch(T.homogeneous, start[:6]), q_H])


MISAPPLIED = [
    # (plan's keyword arguments, the error, the argument it names)
    ({"planner": "mppi", "checker": ConstantChecker(1.0)}, ArgumentError, "checker"),
    ({"planner": "crrtc", "options": MPPIOptions()}, ArgumentError, "options"),
    ({"planner": "mppi", "options": CRRTConnectOptions()}, ArgumentError, "options"),
    ({"planner": "RRTConnect", "options": CRRTConnectOptions()}, ArgumentError, "options"),
    ({"planner": "crrtc", "options": OMPLOptions()}, ArgumentError, "options"),
    ({"planner": "mppi", "space": "chart"}, UnknownNameError, "space for mppi"),
    ({"planner": "crrtc", "space": "atlas"}, UnknownNameError, "space for crrtc"),
    ({"planner": "RRTConnect", "space": "joint"}, UnknownNameError, "space for RRTConnect"),
    ({"options": CRRTConnectOptions(checker_mode="filter")}, ArgumentError, "checker"),
    (
        {"planner": "PRM", "options": OMPLOptions(checker_mode="learned")},
        ArgumentError,
        "checker",
    ),
    ({"checker": ConstantChecker(1.0)}, ArgumentError, "checker"),  # checker mode off
    ({"planner": "RRT", "checker": ConstantChecker(1.0)}, ArgumentError, "checker"),
    ({"planner": "nope"}, UnknownNameError, "planner"),
    ({"projector": "nope"}, UnknownNameError, "projector for crrtc"),
    ({"goal_mode": "nope"}, UnknownNameError, "goal mode"),
    ({"time_limit_s": 0.0}, ArgumentError, "time_limit_s"),
]


@pytest.mark.parametrize(("kwargs", "error", "argument"), MISAPPLIED)
def test_a_misapplied_argument_raises_a_typed_error_naming_it(supine, kwargs, error, argument):
    x = supine.rest_state()
    with pytest.raises(error) as e:
        plan(supine, x, x, **kwargs)
    assert (e.value.argument if error is ArgumentError else e.value.kind) == argument


def test_an_ompl_planner_refuses_the_bias_mode():
    with pytest.raises(UnknownNameError):
        OMPLOptions(checker_mode="bias")
    with pytest.raises(UnknownNameError):
        PLANNERS["RRTConnect"].options("bias")


def test_the_space_is_the_steering(supine, monkeypatch):
    """``joint`` steering projects every waypoint with the query's projector; ``chart`` steering
    solves the robot in closed form and never calls it."""
    calls = {"n": 0}
    make = type(supine).projector

    def counting(system: CoupledSystem, name: str):
        p = make(system, name)
        if name == "dls":
            inner = p.project

            def project(x: np.ndarray):
                calls["n"] += 1
                return inner(x)

            p.project = project  # type: ignore[method-assign]
        return p

    monkeypatch.setattr(type(supine), "projector", counting)
    start, goal = supine.rest_state(), near_goal(supine)
    joint = plan(supine, start, goal, space="joint", projector="dls", time_limit_s=2.0)
    assert joint.success and joint.space == "joint"
    assert calls["n"] > 0 and calls["n"] == joint.projection_calls
    calls["n"] = 0
    chart = plan(supine, start, goal, space="chart", projector="dls", time_limit_s=2.0)
    assert chart.success and chart.space == "chart" and calls["n"] == 0
    assert "steer" not in {f.name for f in dataclasses.fields(CRRTConnectOptions)}


def test_plan_hands_the_planner_what_it_was_given(supine, monkeypatch):
    seen = []

    def search(query):
        seen.append(query)
        return SearchResult(False, np.empty((0, 10)), "recorded", (), 0, 0, 0)

    spec = PlannerSpec("recorder", CRRTConnectOptions, ("chart", "joint"), search)
    monkeypatch.setitem(PLANNERS, "recorder", spec)
    start, goal = supine.rest_state(), near_goal(supine)
    options = CRRTConnectOptions(try_direct=False)
    for goal_mode in ("arm", "state"):
        r = plan(supine, start, goal, planner="recorder", space="joint", goal_mode=goal_mode)
        assert r.reason == "recorded" and r.space == "joint"
    plan(supine, start, goal, planner="recorder", options=options)
    arm, state, default = seen
    assert arm.allow_wrap and not state.allow_wrap
    assert arm.space == "joint" and default.space == "chart"
    assert arm.options == CRRTConnectOptions() and default.options is options
    assert arm.time_limit_s == spec.default_time_limit_s


@pytest.mark.parametrize(
    ("name", "p", "valid", "admitted", "consulted"),
    [
        ("off", None, True, True, False),
        ("off", None, False, False, False),
        ("filter", 1.0, False, False, False),  # the analytical test first
        ("filter", 0.0, True, False, True),  # then the checker may reject
        ("filter", 1.0, True, True, True),
        ("learned", 1.0, False, True, True),  # the checker replaces the analytical test
        ("learned", 0.0, True, False, True),
    ],
)
def test_checker_modes_judge_states_as_documented(name, p, valid, admitted, consulted):
    checker = None if p is None else ConstantChecker(p)
    assert checker_mode(name, checker).admits(np.zeros(10), lambda _: valid) is admitted
    assert (checker is not None and checker.states == 1) is consulted


@pytest.mark.parametrize("mode", ["filter", "learned"])
def test_ompl_planners_consult_the_checker(supine, mode):
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(1000))
    options = OMPLOptions(checker_mode=mode)
    kw = {"planner": "RRTConnect", "space": "atlas", "options": options, "time_limit_s": 2.0}
    accept = ConstantChecker(1.0)
    r = plan(supine, start, goal, checker=accept, **kw)
    assert r.success, r.reason
    assert accept.states > 0 and r.stats["checker_accepted"] == accept.states
    reject = ConstantChecker(0.0)
    r = plan(supine, start, goal, checker=reject, **kw)
    assert not r.success and reject.states > 0 and r.stats["checker_rejected"] == reject.states


def _cli(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_m4c_plan_hands_the_checker_to_an_ompl_planner(capsys, monkeypatch):
    made: list[ConstantChecker] = []

    def fake(*args: object, **kwargs: object) -> ConstantChecker:
        made.append(ConstantChecker(1.0))
        return made[-1]

    monkeypatch.setattr(learn.checker, "LearnedChecker", fake)
    argv = ["plan", "--scene", "supine", "--planner", "RRTConnect", "--checker", "C.pt", "--json"]
    code, out, _ = _cli(capsys, argv)
    assert code == 0 and json.loads(out)["stats"]["checker_accepted"] == made[0].states > 0


@pytest.mark.parametrize(
    "extra",
    [
        "--planner mppi --checker C.pt",
        "--planner RRTConnect --checker C.pt --checker-mode bias",
        "--checker C.pt --checker-mode off",
        "--checker-mode filter",
        "--threshold recall",
        "--goal-seed 3 --goal 0,0,0,0,0,0,0,0,0,0",
        "--planner nope",
        "--space nowhere",
        "--planner mppi --space chart",
        "--goal-mode nope",
        "--time-limit 0",
    ],
)
def test_m4c_plan_refuses_what_would_not_act(capsys, monkeypatch, extra):
    monkeypatch.setattr(learn.checker, "LearnedChecker", lambda *a, **k: ConstantChecker(1.0))
    code, out, err = _cli(capsys, ["plan", "--scene", "supine", *extra.split()])
    assert code == EXIT_USAGE
    assert out == "" and len(err.strip().splitlines()) == 1 and err.startswith("m4c: error:")


def test_m4c_plan_help_lists_the_registry(capsys):
    with pytest.raises(SystemExit) as e:
        main(["plan", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in planner_names():
        assert name in text
    for spec in PLANNERS.values():
        assert all(s in text for s in spec.spaces + spec.projectors + spec.checker_modes)
