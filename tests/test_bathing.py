"""Bed bathing: the task file, the skin targets, the wiper's pad poses and collisions."""

from __future__ import annotations

import json
import math

import coal
import numpy as np
import pinocchio as pin
import pytest

from planners.bathing import METHODS, NextPoseOptions, choose_next_pose, plan_wiping
from toolkit import ArgumentError, SceneError, StateError
from toolkit.bathing import (
    PAD_FRAME,
    WiperModel,
    load_bathing_task,
    reach_targets,
    skin_targets,
    targets_in_world,
)
from toolkit.human_arm import GRASP_HUMAN_FRAME

# one worker builds the module's fixtures (the wiper, its reach, strokes and next poses), once
pytestmark = pytest.mark.xdist_group("bathing")


@pytest.fixture(scope="module")
def task():
    return load_bathing_task("supine")


@pytest.fixture(scope="module")
def targets(task, supine):
    return skin_targets(supine.scene, task.targets)


@pytest.fixture(scope="module")
def wiper(task, supine):
    return WiperModel(supine.scene, task)


@pytest.fixture(scope="module")
def reach(wiper, supine, targets):
    return reach_targets(wiper, supine.model, supine.rest_state(), targets)


def _coal_distances(wiper, supine, q) -> list[tuple[str, str, float]]:
    """Every wiper part's coal distance to every object of the scene at the rest state."""
    m, x = supine.model, supine.rest_state()
    pin.updateGeometryPlacements(m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(x))
    pin.updateGeometryPlacements(wiper.model, wiper.data, wiper.geometry, wiper.geometry_data, q)
    req, res, out = coal.DistanceRequest(), coal.DistanceResult(), []
    for a, obj in enumerate(wiper.geometry.geometryObjects):
        Ta = wiper.geometry_data.oMg[a]
        for b, other in enumerate(m.geom_model.geometryObjects):
            Tb = m.geom_data.oMg[b]
            res.clear()
            d = coal.distance(
                obj.geometry,
                coal.Transform3s(Ta.rotation, Ta.translation),
                other.geometry,
                coal.Transform3s(Tb.rotation, Tb.translation),
                req,
                res,
            )
            out.append((wiper.parts[a], m.owners[b], d))
    return out


def test_the_task_file_is_read_strictly(tmp_path, task, supine) -> None:
    assert task.scene == "supine" and task.force.band_n == (2.0, 10.0)
    assert task.tool.flange_to_pad_m == pytest.approx(0.14)
    from toolkit.table import data_file_path

    text = tmp_path / "task.toml"
    original = data_file_path("supine", "urdf.bathing", "bathing task").read_text()
    cases = [  # (replacements, the key named)
        ([("band_n = [2.0, 10.0]", "band_n = [10.0, 2.0]")], "band_n"),
        ([("spacing_m = 0.03", "spacing_mm = 30.0")], "spacing_m"),
        ([("flange_to_pad_m = 0.14", "flange_to_pad_m = 0.012")], "flange_to_pad_m"),
        (  # a rod shorter than the plate and the pad: `ToolSpec.problem`
            [("flange_to_pad_m = 0.14", "flange_to_pad_m = 0.03"),
             ("pad_thickness_m = 0.02", "pad_thickness_m = 0.025")],
            "shorter than the plate and the pad",
        ),
        ([("rest_deg = [90.0, -110.0, 100.0", "rest_deg = [90.0, -110.0, 200.0")], "rest_deg"),
        ([("clearance_m = 0.01", "clearance_m = -0.01")], "clearance_m"),
    ]  # fmt: skip
    for replacements, key in cases:
        changed = original
        for old, new in replacements:
            assert old in changed
            changed = changed.replace(old, new)
        text.write_text(changed)
        with pytest.raises(SceneError) as e:
            task_of_file = load_bathing_task(str(text))
            WiperModel(supine.scene, task_of_file)  # the rest's joint limits: the model's
        assert key in str(e.value)
    with pytest.raises(SceneError, match="no built-in bathing task"):
        load_bathing_task("prone")
    seated = load_bathing_task("seated")
    assert seated.scene == "seated" and seated.targets == task.targets


