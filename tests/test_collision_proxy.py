"""The collision proxy is conservative against coal, and its primitives are exact."""

from __future__ import annotations

import numpy as np
import pytest

from planners.batched_kinematics import BatchedKinematics
from planners.collision_proxy import CollisionProxy, fit_capsule, segment_distance
from toolkit import CoupledSystem


def proxy_of(system: CoupledSystem) -> CollisionProxy:
    return CollisionProxy(system.model, BatchedKinematics(system.model))


def brute_segment_distance(p1, q1, p2, q2, n=801):
    s = np.linspace(0.0, 1.0, n)
    a = p1 + s[:, None] * (q1 - p1)
    b = p2 + s[:, None] * (q2 - p2)
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=-1)))


def test_segment_distance_matches_brute_force():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(25, 4, 3))
    P[0, 1] = P[0, 0]  # a point and a segment
    P[1, 3] = P[1, 2]
    P[2, 2:] = P[2, :2] + np.array([0.0, 0.0, 1.0])  # parallel segments
    d = segment_distance(P[:, 0], P[:, 1], P[:, 2], P[:, 3])
    for k in range(len(P)):
        assert -1e-12 <= brute_segment_distance(*P[k]) - d[k] < 1e-2


def test_fitted_capsule_covers_its_points():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(300, 3)) * np.array([0.3, 0.05, 0.02])
    a, b, r = fit_capsule(pts)
    ab = b - a
    t = np.clip((pts - a) @ ab / (ab @ ab), 0.0, 1.0)
    assert np.all(np.linalg.norm(pts - (a + t[:, None] * ab), axis=1) <= r)


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_proxy_never_exceeds_coal_distance(scene, request):
    system: CoupledSystem = request.getfixturevalue(scene)
    m = system.model
    proxy = proxy_of(system)
    rng = np.random.default_rng(2)
    rest = system.rest_state()
    X = np.concatenate(
        [
            rest[None],
            rest + rng.normal(0.0, 0.2, (10, 10)),
            rng.uniform(m.x_lower, m.x_upper, (15, 10)),
        ]
    )
    D = proxy.pair_distances(X)
    slack = []
    for i, x in enumerate(X):
        true = m.distances(x)
        free = true > 1e-6  # coal's penetration depths of meshes are not comparable
        assert np.all(D[i][free] <= true[free] + 1e-9)
        slack.append(true[free] - D[i][free])
    assert np.median(np.concatenate(slack)) < 0.03  # and it is not uselessly loose


def test_cutoff_is_exact_below_and_a_lower_bound_above(supine):
    proxy = proxy_of(supine)
    rng = np.random.default_rng(3)
    X = supine.rest_state() + rng.normal(0.0, 0.3, (200, 10))
    exact = proxy.pair_distances(X)
    cut = proxy.pair_distances(X, cutoff_m=0.1)
    near = cut < 0.1
    assert np.abs(cut[near] - exact[near]).max() < 1e-12
    assert np.all(cut <= exact + 1e-12)
    assert np.all(cut[~near] >= 0.1)
    assert np.allclose(proxy.clearance(X), exact.min(axis=1))


def test_mount_pairs_can_be_left_out(seated):
    proxy = proxy_of(seated)
    keep = proxy.pairs_without("mount")
    names = [str(seated.model.pairs[k]) for k in keep]
    assert names and not any("mobile_base" in n for n in names)
    assert len(keep) < len(seated.model.pairs)
