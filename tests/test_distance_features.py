"""The checker's collision-distance features against coal's distances, and their gradients."""

from __future__ import annotations

import copy

import coal
import numpy as np
import pytest
import torch

from learn import LearnedChecker, TrainConfig, load_checkpoint, save_checkpoint, train
from learn.distance_features import (
    _BOX,
    DISTANCE_SCALES_M,
    DistanceFeatures,
    _cylinder_points,
    _signed_distance,
    distance_feature_count,
    distance_features,
    farthest_points,
)
from learn.torch_kinematics import TorchKinematics
from learn.train import predict
from toolkit import CheckpointError


def _kind(system, name: str) -> str:
    gid = next(g for g, owner in system.model.owners.items() if owner == name)
    obj = system.model.geom_model.geometryObjects[gid]
    if isinstance(obj.geometry, coal.BVHModelBase):
        return "mesh"
    return type(obj.geometry).__name__.lower()


def _states(system, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(system.model.x_lower, system.model.x_upper, (n, 10))


@pytest.fixture(scope="module", params=["supine", "seated"])
def setup(request):
    from toolkit import CoupledSystem

    system = CoupledSystem(request.param)
    kin = TorchKinematics.from_model(system.model)
    return system, kin, DistanceFeatures.from_model(system.model)


def test_distances_bracket_coal_per_pair_kind(setup):
    """Points on a body's surface are never nearer than the body (feature >= coal); round
    pairs are exact; mesh pairs use bounding capsules (feature <= coal)."""
    system, kin, dist = setup
    X = _states(system, 40, 7)
    with torch.no_grad():
        D = dist(kin.poses(torch.as_tensor(X))).numpy()
    C = np.array([system.model.distances(x) for x in X])
    assert D.shape == C.shape == (40, len(system.model.pairs))
    seen = set()
    for k, pair in enumerate(system.model.pairs):
        kinds = {_kind(system, pair.first), _kind(system, pair.second)}
        free = C[:, k] > 1e-3
        d, c = D[free, k], C[free, k]
        if kinds == {"mesh"}:  # bounding capsules: low by their slack (at most 12 cm here)
            key, low, high = "mesh-mesh", -0.15, 1e-6
        elif "mesh" in kinds:
            key, low, high = "mesh-primitive", -1e-5, 0.03
        elif kinds <= {"capsule", "sphere"}:
            key, low, high = "round-round", -1e-6, 1e-6
        elif kinds & {"capsule", "sphere"}:
            key, low, high = "round-solid", -1e-5, 2e-3
        else:  # the gripper's cylinder against a box: points on its rims
            key, low, high = "solid-solid", -1e-5, 6e-3
        seen.add(key)
        assert np.all(d - c >= low), (pair, (d - c).min())
        assert np.all(d - c <= high), (pair, (d - c).max())
    assert {"mesh-mesh", "mesh-primitive", "round-round", "round-solid", "solid-solid"} <= seen


def test_gripper_against_solids_over_many_states(setup):
    """The gripper's cylinder against every box (a solid-solid pair, from points on it)."""
    system, kin, dist = setup
    pairs = [
        k
        for k, p in enumerate(system.model.pairs)
        if {_kind(system, p.first), _kind(system, p.second)} == {"cylinder", "box"}
    ]
    assert pairs
    X = _states(system, 2000, 10)
    with torch.no_grad():
        D = dist(kin.poses(torch.as_tensor(X))).numpy()[:, pairs]
    C = np.array([system.model.distances(x, np.array(pairs)) for x in X])
    free, hit = C > 1e-3, C < -3e-3
    assert hit.any() and free.any()
    assert np.all(D[free] - C[free] >= -1e-5) and np.all(D[free] - C[free] <= 6e-3)
    assert np.all(D[hit] < 0.0)  # every overlap deeper than 3 mm is seen


def test_cylinder_points_see_a_box_edge_across_its_side():
    """A box edge 1 cm into the middle of a cylinder's side, away from both rims, overlaps."""
    r, h = 0.035, 0.0585
    pts = torch.as_tensor(_cylinder_points(r, h))
    assert pts.shape == (128, 3)
    # the box's edge (its local x = z = -0.1 m) runs along y through (r - 1 cm, *, 0); the box
    # is turned 45 degrees about y, so the edge points into the cylinder's side
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    R = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)
    half = torch.tensor([0.1, 0.2, 0.1], dtype=torch.float64)
    edge = torch.tensor([r - 0.01, 0.0, 0.0], dtype=torch.float64)
    centre = edge - R @ torch.tensor([-0.1, 0.0, -0.1], dtype=torch.float64)
    sdf = _signed_distance(_BOX, (pts - centre) @ R, half)  # R^T (p - centre), as rows
    assert float(sdf.min()) == pytest.approx(-0.01 / np.sqrt(2), abs=2e-3)  # a side point
    assert float(sdf[:56].min()) > 0.01  # the rims alone would miss it