def test_targets_lie_on_the_skin_at_their_spacing(supine, task, targets) -> None:
    """On the arm's collision capsules (coal's distance from a point 1 mm out along the normal
    is 1 mm), rings `spacing_m` apart, neighbours in a ring about `spacing_m` apart."""
    spacing = task.targets.spacing_m
    x = supine.rest_state()
    positions, normals = targets_in_world(supine.model, x, targets)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    m = supine.model
    pin.updateGeometryPlacements(m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(x))
    capsules = {
        m.owners[j]: (o.geometry, m.geom_data.oMg[j])
        for j, o in enumerate(m.geom_model.geometryObjects)
        if isinstance(o.geometry, coal.Capsule)
    }
    point = coal.Sphere(1e-6)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for p, n, link in zip(positions, normals, targets.links, strict=True):
        geom, T = capsules[link]
        res.clear()
        d = coal.distance(
            point,
            coal.Transform3s(np.eye(3), p + 1e-3 * n),
            geom,
            coal.Transform3s(T.rotation, T.translation),
            req,
            res,
        )
        assert d == pytest.approx(1e-3 - 1e-6, abs=1e-7)
    for region in ("upper_arm", "forearm"):
        mask = np.array([r == region for r in targets.regions])
        local = targets.positions_link_m[mask]
        rings = np.unique(np.round(local[:, 2], 9))
        steps = np.diff(rings) / spacing  # whole steps; on the forearm one gap: the cuff's
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-7)
        assert np.sum(steps > 1.5) == (region == "forearm")
        ring = local[np.isclose(local[:, 2], rings[0])]
        gaps = np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1)
        assert len(ring) >= 3 and np.all(np.abs(gaps - spacing) < 0.35 * spacing)


def test_no_target_lies_under_the_cuff(supine, task, targets) -> None:
    """Measured in the world from the grasp frame (Pinocchio), along the forearm's axis."""
    x = supine.rest_state()
    positions, _ = targets_in_world(supine.model, x, targets)
    m = supine.model
    m.forward(x)
    grasp = m.data.oMf[m.model.getFrameId(GRASP_HUMAN_FRAME)]
    axis = grasp.rotation[:, 0]  # the grasp frame's x runs along the forearm
    fore = np.array([r == "forearm" for r in targets.regions])
    along = (positions[fore] - grasp.translation) @ axis
    assert targets.under_cuff > 0
    assert np.abs(along).min() > task.targets.cuff_half_width_m - 1e-9
    assert targets.count("upper_arm") > 0 and targets.count("forearm") > 0


def test_a_pad_pose_puts_the_face_on_the_target_along_the_normal(wiper, supine, targets, reach):
    """Pinocchio's forward kinematics of the IK's joint angles: the pad's face on the target,
    its z axis into the skin."""
    assert reach.count > 0, reach.reasons
    _, normals = targets_in_world(supine.model, supine.rest_state(), targets)
    for i in np.flatnonzero(reach.reachable):
        pose = wiper.pad_pose(reach.q[i])
        np.testing.assert_allclose(pose.translation, reach.positions_m[i], atol=1e-6)
        np.testing.assert_allclose(pose.rotation[:, 2], -normals[i], atol=1e-6)
    assert wiper.model.getFrameId(PAD_FRAME) == wiper.frame_pad


def test_a_reachable_pose_touches_nothing_but_the_skin_under_the_pad(wiper, supine, reach):
    """Every wiper part's coal distance to every object of the scene, without the bounding
    spheres the check uses: apart, except the pad on the arm."""
    for i in np.flatnonzero(reach.reachable)[:6]:
        for part, other, d in _coal_distances(wiper, supine, reach.q[i]):
            if not (part == "pad_link" and other.startswith("human_")):
                assert d > 0.0, (part, other)


