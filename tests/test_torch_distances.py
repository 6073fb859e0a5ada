"""PyTorch geometry backend: distances near contact against coal, and their gradients."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from toolkit import CoupledSystem
from toolkit.geometry.collision_set import cylinder_points, farthest_points
from toolkit.geometry.ops import torch_ops
from toolkit.geometry.primitives import signed_distance
from toolkit.geometry.torch_distances import TorchDistances
from toolkit.geometry.torch_kinematics import TorchKinematics


def _shape(system: CoupledSystem, name: str) -> str:
    return next(b.shape for b in system.model.collision_set.bodies if b.name == name)


def _states(system: CoupledSystem, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(system.model.x_lower, system.model.x_upper, (n, 10))


@pytest.fixture(scope="module", params=["supine", "seated"])
def setup(request):
    system: CoupledSystem = request.getfixturevalue(request.param)
    m = system.model
    return (
        system,
        TorchKinematics.from_tree(m.tree),
        TorchDistances.from_collision_set(m.collision_set),
    )


def test_gripper_against_solids_over_many_states(setup):
    """The gripper's cylinder against every box (a solid-solid pair, from points on it)."""
    system, kin, dist = setup
    pairs = [
        k
        for k, p in enumerate(system.model.pairs)
        if {_shape(system, p.first), _shape(system, p.second)} == {"cylinder", "box"}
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
    pts = torch.as_tensor(cylinder_points(r, h))
    assert pts.shape == (128, 3)
    # the box's edge (its local x = z = -0.1 m) runs along y through (r - 1 cm, *, 0); the box
    # is turned 45 degrees about y, so the edge points into the cylinder's side
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    R = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]], dtype=torch.float64)
    half = torch.tensor([0.1, 0.2, 0.1], dtype=torch.float64)
    edge = torch.tensor([r - 0.01, 0.0, 0.0], dtype=torch.float64)
    centre = edge - R @ torch.tensor([-0.1, 0.0, -0.1], dtype=torch.float64)
    q = (pts - centre) @ R  # R^T (p - centre), as rows
    sdf = signed_distance("box", (q[:, 0], q[:, 1], q[:, 2]), half, torch_ops())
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
        kinds = {_shape(system, pair.first), _shape(system, pair.second)}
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


def test_farthest_points_keep_the_extremes():
    pts = np.random.default_rng(3).normal(size=(500, 3))
    sub = farthest_points(pts, 20)
    assert sub.shape == (20, 3)
    far = pts[np.argmax(np.linalg.norm(pts - pts.mean(axis=0), axis=1))]
    assert np.any(np.all(sub == far, axis=1))
    assert len(farthest_points(pts, 1000)) == 500
