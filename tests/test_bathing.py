"""Bed bathing: the task file, the skin targets, the wiper's pad poses and collisions."""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
import pytest

from toolkit import SceneError, StateError
from toolkit.bathing import (
    PAD_FRAME,
    WiperModel,
    load_bathing_task,
    reach_targets,
    skin_targets,
    targets_in_world,
)
from toolkit.human_arm import GRASP_HUMAN_FRAME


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


def test_the_task_file_is_read_strictly(tmp_path, task) -> None:
    assert task.scene == "supine" and task.force.band_n == (2.0, 10.0)
    assert task.tool.flange_to_pad_m == pytest.approx(0.14)
    from toolkit.table import data_file_path

    text = tmp_path / "task.toml"
    original = data_file_path("supine", "urdf.bathing", "bathing task").read_text()
    cases = {
        "band_n = [2.0, 10.0]": ("band_n = [10.0, 2.0]", "band_n"),
        "spacing_m = 0.03": ("spacing_mm = 30.0", "spacing_m"),
        "flange_to_pad_m = 0.14": ("flange_to_pad_m = 0.012", "flange_to_pad_m"),
    }
    for old, (new, key) in cases.items():
        text.write_text(original.replace(old, new))
        with pytest.raises(SceneError) as e:
            load_bathing_task(str(text))
        assert key in str(e.value)
    with pytest.raises(SceneError, match="no built-in bathing task"):
        load_bathing_task("prone")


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
    x = supine.rest_state()
    m = supine.model
    pin.updateGeometryPlacements(m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(x))
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for i in np.flatnonzero(reach.reachable)[:6]:
        q = reach.q[i]
        pin.updateGeometryPlacements(
            wiper.model, wiper.data, wiper.geometry, wiper.geometry_data, q
        )
        for a, obj in enumerate(wiper.geometry.geometryObjects):
            Ta = wiper.geometry_data.oMg[a]
            for b, other in enumerate(m.geom_model.geometryObjects):
                if wiper.parts[a] == "pad_link" and m.owners[b].startswith("human_"):
                    continue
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
                assert d > 0.0, (wiper.parts[a], m.owners[b])


def test_a_pad_pushed_into_the_bed_is_a_collision(wiper, supine, targets, reach) -> None:
    """The first reachable pose, moved 5 cm down into the bed by IK: the bed is named."""
    i = int(np.flatnonzero(reach.reachable)[0])
    pose = wiper.pad_pose(reach.q[i]).homogeneous
    bed_top = next(o for o in supine.scene.obstacles if o.name == "bed")
    down = pose.copy()
    down[2, 3] = bed_top.pose.xyz_m[2] + 0.5 * bed_top.size_m[2] - 0.05
    sol = wiper.ik.nearest(down, reach.q[i])
    assert sol is not None
    hits = wiper.collisions(sol.q, supine.model, supine.rest_state())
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