def test_the_batched_check_places_as_pinocchio_and_drops_only_pairs_coal_finds_apart(
    wiper, supine, targets
) -> None:
    """Pad poses on every target (all rolls) and random states: the parts placed on stacked
    rows are where Pinocchio places them; every part and scene object coal finds within the
    wiper's clearance passes the bounding stage (spheres against the boxes and capsules
    themselves); and the batched first free pose of each target is the one-by-one check's."""
    x = supine.rest_state()
    positions, normals = targets_in_world(supine.model, x, targets)
    poses = wiper.poses_on_each(positions, normals, 8, wiper.rest)
    rng = np.random.default_rng(5)
    Q = np.vstack([np.vstack([p for p in poses if p])[::20], rng.uniform(-2, 2, (8, 6))])
    rotations, translations = wiper.object_poses(Q)
    scene = wiper.scene_at(supine.model, x)
    _, meet, _ = wiper._spheres(rotations, translations, scene, wiper.clearance_m)
    assert len(scene.box_columns) and len(scene.capsule_columns)
    for k, q in enumerate(Q):
        g = wiper.geometry_data
        pin.updateGeometryPlacements(wiper.model, wiper.data, wiper.geometry, g, q)
        for i, M in enumerate(g.oMg):
            assert np.allclose(rotations[k, i], M.rotation, atol=1e-12)
            assert np.allclose(translations[k, i], M.translation, atol=1e-12)
        parts = {p: i for i, p in enumerate(wiper.parts)}
        owners = {o: j for j, o in enumerate(scene.owners)}
        for part, other, d in _coal_distances(wiper, supine, q):
            if d <= wiper.clearance_m:
                assert meet[k, parts[part], owners[other]], (k, part, other, d)
    assert (~meet).any()  # the stage drops pairs
    groups = [
        (np.array(p).reshape(-1, 6), link) for p, link in zip(poses, targets.links, strict=True)
    ]
    for (Qi, link), (free, hits) in zip(groups, wiper.first_free_each(groups, scene), strict=True):
        one = [wiper.collisions(q, scene, first=True, skin=link) for q in Qi]
        assert free == next((k for k, h in enumerate(one) if not h), -1)
        assert hits == (one[0] if len(one) and one[0] else [])


def test_a_pad_pushed_into_the_bed_is_a_collision(wiper, supine, targets, reach) -> None:
    """The first reachable pose, moved 5 cm down into the bed by IK: the bed is named."""
    i = int(np.flatnonzero(reach.reachable)[0])
    pose = wiper.pad_pose(reach.q[i]).homogeneous
    bed_top = next(o for o in supine.scene.obstacles if o.name == "bed")
    down = pose.copy()
    down[2, 3] = bed_top.pose.xyz_m[2] + 0.5 * bed_top.size_m[2] - 0.05
    sol = wiper.ik.nearest(down, reach.q[i])
    assert sol is not None
    hits = wiper.collisions(sol.q, wiper.scene_at(supine.model, supine.rest_state()))
    assert any(h.other == "bed" for h in hits)


def test_targets_facing_the_bed_are_not_reachable(supine, targets, reach) -> None:
    _, normals = targets_in_world(supine.model, supine.rest_state(), targets)
    down = normals[:, 2] < -math.cos(math.radians(30))
    assert down.any() and not reach.reachable[down].any()
    assert all(reach.reasons[i] for i in np.flatnonzero(down))


def test_a_state_outside_the_limits_is_refused(wiper, supine, targets) -> None:
    x = supine.rest_state().copy()
    x[6] = 10.0
    with pytest.raises(StateError):
        reach_targets(wiper, supine.model, x, targets)
    with pytest.raises(StateError):
        targets_in_world(supine.model, np.full(10, np.nan), targets)


# -- the next arm pose ------------------------------------------------------------------------
SMALL = NextPoseOptions(candidates=3, refine=1, steps_rad=(0.3,))


@pytest.fixture(scope="module")
def next_poses(supine, wiper, targets, reach):
    """Both methods on the same draw, for the targets the wiper cannot reach at the rest pose."""
    remaining = ~reach.reachable
    x = supine.rest_state()
    return remaining, {
        method: choose_next_pose(
            supine, wiper, targets, x, remaining, np.random.default_rng(7), method, SMALL
        )
        for method in METHODS
    }


def test_the_optimised_pose_exposes_at_least_every_candidate_of_the_draw(next_poses) -> None:
    remaining, chosen = next_poses
    drawn = chosen["random"].ranked  # the random method scores the draw alone
    assert len(drawn) == SMALL.candidates
    best = chosen["optimised"].best
    assert best.exposed >= max(p.exposed for p in drawn) == chosen["optimised"].best_drawn_exposed
    assert best.exposed == int((best.reach.reachable & remaining).sum())
    # the random method keeps the original's score: 0.9 share + 0.1 closeness
    r = chosen["random"].best
    assert r.score == pytest.approx(0.9 * r.exposed / remaining.sum() + 0.1 * r.closeness)
    assert r.score == max(p.score for p in drawn)


