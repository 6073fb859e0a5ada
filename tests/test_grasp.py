"""Grasp selection: yields against the goal sampler's and the projector's own rules, a search
reproducible for a seed, and a scene file that changes in its grasp keys only."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib

import numpy as np
import pytest

from eval.cli import EXIT_USAGE, main
from toolkit import ArgumentError, SceneError, load_scene, parse_scene
from toolkit.grasp import (
    GraspSearchConfig,
    arm_blocked,
    grasp_yield,
    sample_arm_states,
    scene_text_with_grasp,
    scene_with_grasp,
    search_grasp,
)
from toolkit.scene import GraspSpec, builtin_scene_path
from toolkit.system import CoupledSystem

TINY = GraspSearchConfig(
    rolls_deg=(0.0, 180.0),
    distances_m=(0.1, 0.13),
    samples=25,
    finalists=2,
    holdout_samples=25,
)


def test_yield_counts_what_the_goal_sampler_and_the_projector_accept(supine):
    """Independent references: the robot on the rest branch exactly as `planners.sample_goal`
    solves it, and the nearest branch exactly as the analytic projector projects (both through
    the full one-state test, without the shared arm-collision filter)."""
    scene = supine.scene
    q_H = sample_arm_states(scene, 300, np.random.default_rng(7))
    y = grasp_yield(scene, 0.13, 180.0, q_H)
    system = CoupledSystem(scene_with_grasp(scene, GraspSpec(0.13, math.pi)))
    rest = system.rest_state()
    projector = system.projector("analytic")
    same = nearest = 0
    for q in q_H:
        q_R = system.ik.same_branch(projector.transform_grasp_human_to_world(q), rest[:6])
        same += q_R is not None and bool(system.validity.is_valid(np.concatenate([q_R, q])))
        r = projector.project(np.concatenate([rest[:6], q]))
        nearest += bool(r.success and system.validity.is_valid(r.x))
    assert 0 < same < len(q_H) and 0 < nearest < len(q_H)
    assert (y.valid_rest_branch, y.valid_nearest_branch) == (same, nearest)
    assert y.rest_valid and y.samples == len(q_H)


def test_arm_blocked_is_the_arm_touching_body_or_furniture(supine):
    m = supine.model
    q_H = sample_arm_states(supine.scene, 150, np.random.default_rng(3))
    blocked = arm_blocked(m, q_H)
    margin = supine.scene.tolerances.collision_margin_m
    rest = supine.rest_state()
    clearance = np.array([m.human_clearance(np.concatenate([rest[:6], q])) for q in q_H])
    assert blocked.any() and not blocked.all()
    np.testing.assert_array_equal(blocked, clearance < margin)


def test_search_is_reproducible_for_a_seed(supine):
    scene = supine.scene  # supine: the batched collision test built for the first test is reused
    a = search_grasp(scene, np.random.default_rng(11), TINY)
    b = search_grasp(scene, np.random.default_rng(11), TINY)
    c = search_grasp(scene, np.random.default_rng(12), TINY)
    assert a == b
    assert [y.valid_rest_branch for y in a.searched] != [y.valid_rest_branch for y in c.searched]
    assert len(a.searched) == 4 and len(a.finalists) == TINY.finalists
    assert len({y.roll_about_forearm_deg for y in a.finalists}) == TINY.finalists  # one per roll
    assert a.current.distance_from_elbow_m == scene.grasp.distance_from_elbow_m
    scores = [y.score(TINY.branch) for y in a.finalists]
    assert scores == sorted(scores, reverse=True)


@pytest.mark.parametrize(
    "field, value",
    [
        ("rolls_deg", (-190.0,)),
        ("distances_m", (0.3,)),  # beyond the 0.207 m forearm
        ("samples", 0),
        ("branch", "any"),
    ],
)
def test_bad_search_settings_name_the_field(supine, field, value):
    config = dataclasses.replace(TINY, **{field: value})
    with pytest.raises(ArgumentError, match=field):
        search_grasp(supine.scene, np.random.default_rng(0), config)


@pytest.mark.parametrize("name", ["supine", "seated"])
def test_scene_text_changes_the_grasp_keys_only(tmp_path, name):
    path = builtin_scene_path(name)
    text = path.read_text(encoding="utf-8")
    new = scene_text_with_grasp(text, 0.145, -165.0, "chosen by a test")
    changed = [(a, b) for a, b in zip(text.splitlines(), new.splitlines(), strict=True) if a != b]
    assert [b.split("=")[0].strip() for _, b in changed] == [
        "distance_from_elbow_m",
        "roll_about_forearm_deg",
    ]
    before, after = tomllib.loads(text), tomllib.loads(new)
    assert after.pop("grasp") == {"distance_from_elbow_m": 0.145, "roll_about_forearm_deg": -165.0}
    before.pop("grasp")
    assert after == before
    out = tmp_path / f"{name}.toml"
    out.write_text(new, encoding="utf-8")
    loaded = load_scene(out)
    grasp = GraspSpec(0.145, math.radians(-165.0))
    assert loaded == dataclasses.replace(load_scene(name), grasp=grasp, source=str(out))


def test_scene_text_edits_the_grasp_table_not_a_namesake():
    text = (
        'name = "x"\n[other]\nroll_about_forearm_deg = 5.0\n'
        "[grasp]\ndistance_from_elbow_m = 0.1\nroll_about_forearm_deg = 0.0 # old\n"
    )
    new = scene_text_with_grasp(text, 0.12, 90.0)
    assert tomllib.loads(new) == {
        "name": "x",
        "other": {"roll_about_forearm_deg": 5.0},
        "grasp": {"distance_from_elbow_m": 0.12, "roll_about_forearm_deg": 90.0},
    }
    assert "90.0 # old" in new  # no new comment asked for: the old one stays


@pytest.mark.parametrize(
    "text",
    [
        "grasp = { distance_from_elbow_m = 0.1, roll_about_forearm_deg = 0.0 }\n",
        "[grasp]\ndistance_from_elbow_m = 0.1\n",  # no roll line to edit
        "[grasp\n",  # not TOML
    ],
)
def test_scene_text_that_cannot_be_edited_in_place_is_an_error(text):
    with pytest.raises(SceneError, match=r"grasp|TOML"):
        scene_text_with_grasp(text, 0.12, 90.0)


def test_cli_writes_a_scene_that_loads_with_the_chosen_grasp(capsys, tmp_path):
    out = tmp_path / "g.toml"
    argv = [
        "grasp", "--scene", "supine", "-o", str(out), "--samples", "25", "--holdout-samples",
        "25", "--rolls-deg", "0,180", "--distances-m", "0.12", "--finalists", "1", "--trials",
        "2", "--json",
    ]  # fmt: skip
    code = main(argv)
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert code == 0 and summary["output"] == str(out)
    chosen = summary["chosen"]
    written = parse_scene(out.read_text(encoding="utf-8"))
    assert written.grasp == GraspSpec(
        chosen["distance_from_elbow_m"], math.radians(chosen["roll_about_forearm_deg"])
    )
    # the plan counts, measured again here with `plan` itself on the two scenes (the queries of
    # the planning benchmark: goal seed 1000 + i, planner seed i): the written grasp plans as
    # many as the scene's own
    from planners import plan, sample_goal

    def solved(scene) -> int:
        system = CoupledSystem(scene)
        goals = [sample_goal(system, np.random.default_rng(1000 + i)) for i in range(2)]
        start = system.rest_state()
        return sum(plan(system, start, g, seed=i).success for i, g in enumerate(goals))

    assert solved(written) == chosen["plans_solved"]
    assert solved(load_scene("supine")) == summary["current"]["plans_solved"]
    assert chosen["plans_solved"] >= summary["current"]["plans_solved"]


def test_cli_bad_output_directory_exits_2_before_any_work(capsys, tmp_path):
    code = main(["grasp", "--scene", "supine", "-o", str(tmp_path / "no" / "g.toml")])
    out, err = capsys.readouterr()
    assert code == EXIT_USAGE and out == "" and len(err.strip().splitlines()) == 1
