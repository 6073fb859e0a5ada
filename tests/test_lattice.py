"""The lattice stage of chart steering: a narrow passage in known geometry, then the real system."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from eval.bench import plan as bench_plan
from planners import CRRTConnectOptions, plan, sample_goal
from planners.lattice import ROOT, LatticeSearch, _Side
from toolkit import JOINT_NAMES, ArgumentError, CoupledSystem, export_urdf
from toolkit.scene import parse_scene

STEP = 0.05  # toy waypoint step [rad]
LOWER = np.r_[np.zeros(6), -0.2, -1.0, -0.4, -0.4]
UPPER = np.r_[np.zeros(6), 1.4, 1.0, 0.4, 0.4]


def wall_blocks(q_H: np.ndarray, hole: bool) -> bool:
    """A wall across the first arm angle (0.35 <= q0 <= 0.65) with, optionally, one hole of
    half-width 0.15 around q1 = 0.3, q2 = q3 = 0."""
    if not 0.35 <= q_H[0] <= 0.65:
        return False
    in_hole = abs(q_H[1] - 0.3) < 0.15 and abs(q_H[2]) < 0.15 and abs(q_H[3]) < 0.15
    return not (hole and in_hole)


class Toy:
    """Straight-line steering in q_H through the wall (robot angles fixed at zero)."""

    def __init__(self, hole: bool) -> None:
        self.hole = hole
        self.stop = False

    def steer(self, a: np.ndarray, b: np.ndarray, max_dist: float) -> list[np.ndarray]:
        d = b[6:] - a[6:]
        n = max(1, math.ceil(np.abs(d).max() / STEP))
        out = []
        for k in range(1, n + 1):
            x = a.copy()
            x[6:] = a[6:] + d * (k / n)
            if wall_blocks(x[6:], self.hole):
                break
            out.append(x)
        return out

    @staticmethod
    def offset(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        return a - b if np.abs(a - b).max() <= 1e-9 else None

    @staticmethod
    def join(part_a, part_b, offset, a_is_start):
        if a_is_start:
            return part_a + [x + offset for x in part_b]
        return ([x - offset for x in part_a] + part_b)[::-1]

    def search(self, step: float = 0.2) -> LatticeSearch:
        return LatticeSearch(self.steer, self.offset, self.join, LOWER, UPPER, step, 1.5)


def state(*q_H: float) -> np.ndarray:
    return np.r_[np.zeros(6), q_H]


def test_the_lattice_finds_the_hole_in_a_wall():
    toy = Toy(hole=True)
    start, goal = state(0.0, -0.5, 0.0, 0.0), state(1.0, -0.5, 0.1, 0.0)
    assert len(toy.steer(start, goal, math.inf)) < 10  # the straight line hits the wall
    found = toy.search().solve(start, [goal], lambda: False)
    path = found.path
    assert found.goal_index == 0 and not found.exhausted
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_allclose(path[-1], goal, atol=1e-12)
    assert np.abs(np.diff(path, axis=0)).max() <= STEP + 1e-12  # made of steered waypoints
    assert not any(wall_blocks(x[6:], True) for x in path)
    crossing = path[(path[:, 6] >= 0.35) & (path[:, 6] <= 0.65)]
    assert len(crossing) > 0 and np.all(np.abs(crossing[:, 7] - 0.3) < 0.15)  # through the hole
    assert np.all(path >= LOWER - 1e-12) and np.all(path <= UPPER + 1e-12)


@pytest.mark.parametrize("goal_q", [(1.0, -0.5, 0.1, 0.0), (0.2, 0.6, -0.3, 0.2)])
def test_a_goal_held_a_whole_turn_away_is_met_by_shifting_the_goal_side(goal_q):
    """The goal's first robot angle is 2 pi (the same robot as 0, the start's): the goal side's
    half of the path is shifted by the whole turn, so the path is continuous from the start."""
    toy = Toy(hole=True)
    toy.offset = wrapped_offset
    start, goal = state(0.0, -0.5, 0.0, 0.0), state(*goal_q)
    goal[0] = 2.0 * math.pi
    found = toy.search().solve(start, [goal], lambda: False)
    path = found.path
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_allclose(path[-1][6:], goal[6:], atol=1e-12)
    assert path[-1][0] == 0.0  # the goal, one turn back
    assert np.abs(np.diff(path, axis=0)).max() <= STEP + 1e-12


def wrapped_offset(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """``a - b`` when the two differ by whole turns of the robot's angles only."""
    d = a - b
    turns = np.round(d / (2.0 * math.pi))
    turns[6:] = 0.0
    return 2.0 * math.pi * turns if np.abs(d - 2.0 * math.pi * turns).max() <= 1e-9 else None