def test_every_scored_pose_is_a_valid_state_holding_the_arm(supine, next_poses) -> None:
    """Checked by the one-state validity test and Pinocchio's grasp frames."""
    _, chosen = next_poses
    tol = supine.scene.tolerances
    for p in chosen["optimised"].ranked:
        assert supine.validity.is_valid(p.state)
        err = supine.constraint.error(p.state)
        assert err.pos_m <= tol.contact_pos_m and err.rot_rad <= tol.contact_rot_rad


def test_bad_next_pose_arguments_are_refused(supine, wiper, targets) -> None:
    x, rng = supine.rest_state(), np.random.default_rng(0)
    with pytest.raises(ArgumentError, match="method"):
        choose_next_pose(supine, wiper, targets, x, np.ones(len(targets), bool), rng, "best")
    with pytest.raises(ArgumentError, match="remaining"):
        choose_next_pose(supine, wiper, targets, x, np.ones(3, bool), rng)
    with pytest.raises(ArgumentError, match="candidates"):
        NextPoseOptions(candidates=0)


# -- the wiper's strokes ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def wiping(wiper, supine, targets, reach, task):
    return plan_wiping(
        wiper,
        supine.model,
        supine.rest_state(),
        targets,
        reach,
        np.ones(len(targets), bool),
        task.targets.wiped_within_m,
        np.random.default_rng(0),
    )


def test_strokes_slide_the_pad_along_the_limb_from_the_rest_and_back(wiper, wiping, targets):
    from planners.bathing.wiping import JOINT_STEP_RAD, MAX_STROKE_JUMP_RAD, STEP_M

    assert wiping.strokes and wiping.wiped.sum() >= len(wiping.strokes)
    np.testing.assert_allclose(wiping.path[0], wiper.rest)
    np.testing.assert_allclose(wiping.path[-1], wiper.rest)
    steps = np.abs(np.diff(wiping.path, axis=0)).max(axis=1)
    assert steps.max() <= max(JOINT_STEP_RAD, MAX_STROKE_JUMP_RAD) + 1e-9
    for s in wiping.strokes:
        pads = np.array([wiper.pad_pose(q).translation for q in s.q])  # Pinocchio FK
        np.testing.assert_allclose(pads, s.pad_m, atol=1e-6)
        on = s.pad_m[s.contact]
        assert np.linalg.norm(np.diff(on, axis=0), axis=1).max(initial=0.0) <= STEP_M + 1e-9
        assert not s.contact[0] and not s.contact[-1]  # approach and retreat off the skin


def test_no_stroke_slides_over_the_cuff(supine, wiping, targets, task) -> None:
    """Every pad position on the forearm's strokes, measured along the forearm from Pinocchio's
    grasp frame, stays out of the cuff's band."""
    m = supine.model
    m.forward(supine.rest_state())
    grasp = m.data.oMf[m.model.getFrameId(GRASP_HUMAN_FRAME)]
    fore = [s for s in wiping.strokes if targets.regions[s.targets[0]] == "forearm"]
    assert fore
    for s in fore:
        along = (s.pad_m[s.contact] - grasp.translation) @ grasp.rotation[:, 0]
        assert np.abs(along).min() >= task.targets.cuff_half_width_m - 1e-9


