"""``m4c plan`` as a new user meets it: combinations that cannot work are refused with a hint, the
time limit holds, messages say what is wrong in plain words, and the output says where the path
went and what the learned checker did."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eval.cli import EXIT_UNSOLVED, EXIT_USAGE, main
from planners.crrtc import CRRTConnect
from planners.goals import sample_goal
from planners.plan import goal_alternatives
from toolkit import ArgumentError

# robot joints that do not hold the arm; solved again for the arm, the robot's shoulder and elbow
# bend the other way than at rest
OFF_MANIFOLD_GOAL = "1,0,0,0,0,0,0.3,0.2,0.1,1.0"


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _usage_error(code: int, out: str, err: str) -> str:
    assert code == EXIT_USAGE and out == "", (code, out, err)
    assert len(err.strip().splitlines()) == 1 and err.startswith("m4c: error:"), err
    return err


def test_joint_space_with_the_analytic_projector_is_refused_with_a_hint(capsys, supine):
    err = _usage_error(*_run(capsys, ["plan", "--space", "joint", "--time-limit", "1"]))
    assert "projector" in err and "'dls'" in err and "'chart'" in err
    with pytest.raises(ArgumentError, match="dls"):
        CRRTConnect(supine, supine.projector("analytic"), steer="joint")
    # and the combination it points to plans
    code, out, _ = _run(capsys, ["plan", "--space", "joint", "--projector", "dls", "--json"])
    assert code == 0 and json.loads(out)["success"]


@pytest.mark.parametrize(("steer", "projector"), [("chart", "analytic"), ("joint", "dls")])
def test_the_search_stops_within_one_projection_of_its_time_limit(supine, steer, projector):
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(0), reference=start)
    goals = goal_alternatives(supine, start, goal)
    crrtc = CRRTConnect(supine, supine.projector(projector), steer=steer)
    # the limit has passed before the first projection: the direct connection (which alone
    # solves this query) must not run on
    r = crrtc.solve(start, goals, np.random.default_rng(0), time_limit_s=1e-9)
    assert not r.success and "time limit" in r.reason
    assert r.projection_calls <= 1
    assert crrtc.solve(start, goals, np.random.default_rng(0), time_limit_s=10.0).success


def test_a_goal_in_another_robot_posture_is_explained_without_jargon(capsys):
    code, out, err = _run(capsys, ["plan", "--goal-mode", "state", "--goal", OFF_MANIFOLD_GOAL])
    assert code == EXIT_USAGE and "--project-goal" not in out and "project_goal" in err
    argv = ["plan", "--goal-mode", "state", "--goal", OFF_MANIFOLD_GOAL, "--project-goal"]
    code, out, _ = _run(capsys, argv)
    assert code == EXIT_UNSOLVED
    assert "inverse-kinematics" not in out and "branch" not in out and "[]" not in out
    assert "did not hold the arm" in out and "shoulder and elbow are bent the other way" in out
    assert "goal mode 'arm'" in out
    code, out, _ = _run(capsys, [*argv, "--json"])
    assert code == EXIT_UNSOLVED and "singular posture" in json.loads(out)["reason"]


def test_plan_output_says_where_the_path_went(capsys, tmp_path):
    code, out, _ = _run(capsys, ["plan"])
    assert code == 0
    assert "--json prints it" in out and "-o FILE.json" in out and "--view FILE.html" in out
    assert "learned checker: none" in out
    path = tmp_path / "plan.json"
    code, out, _ = _run(capsys, ["plan", "-o", str(path)])
    assert code == 0 and f"written to {path}" in out and "-o FILE.json" not in out
    saved = json.loads(path.read_text())
    assert saved["outputs"] == {"json": str(path), "view": None} and saved["checker"] is None
    assert len(saved["path"]) == saved["waypoints"] > 1


def test_plan_view_writes_the_animation_only_for_a_path(capsys, tmp_path):
    html = tmp_path / "plan.html"
    code, out, _ = _run(capsys, ["plan", "--view", str(html), "--json"])
    assert code == 0 and json.loads(out)["outputs"]["view"] == str(html)
    assert html.read_text().lstrip().lower().startswith("<!doctype html")
    html.unlink()
    argv = ["plan", "--goal-mode", "state", "--goal", OFF_MANIFOLD_GOAL, "--project-goal"]
    code, out, _ = _run(capsys, [*argv, "--view", str(html)])
    assert code == EXIT_UNSOLVED and "no animation written" in out and not html.exists()


def test_plan_reports_the_checker_its_threshold_and_what_it_rejected(capsys, small_checkpoint):
    argv = ["plan", "--scene", "seated", "--checker", str(small_checkpoint), "--threshold", "0"]
    _, out, _ = _run(capsys, [*argv, "--json", "--time-limit", "3"])
    checker = json.loads(out)["checker"]
    assert checker["checkpoint"] == str(small_checkpoint) and checker["mode"] == "filter"
    assert checker["threshold"] == 0.0 and checker["threshold_value"] == 0.0
    assert checker["checker_rejected"] == 0  # probability >= 0 accepts everything
    assert checker["checker_accepted"] + checker["checker_rejected"] == checker["offered"]
    _, out, _ = _run(capsys, [*argv, "--time-limit", "3"])
    assert f"learned checker {small_checkpoint}: mode filter, threshold 0.0" in out
    assert "rejected by it" in out


@pytest.mark.parametrize("value", ["2", "-0.1", "nan", "best"])
def test_a_bad_threshold_is_refused_before_anything_is_loaded(capsys, tmp_path, value):
    absent = tmp_path / "absent.pt"  # the threshold is checked first
    err = _usage_error(*_run(capsys, ["plan", "--checker", str(absent), "--threshold", value]))
    assert "--threshold" in err and str(absent) not in err


@pytest.mark.parametrize("value", ["1.5", "-1", "0", "1", "nan"])
def test_recall_target_must_lie_strictly_between_0_and_1(capsys, tmp_path, value):
    absent = tmp_path / "absent.npz"  # the option is checked before the data is read
    argv = ["train", "--data", str(absent), "-o", str(tmp_path / "c.pt")]
    err = _usage_error(*_run(capsys, [*argv, "--recall-target", value]))
    assert "--recall-target" in err and str(absent) not in err