def test_random_queries_start_and_end_exactly_and_move_in_steps():
    """Whichever side meets the other (at a lattice point or at a root), the path starts at the
    start itself and ends at a goal itself, in steered steps, clear of the wall."""
    rng = np.random.default_rng(3)
    solved = 0
    for _ in range(12):
        toy = Toy(hole=True)
        start = state(*rng.uniform([-0.2, -0.9, -0.3, -0.3], [0.3, 0.9, 0.3, 0.3]))
        goal = state(*rng.uniform([0.7, -0.9, -0.3, -0.3], [1.4, 0.9, 0.3, 0.3]))
        found = toy.search(step=float(rng.choice([0.1, 0.2]))).solve(start, [goal], lambda: False)
        if found.goal_index < 0:  # never a silent give-up: the lattice ran out of states
            assert found.exhausted and len(found.path) == 0
            continue
        solved += 1
        np.testing.assert_array_equal(found.path[0], start)
        np.testing.assert_array_equal(found.path[-1], goal)
        assert np.abs(np.diff(found.path, axis=0)).max() <= STEP + 1e-12
        assert not any(wall_blocks(x[6:], True) for x in found.path)
    assert solved >= 10


def test_a_side_that_reaches_the_other_root_keeps_that_root_exactly():
    """The goal side reaching the start by a chart edge (whose last waypoint is the start only up
    to rounding: 0.7 + (0.1 - 0.7) != 0.1) gives a path that begins with the start itself."""
    toy = Toy(hole=False)
    toy.offset = wrapped_offset  # exact whole turns, not the rounding in the difference
    search = toy.search()
    start, goal = state(0.1, 0.1, 0.0, 0.0), state(0.1, 0.9, 0.0, 0.0)
    near = state(0.1, 0.7, 0.0, 0.0)  # a goal-side state two lattice steps from the start
    goal[0] = near[0] = 2.0 * math.pi  # the goal side holds the robot a whole turn around
    search._origin = start[6:].copy()
    search.step_rad = 0.3
    sides = (_Side([start], goal[6:]), _Side([goal], start[6:]))
    search._push(sides[1], (0, 2, 0, 0), near, 0.2, (ROOT, 0), toy.steer(goal, near, 1))
    found = search._to_other_roots(sides, 1, (0, 2, 0, 0))
    assert found is not None and found.goal_index == 0
    np.testing.assert_array_equal(found.path[0], start)
    np.testing.assert_array_equal(found.path[-1], state(0.1, 0.9, 0.0, 0.0))  # a turn back
    assert np.abs(np.diff(found.path, axis=0)).max() <= STEP + 1e-12


def test_an_expanded_state_is_never_replaced():
    """A cheaper arrival at a state already expanded (its children's edges start from it) leaves
    it as it was, even with another robot configuration; an open one takes the cheaper one."""
    search = Toy(hole=True).search()
    x = state(0.2, 0.0, 0.0, 0.0)
    other = x.copy()
    other[0] = 0.1  # the same label, another configuration
    for expanded in (True, False):
        side = _Side([x], x[6:])
        search._push(side, (1, 0, 0, 0), x, 1.0, (ROOT, 0), [x])
        if expanded:
            side.closed.add((1, 0, 0, 0))
        search._push(side, (1, 0, 0, 0), other, 0.5, (ROOT, 0), [other])
        kept = x if expanded else other
        np.testing.assert_array_equal(side.states[(1, 0, 0, 0)], kept)
        assert side.cost[(1, 0, 0, 0)] == (1.0 if expanded else 0.5)
        assert side.at_point[(1, 0, 0, 0)] == [(1, 0, 0, 0)]


def test_no_hole_exhausts_the_lattice_and_returns_nothing():
    toy = Toy(hole=False)
    start, goal = state(0.0, -0.5, 0.0, 0.0), state(1.0, -0.5, 0.1, 0.0)
    found = toy.search().solve(start, [goal], lambda: False)
    assert found.exhausted and found.goal_index == -1 and found.path.shape == (0, 10)
    # every lattice point on the start's side of the wall was reached, inside the limits:
    # q0 in {-0.2, 0, 0.2}, q1 in {-0.9, -0.7, ..., 0.9}, q2 and q3 in {-0.4, ..., 0.4}
    assert found.states[0] == 3 * 10 * 5 * 5


def test_the_goal_that_can_be_reached_is_the_one_returned():
    toy = Toy(hole=False)
    start = state(0.0, -0.5, 0.0, 0.0)
    beyond, near = state(1.0, -0.5, 0.1, 0.0), state(0.1, 0.7, -0.3, 0.2)
    found = toy.search().solve(start, [beyond, near], lambda: False)
    assert found.goal_index == 1
    np.testing.assert_allclose(found.path[-1], near, atol=1e-12)