def test_a_stroke_touches_the_skin_with_the_pad_and_nothing_else(wiper, supine, wiping):
    """coal's distances, without the bounding spheres: on the stroke the pad touches the arm
    and every other pair is apart; off it (approach, retreat, moves) everything is apart."""
    s = wiping.strokes[0]
    for q, c in zip(s.q, s.contact, strict=True):
        d = _coal_distances(wiper, supine, q)
        on_skin = [part == "pad_link" and other.startswith("human_") for part, other, _ in d]
        skin = [v for (*_, v), k in zip(d, on_skin, strict=True) if k]
        rest = [v for (*_, v), k in zip(d, on_skin, strict=True) if not k]
        assert min(rest) > 0.0
        assert (min(skin) < 1e-6) if c else (min(skin) > 0.0)
    moves = np.flatnonzero(~wiping.contact)
    for k in moves[:: max(1, len(moves) // 12)]:
        assert min(v for *_, v in _coal_distances(wiper, supine, wiping.path[k])) > 0.0


def test_a_target_counts_as_wiped_only_where_the_pad_passed_within_its_radius(
    wiping, supine, targets, task
):
    positions, _ = targets_in_world(supine.model, supine.rest_state(), targets)
    pads = np.vstack([s.pad_m[s.contact] for s in wiping.strokes])
    d = np.linalg.norm(positions[:, None] - pads[None], axis=2).min(axis=1)
    np.testing.assert_array_equal(wiping.wiped, d <= task.targets.wiped_within_m)
    assert (~wiping.wiped).any()  # a pass above other skin does not count


def test_a_free_move_goes_around_what_the_straight_line_hits(wiper, supine, reach) -> None:
    """From the rest to the first reachable pose the straight joint-space line runs the tool into
    the holder; the move found touches nothing (coal's distances) in steps of at most 0.05 rad."""
    from planners.bathing.transfer import _line_free, free_move

    x = supine.rest_state()
    scene = wiper.scene_at(supine.model, x)
    goal = reach.q[int(np.flatnonzero(reach.reachable)[0])]
    assert not _line_free(wiper, scene, wiper.rest, goal, 0.05)
    move = free_move(wiper, scene, wiper.rest, goal, np.random.default_rng(0), 0.05)
    assert move is not None
    np.testing.assert_allclose(move[-1], goal)
    steps = np.abs(np.diff(np.vstack([wiper.rest, move]), axis=0)).max(axis=1)
    assert steps.max() <= 0.05 + 1e-12
    for q in move[:-1:4]:
        assert min(d for *_, d in _coal_distances(wiper, supine, q)) > 0.0


def test_the_rounds_benchmark_runs_at_a_tiny_size(tmp_path, capsys) -> None:
    from eval.bench.bathing import main

    out = tmp_path / "rounds.json"
    argv = ["--rounds", "1", "--method", "random", "--json", str(out)]
    assert main(argv) == 0
    (row,) = json.loads(out.read_text())["rounds"]
    assert 0.0 < row["coverage"] <= 1.0 and row["wiped"] >= row["strokes"] > 0
    assert "round" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--rounds", "0"])


def test_the_wiper_at_rest_is_held_by_its_capsule_obstacles(wiper, supine, reach) -> None:
    """Every point of every wiper part (mesh vertices, box corners; placed by Pinocchio) lies in
    its capsule as the scene stores it (pose and radius); the holder's system on that scene is
    valid at its rest, and invalid with the wiper's pad on the skin (the pad's capsule there)."""
    from toolkit import CoupledSystem
    from toolkit.bathing import scene_with_wiper, wiper_obstacles

    obstacles = {o.name: o for o in wiper_obstacles(wiper)}
    pin.updateGeometryPlacements(
        wiper.model, wiper.data, wiper.geometry, wiper.geometry_data, wiper.rest
    )
    for i, obj in enumerate(wiper.geometry.geometryObjects):
        g = obj.geometry
        if isinstance(g, coal.Box):
            pts = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3) * g.halfSide
        elif isinstance(g, coal.Cylinder):
            a = np.linspace(0, 2 * np.pi, 90)
            rim = np.stack([g.radius * np.cos(a), g.radius * np.sin(a), 0 * a], 1)
            lift = np.array([0.0, 0.0, g.halfLength])
            pts = np.vstack([rim + lift, rim - lift])
        else:
            pts = np.asarray(g.vertices())
        M = wiper.geometry_data.oMg[i]
        world = pts @ M.rotation.T + M.translation
        o = obstacles["wiper_" + wiper.parts[i]]
        R = pin.rpy.rpyToMatrix(*o.pose.rpy_rad)
        c, axis = np.array(o.pose.xyz_m), R[:, 2]
        t = np.clip((world - c) @ axis, -0.5 * o.length_m, 0.5 * o.length_m)
        d = np.linalg.norm(world - (c + t[:, None] * axis), axis=1)
        assert d.max() <= o.radius_m + 1e-9, wiper.parts[i]
    holder = CoupledSystem(scene_with_wiper(supine.scene, wiper))
    assert holder.validity.is_valid(holder.rest_state())
    on_skin = reach.q[int(np.flatnonzero(reach.reachable)[0])]
    touching = CoupledSystem(scene_with_wiper(supine.scene, wiper, on_skin))
    verdict = touching.validity.is_valid(touching.rest_state())
    assert not verdict and "wiper_" in verdict.detail
