"""The soak (`eval.soak`): 20 plans judged by the independent check, and the check itself against
paths broken on purpose; same seed, same plan in two processes."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eval.soak import IndependentCheck, main
from planners import plan, sample_goal
from toolkit import CoupledSystem
from toolkit.scene import builtin_scene_path

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def supine_check() -> IndependentCheck:
    return IndependentCheck("supine")


@pytest.fixture(scope="module")
def supine_path(supine: CoupledSystem) -> np.ndarray:
    """A path the default planner returns on the supine scene (goal seed 5000, seed 0)."""
    goal = sample_goal(supine, np.random.default_rng(5000))
    result = plan(supine, supine.rest_state(), goal, seed=0)
    assert result.success and len(result.path) > 10
    return result.path


def _reasons(check: IndependentCheck, path: np.ndarray) -> dict[str, str]:
    return {f.reason: f.detail for f in check.check(path).findings}


def test_soak_of_20_plans_finds_no_failure(tmp_path: Path, capsys) -> None:
    out = tmp_path / "soak.json"
    assert main(["--plans", "20", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads(out.read_text())
    assert summary["plans"] == 20 and summary["failed"] == 0 and summary["failures"] == []
    assert summary["solved"] >= 15 and summary["waypoints_checked"] > 20 * summary["solved"]
    assert summary["solved"] + sum(summary["unsolved_by_reason"].values()) == 20
    assert list(summary["peak_rss_mb"]) == ["20"] and summary["peak_rss_mb"]["20"] > 50
    assert "20 plans" in capsys.readouterr().out


def test_soak_checks_its_output_path_before_the_work(tmp_path: Path, capsys) -> None:
    assert main(["--plans", "1000", "--out", str(tmp_path / "missing" / "s.json")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_pairs_are_its_own(supine_check: IndependentCheck) -> None:
    """Every pair but parent and child links; obstacles against every moving link; the pairs
    the UR5's SRDF disables without their being adjacent are among them."""
    pairs = {frozenset(p) for p in supine_check.pairs}
    for a, b in [("forearm_link", "wrist_2_link"), ("forearm_link", "wrist_3_link")]:
        assert frozenset((a, b)) in pairs
    assert frozenset(("wrist_1_link", "wrist_3_link")) in pairs
    for a, b in [("forearm_link", "wrist_1_link"), ("upper_arm_link", "forearm_link")]:
        assert frozenset((a, b)) not in pairs  # parent and child
    assert frozenset(("human_upper_arm", "human_forearm")) not in pairs
    moving = {"shoulder_link", "wrist_3_link", "robot_gripper", "human_upper_arm"}
    for obstacle in ("obstacle_bed", "obstacle_pedestal", "obstacle_torso", "obstacle_head"):
        assert all(frozenset((obstacle, link)) in pairs for link in moving)
        assert frozenset((obstacle, "base_link")) not in pairs  # both fixed to the world


def test_returned_path_passes(supine_check: IndependentCheck, supine_path: np.ndarray) -> None:
    v = supine_check.check(supine_path)
    assert v.ok and v.findings == () and v.waypoints == len(supine_path)
    assert v.max_contact_pos_m < 1e-9 and v.max_step_rad <= 0.05 + 1e-9