def test_the_search_stops_when_time_is_out():
    toy = Toy(hole=True)
    calls = {"n": 0}

    def out_of_time() -> bool:
        calls["n"] += 1
        return calls["n"] > 3

    found = toy.search(step=0.1).solve(state(0, -0.5, 0, 0), [state(1, -0.5, 0, 0)], out_of_time)
    assert found.goal_index == -1 and not found.exhausted


def test_lattice_options_are_validated():
    for bad in (
        {"lattice_after_iterations": -1},
        {"lattice_after_iterations": 1.5},
        {"lattice_step_rad": 0.0},
        {"lattice_step_rad": math.inf},
        {"lattice_weight": 0.5},
    ):
        with pytest.raises(ArgumentError, match=next(iter(bad))):
            CRRTConnectOptions(**bad)
    CRRTConnectOptions(lattice_after_iterations=None)  # never


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_plans_through_the_lattice_stage_are_certified(scene, request, tmp_path, pinocchio_check):
    """With the lattice from the first moment (and no direct try), the plans come from the
    lattice; every waypoint passes the validity test and, by plain Pinocchio on the exported
    URDF, holds the grasp within the limits."""
    system = request.getfixturevalue(scene)
    urdf = export_urdf(system.scene, tmp_path / "system.urdf")
    start = system.rest_state()
    opts = CRRTConnectOptions(lattice_after_iterations=0, try_direct=False)
    for k in range(2):
        goal = sample_goal(system, np.random.default_rng(7 + k))
        r = plan(system, start, goal, seed=k, options=opts, time_limit_s=20.0)
        assert r.success, r.reason
        assert r.stats["iterations"] == 0 and r.stats["lattice_states"] > 0
        np.testing.assert_array_equal(r.path[0], start)
        np.testing.assert_allclose(r.path[-1][6:], goal[6:], atol=1e-9)
        step = system.scene.tolerances.max_step_rad
        assert np.abs(np.diff(r.path, axis=0)).max() <= step + 1e-12
        p, rot, lim = pinocchio_check(urdf, JOINT_NAMES, r.path)
        assert p <= 1e-3 and rot <= 1e-2 and lim <= 1e-9
        assert all(system.validity.is_valid(x).valid for x in r.path)


def test_the_trees_grow_again_when_the_lattice_runs_out_if_asked(supine):
    """A lattice too coarse for the query runs out of states: by default that is the answer
    ("unreachable at this resolution", said as such); asked to, the random trees solve it."""
    start = supine.rest_state()
    goal = sample_goal(supine, np.random.default_rng(9))
    opts = CRRTConnectOptions(lattice_after_iterations=0, try_direct=False, lattice_step_rad=2.0)
    r = plan(supine, start, goal, seed=2, options=opts, time_limit_s=10.0)
    assert not r.success and r.reason.startswith("unreachable at this resolution")
    assert "114.592 degree lattice" in r.reason and r.stats["lattice_step_rad"] == 2.0
    opts = dataclasses.replace(opts, lattice_exhaustion_answers=False)
    r = plan(supine, start, goal, seed=2, options=opts, time_limit_s=10.0)
    assert r.success, r.reason
    assert r.stats["lattice_exhausted"] == 1.0 and r.stats["iterations"] >= 1
    never = dataclasses.replace(opts, lattice_after_iterations=None)
    r = plan(supine, start, goal, seed=2, options=never, time_limit_s=10.0)
    assert r.success and "lattice_states" not in r.stats


