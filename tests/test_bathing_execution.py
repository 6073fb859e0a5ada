"""Bed bathing executed in MuJoCo: the wiper in the physics model, its pad's force in the band,
what counts as wiped, a whole trial from the command line, and bad input."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from eval.cli import EXIT_USAGE, main
from planners.bathing import (
    BathingOptions,
    WipingControl,
    WipingPlan,
    bathe,
    execute_wiping,
    plan_wiping,
)
from toolkit import ArgumentError, StateError
from toolkit.bathing import (
    WiperModel,
    bathing_physics,
    load_bathing_task,
    reach_targets,
    skin_targets,
    targets_in_world,
)
from toolkit.bathing.physics import PAD_LINK, PAD_SPRING_N_M
from toolkit.physics import Disturbance, Simulation

pytestmark = pytest.mark.xdist_group("bathing_execution")

COARSE = str(Path(__file__).parent / "data" / "bathing_coarse.toml")


@pytest.fixture(scope="module")
def setup(seated):
    """The seated task: its wiper, targets, reach at the rest, one planned round and physics."""
    task = load_bathing_task("seated")
    wiper = WiperModel(seated.scene, task)
    targets = skin_targets(seated.scene, task.targets)
    x = seated.rest_state()
    reach = reach_targets(wiper, seated.model, x, targets)
    plan = plan_wiping(
        wiper, seated.model, x, targets, reach, np.ones(len(targets), bool),
        task.targets.wiped_within_m, np.random.default_rng(0),
    )  # fmt: skip
    physics = bathing_physics(seated.scene, seated.model.tree, task, wiper)
    return task, wiper, targets, x, plan, physics


def _sim(seated, physics, x, q_wiper=None) -> Simulation:
    """A simulation at ``x``, undisturbed, held 0.3 s; the wiper at ``q_wiper`` (default rest)."""
    sim = Simulation(
        physics, Disturbance("none", seated.scene.disturbances, 1.0, np.random.default_rng(0))
    )
    sim.reset(x)
    if q_wiper is not None:
        sim.data.qpos[physics.second.qpos] = q_wiper
        sim.command_second(q_wiper, np.zeros(6))
        mujoco.mj_forward(sim.model, sim.data)
    for _ in range(150):
        sim.step(x[:6], np.zeros(6))
    return sim


def _one_stroke(plan: WipingPlan, out_m: float = 0.0, wiper=None, press: bool = False):
    """The longest stroke of ``plan`` alone (from its approach to its retreat), its pad moved
    ``out_m`` along the skin's normal (positive: off the skin; negative: into it). Moved, it runs
    on position control only (no waypoint of a stroke, no force loop) unless ``press``: then
    only its contact waypoints move and it stays a stroke (for a force loop held still)."""
    s = max(plan.strokes, key=lambda s: len(s.targets))
    q, contact, of = s.q, s.contact, np.zeros(len(s.q), int)
    if out_m:
        moved = []
        for qi, c in zip(q, contact, strict=True):
            T = wiper.pad_pose(qi).homogeneous
            if c or not press:
                T[:3, 3] -= out_m * T[:3, 2]  # the pad's z axis points into the skin
            moved.append(wiper.ik.nearest(T, qi).q)
        q = np.array(moved)
        if not press:
            contact, of = np.zeros(len(q), bool), np.full(len(q), -1)
    return WipingPlan(q, contact, (s,), np.zeros_like(plan.wiped), (), "", of)


def test_only_the_pad_touches_and_only_the_arm(setup) -> None:
    """MuJoCo's contact filter over every pair of geoms (contype/conaffinity, the rule of its
    documentation): the wiper's pad meets the arm and nothing else, no other wiper geom meets
    anything, and the arm still meets the body and the furniture. At rest nothing touches."""
    *_, physics = setup
    m = physics.model
    body = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[g])  # noqa: E731
    met = set()
    for a, b in itertools.combinations(range(m.ngeom), 2):
        if (m.geom_contype[a] & m.geom_conaffinity[b]) or (
            m.geom_contype[b] & m.geom_conaffinity[a]
        ):
            met.add(tuple(sorted((body(a), body(b)))))
    wiper = {p for p in met if any(n.startswith("wiper_") for n in p)}
    assert wiper == {("human_forearm", PAD_LINK), ("human_upper_arm", PAD_LINK)}
    assert any(n.startswith("obstacle_") for p in met - wiper for n in p)
    assert all(any(n.startswith("human_") for n in p) for p in met)


def test_the_pad_presses_as_its_spring(seated, setup) -> None:
    """The pad on a reachable target, pushed d into the skin along its axis (through the
    wiper's Pinocchio Jacobian): the contact force is Hooke's k d within 10 % (the robot's and
    the arm's own compliance in series take the rest), and no force at d < 0."""
    _, wiper, _, x, plan, physics = setup
    q0 = plan.strokes[0].q[np.flatnonzero(plan.strokes[0].contact)[0]]
    for depth in (-0.003, 0.003, 0.006):
        sim = _sim(seated, physics, x, q0)
        J = pin.computeFrameJacobian(
            wiper.model, wiper.data, q0, wiper.frame_pad, pin.LOCAL_WORLD_ALIGNED
        )
        axis = wiper.data.oMf[wiper.frame_pad].rotation[:, 2]
        dq = np.linalg.lstsq(J, np.r_[depth * axis, 0, 0, 0], rcond=None)[0]
        for _ in range(300):
            sim.command_second(q0 + dq, np.zeros(6))
            sim.step(x[:6], np.zeros(6))
        force = sim.second_contact_force_n()
        if depth < 0:
            assert force == 0.0
        else:
            assert 0.9 * PAD_SPRING_N_M * depth <= force <= 1.02 * PAD_SPRING_N_M * depth


def test_a_stroke_wipes_with_its_force_in_the_band(seated, setup) -> None:
    """One stroke executed: the force loop holds the pad inside the band (never above it); what
    counts as wiped is where the simulated pad passed within the radius, a subset of what the
    plan's pads pass near; the holder holds with its grasp force under the limit and the state
    valid; the measured wiper touches nothing but the skin under the pad."""
    task, wiper, targets, x, plan, physics = setup
    one = _one_stroke(plan)
    sim = _sim(seated, physics, x, one.path[0])
    run = execute_wiping(
        sim, seated, wiper, one, targets, task.force.band_n, task.targets.wiped_within_m
    )
    hi = task.force.band_n[1]
    assert run.success and run.reason == "" and run.violation == "" and run.wiper_collision == ""
    assert run.wiped.sum() >= 2
    assert run.peak_pad_force_n <= hi
    assert run.in_band_s >= 0.7 * run.contact_s > 0
    positions, _ = targets_in_world(seated.model, x, targets)
    pads = one.strokes[0].pad_m[one.strokes[0].contact]
    near = np.linalg.norm(positions[:, None] - pads[None], axis=2).min(axis=1)
    assert np.all(near[run.wiped] <= task.targets.wiped_within_m + 0.005)  # as planned, +-5 mm
    assert run.peak_grasp_force_n < seated.scene.physics.max_grasp_force_n
    assert np.all(np.isfinite(run.wiped_at_s[run.wiped])) and np.all(
        np.isnan(run.wiped_at_s[~run.wiped])
    )
    assert run.start_s < np.nanmin(run.wiped_at_s) <= np.nanmax(run.wiped_at_s) <= run.end_s
    # afterwards the wiper is held still at the plan's last waypoint (no speed target left)
    second = physics.second
    np.testing.assert_array_equal(sim.data.ctrl[second.velocity_actuators], 0.0)
    np.testing.assert_allclose(sim.data.ctrl[second.position_actuators], one.path[-1])


def test_a_pass_above_the_skin_or_pressing_too_hard_wipes_nothing(seated, setup) -> None:
    """The same stroke 1 cm above the skin: the original's rule (the pad within 3 cm) would count
    its targets; with no contact none counts. Pressed 9 mm in on position control, the force is
    above a band of 2-6 N along the pass: targets touched there are not wiped."""
    task, wiper, targets, x, plan, physics = setup
    radius = task.targets.wiped_within_m
    above = _one_stroke(plan, out_m=0.01, wiper=wiper)
    sim = _sim(seated, physics, x, above.path[0])
    run = execute_wiping(sim, seated, wiper, above, targets, task.force.band_n, radius)
    positions, _ = targets_in_world(seated.model, x, targets)
    pads = np.array([wiper.pad_pose(q).translation for q in above.path])
    by_distance = np.linalg.norm(positions[:, None] - pads[None], axis=2).min(axis=1) <= radius
    assert by_distance.sum() >= 2
    assert run.peak_pad_force_n == 0.0 and not run.wiped.any() and not run.touched.any()
    hard = _one_stroke(plan, out_m=-0.009, wiper=wiper, press=True)
    sim = _sim(seated, physics, x, hard.path[0])
    # a force loop that does not act (its rates 1 um/s): the pad stays 9 mm in
    still = WipingControl(force_ceiling_n=5.9, depth_rate_m_s=1e-6, retract_rate_m_s=1e-6)
    run = execute_wiping(sim, seated, wiper, hard, targets, (2.0, 6.0), radius, still)
    assert run.peak_pad_force_n > 6.0  # (pressed in, the pad may reach the other segment: a stop)
    # it passes through the band only while it presses in at the start and lets go at the end
    assert (run.touched & ~run.wiped).sum() >= 2


def test_bad_wiping_input_is_refused(seated, setup) -> None:
    task, wiper, targets, x, plan, physics = setup
    with pytest.raises(ArgumentError, match="force_gain_m_ns"):
        WipingControl(force_gain_m_ns=-1.0)
    with pytest.raises(ArgumentError, match="press_s"):
        WipingControl(press_s=math.nan)
    sim = _sim(seated, physics, x)
    with pytest.raises(ArgumentError, match="force target"):
        execute_wiping(sim, seated, wiper, plan, targets, (6.0, 10.0), 0.03)
    plain = Simulation(dataclasses.replace(sim.physics, second=None), sim.disturbance)
    with pytest.raises(ArgumentError, match="with the wiper"):
        execute_wiping(plain, seated, wiper, plan, targets, task.force.band_n, 0.03)
    bad = WipingPlan(plan.path[:, :5], plan.contact, (), plan.wiped, ())
    with pytest.raises(ArgumentError, match="plan"):
        execute_wiping(sim, seated, wiper, bad, targets, task.force.band_n, 0.03)


# -- a whole trial ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    """``m4c bathe`` on the coarse task: two rounds, a repositioning between them."""
    d = tmp_path_factory.mktemp("bathe")
    out, view = d / "trial.json", d / "trial.html"
    argv = ["bathe", "--scene", COARSE, "--coverage", "0.5", "--rounds", "2",
            "--candidates", "2", "-o", str(out), "--view", str(view)]  # fmt: skip
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("eval.viewer.page.MAX_FRAMES", 60)  # the page's measures cost 20 ms a frame
        code = main(argv)
    return code, json.loads(out.read_text()), view.read_text()


def test_m4c_bathe_wipes_repositions_and_wipes_again(trial) -> None:
    """Two rounds: each wiped target is counted once with its time; the holder's move starts where
    the first round's wiping left the arm (one simulation, not reset) and ends before the second
    round starts; forces under their limits; the JSON's figures agree with its rounds."""
    code, r, _ = trial
    first, second = r["rounds"]
    assert first["repositioned"] and r["repositionings"] == 1
    assert r["coverage"] == pytest.approx(sum(k["wiped"] for k in r["rounds"]) / r["targets"])
    assert code == (0 if r["coverage"] >= 0.5 else 1) and r["success"] == (code == 0)
    move = first["repositioning"][-1]
    assert move["success"] and move["times_s"][0] >= first["wiping"]["end_s"] - 1e-9
    np.testing.assert_allclose(move["states"][0], first["wiping"]["states"][-1], atol=0.01)
    assert second["wiping"]["start_s"] >= move["times_s"][-1] - 1e-9
    wiped_at = [t for t in r["wiped_at_s"] if t is not None]
    assert len(wiped_at) == round(r["coverage"] * r["targets"])
    assert r["peak_pad_force_n"] <= r["band_n"][1]
    assert r["peak_grasp_force_n"] < r["grasp_force_limit_n"]
    assert r["simulated_s"] >= second["wiping"]["end_s"] - 1e-9


def test_the_trial_page_shows_both_robots_and_the_targets_turning(trial) -> None:
    """The page carries the wiper's and the targets' objects and one colour change per wiped
    target, at the time it was wiped (on the page's clock, from the first frame)."""
    _, r, html = trial
    data = json.loads(html.split('id="m4c-data">')[1].split("</script>")[0])
    assert sum(p.startswith("/m4c/wiper/") for p in data["moving"]) >= 9
    assert sum(p.startswith("/m4c/targets/") for p in data["moving"]) == r["targets"]
    wiped = sorted(t for t in r["wiped_at_s"] if t is not None)
    t0 = r["rounds"][0]["wiping"]["times_s"][0]
    np.testing.assert_allclose(
        sorted(c["at_s"] for c in data["recolor"]), np.array(wiped) - t0, atol=1e-6
    )
    assert data["counters"][0]["label"] == "targets wiped"


@pytest.mark.parametrize(
    "argv",
    [
        ["bathe", "--scene", "nowhere"],
        ["bathe", "--coverage", "1.5"],
        ["bathe", "--rounds", "0"],
        ["bathe", "--next-pose", "best"],
        ["bathe", "--disturbance", "earthquake"],
        ["bathe", "-o", "/nonexistent/dir/x.json"],
        ["bathe", "--planner", "magic"],
    ],
)
def test_bad_bathe_input_exits_2_with_one_line(capsys, argv) -> None:
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == EXIT_USAGE
    assert out == "" and len(err.strip().splitlines()) == 1 and err.startswith("m4c: error:")


def test_a_bad_start_or_option_is_typed(seated) -> None:
    task = load_bathing_task(COARSE)
    x = seated.rest_state()
    with pytest.raises(StateError):
        bathe(task, np.r_[x[:9], math.nan])
    inside = x.copy()
    inside[6] = seated.model.x_upper[6] + 0.1  # past the range of motion
    with pytest.raises(StateError):
        bathe(task, inside)
    bad = ({"rounds": 0}, {"coverage": 0.0}, {"next_pose": "best"}, {"tries": 0})
    for kwargs in bad:
        (name,) = kwargs
        with pytest.raises(ArgumentError, match=name):
            BathingOptions(**kwargs)


def test_the_bathing_experiment_runs_at_a_tiny_size(tmp_path) -> None:
    """``m4c eval bathing`` on the coarse task, one trial, one round: the trial recorded with its
    start drawn from its seed, a summary row agreeing with it, the table and the plot."""
    import matplotlib.image

    from planners.goals import sample_goal
    from toolkit import CoupledSystem
    from toolkit.bathing import scene_with_wiper

    out = tmp_path / "bathing"
    argv = ["eval", "bathing", "--scenes", COARSE, "--trials", "1", "--seed", "5",
            "--methods", "optimised", "--rounds", "1", "--candidates", "2", "--coverage", "0.2",
            "--workers", "1", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads((out / "results.json").read_text())
    (t,) = doc["trials"]
    task = load_bathing_task(COARSE)
    system = CoupledSystem(task.scene)
    holder = CoupledSystem(scene_with_wiper(system.scene, WiperModel(system.scene, task)))
    np.testing.assert_allclose(t["start"], sample_goal(holder, np.random.default_rng(5)))
    assert t["method"] == "optimised" and t["rounds"] == 1 and t["repositionings"] == 0
    assert t["seed"] == 5 and t["success"] == (t["coverage"] >= 0.2)
    (row,) = doc["summary"]
    assert row["coverage"]["median"] == t["coverage"] and row["trials"] == 1
    assert doc["paired"] == []  # one method: nothing to pair
    assert "| task | next pose |" in (out / "table.md").read_text()
    pixels = matplotlib.image.imread(out / "coverage_per_round.png")
    assert pixels.shape[0] > 100 and pixels.std() > 0.01


def test_the_paired_count_ranks_reaching_the_goal_first() -> None:
    """Trial by trial: reaching the goal beats not reaching it whatever the repositionings; both
    reaching it, fewer repositionings win; neither, more coverage wins; a pair is counted once."""
    from eval.experiments.bathing import paired

    def trial(index, method, coverage, repositionings):
        return {"scene": "s", "index": index, "method": method, "coverage": coverage,
                "repositionings": repositionings}  # fmt: skip

    records = [
        trial(0, "optimised", 0.96, 5), trial(0, "random", 0.90, 1),  # only it reaches: fewer
        trial(1, "optimised", 0.97, 2), trial(1, "random", 0.99, 3),  # both: 2 < 3, fewer
        trial(2, "optimised", 0.80, 9), trial(2, "random", 0.85, 1),  # neither: covers less
        trial(3, "optimised", 0.95, 2), trial(3, "random", 0.95, 2),  # the same
        trial(4, "random", 0.50, 0),  # no pair
    ]  # fmt: skip
    (p,) = paired(records, 0.95)
    assert p == {"scene": "s", "fewer": 2, "same": 1, "more": 1, "pairs": 4}