def test_flags_a_waypoint_pushed_into_the_bed(
    supine: CoupledSystem, supine_check: IndependentCheck, supine_path: np.ndarray
) -> None:
    """The arm extended 60 deg into the bed, the robot holding it: only the bed is wrong there."""
    x = supine.rest_state()
    x[6:] = np.radians([-60.0, 20.0, 0.0, 60.0])
    proj = supine.projector("analytic").project(x)
    assert proj.success
    assert supine_check.clearance(proj.x)[0] <= 0.0
    assert _reasons(supine_check, proj.x[None]).keys() == {"obstacle_collision"}
    broken = supine_path.copy()
    broken[len(broken) // 2] = proj.x
    found = _reasons(supine_check, broken)
    assert "obstacle_bed" in found["obstacle_collision"]
    assert "human_" in found["obstacle_collision"]
    assert "step" in found and "contact" not in found


def test_flags_a_robot_self_collision_with_the_wrist_folded(
    supine: CoupledSystem, supine_check: IndependentCheck
) -> None:
    """On-manifold states with wrist_1 folded back (rest seed, wrist_1 - 1.5 pi) that the project's
    own validity test finds colliding forearm against wrist: the check flags them, and nothing
    else."""
    m, projector = supine.model, supine.projector("analytic")
    rng = np.random.default_rng(0)
    folded = []
    for _ in range(400):
        x = supine.rest_state()
        x[3] -= 1.5 * math.pi
        x[6:] = rng.uniform(m.x_lower[6:], m.x_upper[6:])
        r = projector.project(x)
        v = supine.validity.is_valid(r.x) if r.success else None
        if (
            v is not None
            and v.reason == "collision"
            and re.fullmatch(r"forearm_link--wrist_\d_link", v.detail)
        ):
            folded.append(r.x)
        if len(folded) == 2:
            break
    assert len(folded) == 2
    for x in folded:
        assert x[3] < -math.pi  # folded back
        found = _reasons(supine_check, x[None])
        assert found.keys() == {"robot_self_collision"}
        assert "forearm_link--wrist_" in found["robot_self_collision"]


def test_flags_contact_limits_and_steps(
    supine: CoupledSystem, supine_check: IndependentCheck, supine_path: np.ndarray
) -> None:
    k = len(supine_path) // 2
    off = supine_path.copy()
    off[k, 7] += 0.01  # the arm moves, the robot does not follow
    assert _reasons(supine_check, off).keys() == {"contact"}
    beyond = supine_path.copy()
    beyond[k, 9] = supine.model.x_lower[9] - 1e-6  # elbow past its range of motion
    found = _reasons(supine_check, beyond)
    assert "human_elbow_flexion" in found["joint_limits"]
    sparse = supine_path[::3]
    assert _reasons(supine_check, sparse).keys() == {"step"}
    for bad in (supine_path[:, :9], np.full((3, 10), np.nan)):
        assert _reasons(supine_check, bad).keys() == {"bad_path"}


@pytest.mark.parametrize("factor, collides", [(1.5, True), (0.5, False)])
def test_margin_read_from_the_scene_file(
    supine: CoupledSystem, tmp_path: Path, factor: float, collides: bool
) -> None:
    """A margin above the rest pose's clearance (the gripper 5 mm from the forearm) flags it."""
    gap_m = IndependentCheck("supine").clearance(supine.rest_state())[0]
    text = builtin_scene_path("supine").read_text(encoding="utf-8")
    margin = f"collision_margin_m = {factor * gap_m!r}"
    text, n = re.subn(r"^collision_margin_m = \S+", margin, text, flags=re.MULTILINE)
    assert n == 1
    scene = tmp_path / "supine.toml"
    scene.write_text(text, encoding="utf-8")
    check = IndependentCheck(scene)
    assert check.tolerances["collision_margin_m"] == factor * gap_m
    found = _reasons(check, supine.rest_state()[None])
    assert ("robot_arm_collision" in found) == collides


def test_same_seed_same_plan_across_processes() -> None:
    """`m4c plan --scene S --seed N --json` twice per scene, in separate processes (four at once,
    each with its own hash seed): the paths are equal bit for bit."""
    env = {**os.environ, "PYTHONHASHSEED": "random"}
    queries = [("supine", 3), ("seated", 8)]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "eval.cli", "plan", "--scene", s, "--seed", str(n), "--json"],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for s, n in queries
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=180) for p in procs]
    paths = []
    for p, (stdout, stderr) in zip(procs, outs, strict=True):
        assert p.returncode == 0, stderr
        out = json.loads(stdout)
        assert out["success"]
        paths.append(np.array(out["path"], dtype=float))
    for i, (scene, seed) in enumerate(queries):
        first, second = paths[2 * i], paths[2 * i + 1]
        assert len(first) > 1, (scene, seed)
        assert first.tobytes() == second.tobytes(), (scene, seed)