def test_distances_are_negative_where_primitives_overlap(setup):
    """Overlapping primitive pairs (arm capsules against furniture and body) come out <= 1 mm."""
    system, kin, dist = setup
    X = _states(system, 300, 8)
    with torch.no_grad():
        D = dist(kin.poses(torch.as_tensor(X))).numpy()
    checked = 0
    for k, pair in enumerate(system.model.pairs):
        kinds = {_kind(system, pair.first), _kind(system, pair.second)}
        if "mesh" in kinds:
            continue
        for i in range(len(X)):
            c = system.model.distances(X[i], np.array([k]))[0]
            if c < -1e-3:
                assert D[i, k] < 1e-3, (pair, c, D[i, k])
                checked += 1
    assert checked > 0


def test_distance_gradients_match_finite_differences(setup):
    system, kin, dist = setup
    dist = copy.deepcopy(dist)
    dist.point_dtype = torch.float64
    X = _states(system, 3, 9)
    for x in X:
        xt = torch.as_tensor(x[None]).requires_grad_(True)
        jac = torch.autograd.functional.jacobian(lambda v: dist(kin.poses(v))[0], xt)[:, 0]
        h = 1e-6
        fd = np.zeros((len(system.model.pairs), 10))
        for j in range(10):
            e = np.zeros(10)
            e[j] = h
            with torch.no_grad():
                up = dist(kin.poses(torch.as_tensor((x + e)[None])))[0].numpy()
                dn = dist(kin.poses(torch.as_tensor((x - e)[None])))[0].numpy()
            fd[:, j] = (up - dn) / (2 * h)
        np.testing.assert_allclose(jac.numpy(), fd, atol=1e-5)


def test_feature_scaling_and_width():
    d = torch.tensor([[-1.0, 0.0, 0.002, 1.0]])
    f = distance_features(d)
    assert f.shape == (1, distance_feature_count(4)) == (1, 3 * 5)
    assert f.abs().max() <= 1.0 + 1e-6
    for s, (low, high) in enumerate(DISTANCE_SCALES_M):
        block = f[0, 5 * s : 5 * s + 5]
        assert float(block[0]) == pytest.approx(-1.0) and float(block[3]) == pytest.approx(1.0)
        assert block[4] == block[0]  # the minimum over pairs
        expect = (0.002 - (low + high) / 2) / ((high - low) / 2)
        assert float(block[2]) == pytest.approx(min(1.0, max(-1.0, expect)))


def test_farthest_points_keep_the_extremes():
    pts = np.random.default_rng(3).normal(size=(500, 3))
    sub = farthest_points(pts, 20)
    assert sub.shape == (20, 3)
    far = pts[np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1))]
    assert np.any(np.all(sub == far, axis=1))
    assert len(farthest_points(pts, 1000)) == 500


def test_distance_checker_trains_reloads_and_keeps_its_scene(small_data, tmp_path):
    result = train(small_data, TrainConfig(epochs=30, features="distance"), progress=False)
    assert result.loss_history[-1] < 0.5 * result.loss_history[0]
    path = save_checkpoint(result, tmp_path / "d.pt")
    back = load_checkpoint(path)
    a, ra = predict(result.net, small_data.x)
    b, rb = predict(back.net, small_data.x)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)
    with pytest.raises(CheckpointError, match="scene"):
        LearnedChecker(path, "f1", scene="supine")
    raw = torch.load(path, weights_only=True)
    del raw["state_dict"]["distances.points"]
    torch.save(raw, tmp_path / "broken.pt")
    with pytest.raises(CheckpointError, match="does not match"):
        load_checkpoint(tmp_path / "broken.pt")