def test_bench_plan_runs_with_and_without_the_lattice(tmp_path, capsys):
    out = tmp_path / "bench.json"
    args = ["--scene", "supine", "--trials", "2", "--lattice", "both", "--seed-offset", "5"]
    assert bench_plan.main([*args, "--projection-samples", "3", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["plans"]
    assert [r["variant"] for r in rows] == [
        "crrtc/chart/analytic",
        "crrtc/chart/analytic/no-lattice",
    ]
    assert all(r["success"] == 2 and r["unsolved_queries"] == [] for r in rows)
    for r in rows:  # the per-trial times are the ones summarised
        assert len(r["times_s"]) == 2
        assert r["median_time_s"] == pytest.approx(float(np.median(r["times_s"])))
    assert "no-lattice" in capsys.readouterr().out


def test_bench_lattice_reports_each_spacing_and_refuses_bad_input(tmp_path, capsys):
    from eval.bench import lattice as bench_lattice

    out = tmp_path / "lattice.json"
    argv = ["--scene", "supine", "--trials", "0,1", "--steps-deg", "30", "--json", str(out)]
    assert bench_lattice.main(argv) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["step_deg"], r["trial"]) for r in rows] == [(30.0, 0), (30.0, 1)]
    assert all(r["plan_success"] and r["states"] > 0 for r in rows)  # easy queries
    for r in rows:  # the lattice's own figures: solved by it, or it ran out and the trees went on
        assert r["lattice_success"] != r["exhausted"] or not r["plan_success"]
        assert 0.0 < r["lattice_time_s"] <= r["plan_time_s"]
    for bad in (["--trials", "0", "--steps-deg", "0"], ["--trials", "0", "--scene", "nowhere"]):
        with pytest.raises(SystemExit) as exc:
            bench_lattice.main(bad)
        assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def _walled_scene() -> CoupledSystem:
    """The supine scene with the shoulder held to 2 degrees on each axis (so the chart is the
    elbow's flexion, less than a lattice step wide on the others) and a ball where the forearm
    passes at 30-50 degrees of flexion: the rest pose (60 degrees) and 20 degrees are walled
    apart."""
    text = (Path(__file__).resolve().parents[1] / "urdf" / "scenes" / "supine.toml").read_text()
    for old, new in (
        ("shoulder_flexion = [-60.0, 180.0]", "shoulder_flexion = [-1.0, 1.0]"),
        ("shoulder_abduction = [-30.0, 180.0]", "shoulder_abduction = [19.0, 21.0]"),
        ("shoulder_external_rotation = [-70.0, 90.0]", "shoulder_external_rotation = [-1.0, 1.0]"),
    ):
        assert old in text
        text = text.replace(old, new)
    ball = (
        '[[obstacles]]\nname = "wall"\nkind = "furniture"\nshape = "sphere"\nradius_m = 0.05\n'
        "xyz_m = [-0.3731, 0.2667, 0.7271]\nrpy_deg = [0.0, 0.0, 0.0]\n\n[tolerances]"
    )
    return CoupledSystem(parse_scene(text.replace("[tolerances]", ball, 1), source="walled"))


def _at_elbow(system: CoupledSystem, deg: float) -> np.ndarray:
    x = system.rest_state().copy()
    x[9] = math.radians(deg)
    r = system.projector("analytic").project(x)
    assert r.success
    return r.x


def test_a_walled_off_goal_is_answered_not_timed_out():
    system = _walled_scene()
    start, goal = system.rest_state(), _at_elbow(system, 20.0)
    assert system.validity.is_valid(start) and system.validity.is_valid(goal)
    # independently: the elbow's way from 60 to 20 degrees passes through the ball
    blocked = [d for d in range(20, 61) if not system.validity.is_valid(_at_elbow(system, d))]
    assert blocked and 40 in blocked
    r = plan(system, start, goal, seed=1, time_limit_s=30.0)
    assert not r.success and r.reason.startswith("unreachable at this resolution"), r.reason
    assert r.planning_time_s < 15.0  # the answer, not the time limit
    assert r.stats["lattice_exhausted"] == 1.0 and 0.0 < r.stats["lattice_explored_share"] <= 1.0
    assert r.stats["lattice_step_rad"] == pytest.approx(math.radians(15.0))
    # the random trees alone find nothing either: they run out the limit
    trees = CRRTConnectOptions(lattice_exhaustion_answers=False)
    r = plan(system, start, goal, seed=1, options=trees, time_limit_s=1.0)
    assert not r.success and "time limit" in r.reason


def test_bench_plan_vs_ompl_compares_both_on_the_same_queries(tmp_path, capsys):
    out = tmp_path / "vs.json"
    argv = ["--vs-ompl", "--scene", "supine", "--trials", "2", "--time-limit", "5", "--no-progress"]
    assert bench_plan.main([*argv, "--json", str(out)]) == 0
    (row,) = json.loads(out.read_text())["vs_ompl"]
    assert row["goal_seeds"] == [7000, 7001]
    assert row["ours"]["variant"] == "crrtc/chart/analytic"
    assert row["ompl"]["variant"] == "RRTConnect/atlas/dls"
    for side in ("ours", "ompl"):
        assert len(row[side]["times_s"]) == 2
        assert row[side]["median_s"] == pytest.approx(float(np.median(row[side]["times_s"])))
    assert row["ratio_of_medians"] == pytest.approx(
        row["ompl"]["median_s"] / row["ours"]["median_s"]
    )
    table = capsys.readouterr().out
    assert "| supine | " in table and "ratio of medians" in table and "commit" in table


def test_bench_plan_profile_names_where_the_time_goes(capsys):
    assert bench_plan.main(["--profile", "--scene", "seated", "--trials", "2"]) == 0
    rows = capsys.readouterr().out.splitlines()
    shares = {r.split("|")[1].strip(): float(r.split("|")[2].strip(" %")) for r in rows[2:]}
    assert shares["plan, in all"] == 100
    assert 0 < shares["chart steering"] <= 100 and 0 < shares["validity tests"] <= 100
    assert shares["of them: collision test"] <= shares["validity tests"]
