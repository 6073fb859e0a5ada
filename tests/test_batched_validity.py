"""The batched validity test against the one-state test, on random and near-contact states."""

from __future__ import annotations

import numpy as np
import pytest

from eval.bench.validity import manifold_states as bench_states
from toolkit import ArgumentError, CoupledSystem, StateError
from toolkit.batched_validity import BAND_M, BatchedValidity, batched_validity


def manifold_states(system: CoupledSystem, n: int, seed: int) -> np.ndarray:
    """The benchmark's states (uniform arm angles, the analytic projector on a random branch)."""
    return bench_states(system, n, np.random.default_rng(seed))


@pytest.fixture(scope="module", params=["supine", "seated"])
def scene(request) -> tuple[CoupledSystem, BatchedValidity]:
    system = request.getfixturevalue(request.param)
    return system, batched_validity(system)


def test_agrees_with_the_one_state_test_on_random_states(scene):
    system, bv = scene
    m = system.model
    rng = np.random.default_rng(7)
    X = np.concatenate(
        [
            manifold_states(system, 150, 1),
            rng.uniform(m.x_lower, m.x_upper, (60, 10)),  # mostly off the manifold
            manifold_states(system, 30, 2) + rng.normal(0.0, 3e-4, (30, 10)),  # near tolerance
            rng.uniform(m.x_lower - 0.5, m.x_upper + 0.5, (30, 10)),  # limits and ROM
        ]
    )
    res = bv.check(X)
    ref = [system.validity.is_valid(x) for x in X]
    assert [r.reason for r in ref] == list(res.reason)
    np.testing.assert_array_equal(res.valid, [r.valid for r in ref])
    ok = ~np.isnan(res.contact_pos_m)
    np.testing.assert_array_equal(ok, [not np.isnan(r.contact_pos_m) for r in ref])
    for name in ("contact_pos_m", "contact_rot_rad"):
        one = np.array([getattr(r, name) for r in ref])
        np.testing.assert_allclose(getattr(res, name)[ok], one[ok], rtol=0, atol=1e-12)
    counts = res.counts()
    assert counts["ok"] > 0 and counts["collision"] > 0 and counts["contact_residual"] > 0
    assert counts["robot_limits"] + counts["human_rom"] > 0
    assert res.coal_pairs > 0  # some pairs were left to coal ...
    assert res.coal_pairs < 0.5 * counts["ok"] * bv.pair_count  # ... most were not


def test_a_test_rebound_to_a_moved_grasp_agrees_with_the_one_state_test(supine):
    """The cuff 8 mm nearer the elbow: the supine test rebound to that system (its bounds,
    tables and witnesses shared) answers as the moved system's own one-state test does, on its
    manifold and near it; and a system of other collision bodies is refused."""
    import dataclasses

    from toolkit import ArgumentError
    from toolkit.batched_validity import share_batched_validity

    scene = supine.scene
    grasp = dataclasses.replace(
        scene.grasp, distance_from_elbow_m=scene.grasp.distance_from_elbow_m - 0.008
    )
    moved = CoupledSystem(dataclasses.replace(scene, grasp=grasp))
    moved.model.__dict__["collision_set"] = supine.model.collision_set
    share_batched_validity(supine, moved)
    rebound = batched_validity(moved)
    assert rebound is not batched_validity(supine)
    assert rebound.tables is batched_validity(supine).tables
    rng = np.random.default_rng(3)
    on = manifold_states(moved, 80, 4)
    m = moved.model
    X = np.concatenate(
        [on, on[:30] + rng.normal(0.0, 3e-4, (30, 10)), rng.uniform(m.x_lower, m.x_upper, (30, 10))]
    )
    res = rebound.check(X)
    ref = [moved.validity.is_valid(x) for x in X]
    assert list(res.reason) == [r.reason for r in ref]
    assert res.counts()["ok"] > 0 and res.counts()["contact_residual"] > 0
    # the supine grasp's states are off the moved manifold: the residual is the moved one's
    assert not rebound.check(manifold_states(supine, 20, 5)).valid.any()
    with pytest.raises(ArgumentError):
        batched_validity(supine).rebound(CoupledSystem(scene))  # its own collision set


def _boundary(system: CoupledSystem, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Bisect the segment a (free) -> b (colliding) to the collision boundary, in t."""
    lo, hi = 0.0, 1.0
    for _ in range(30):
        t = 0.5 * (lo + hi)
        if system.model.first_collision(a + t * (b - a)) is None:
            lo = t
        else:
            hi = t
    return lo, hi


def test_agrees_on_constructed_near_contact_states(scene):
    """States at about the margin +- 1e-5 .. 1e-3 m of the first pair to touch along segments
    from free to colliding states: both the bounds' and coal's decisions are exercised, on
    mesh-mesh, mesh-primitive and round pairs."""
    system, bv = scene
    m = system.model
    rng = np.random.default_rng(3)
    X = manifold_states(system, 200, 5)
    coll = bv.collides(X)
    free, hit = X[~coll], X[coll]
    states, kinds, d = [], set(), []
    cs = m.collision_set
    arm_pairs = {str(m.pairs[k]) for k in m.human_environment_pairs}
    ends = [hit[rng.integers(len(hit))] for _ in range(24)]
    while len(ends) < 36:  # and the arm into the body or furniture (pairs with tight bounds)
        b = free[len(ends) % len(free)].copy()
        b[6:] = rng.uniform(m.x_lower[6:], m.x_upper[6:])
        if str(m.first_collision(b)) in arm_pairs:
            ends.append(b)
    for i, b in enumerate(ends):
        a = free[i % len(free)]
        lo, hi = _boundary(system, a, b)
        k = int(np.argmin(m.distances(a + hi * (b - a))))  # the pair touching
        spec = cs.pairs[k]
        kinds.add(tuple(sorted(cs.bodies[j].shape == "mesh" for j in (spec.first, spec.second))))
        for dt in (1e-6, 1e-5, 1e-4, 1e-3, 3e-3):  # the distance moves ~0.1-1 m per unit t
            for x in (a + max(lo - dt, 0.0) * (b - a), a + min(hi + dt, 1.0) * (b - a)):
                states.append(x)
                d.append(m.distances(x, [k])[0])
    states, d = np.array(states), np.array(d)
    margin = system.scene.tolerances.collision_margin_m
    # coal's distances are exact to ~1e-6 m; leave out the states closer than that to the margin
    keep = np.abs(d - margin) > 1e-5
    ref = np.array([m.first_collision(x) is not None for x in states])
    np.testing.assert_array_equal(bv.collides(states)[keep], ref[keep])
    near = np.abs(d - margin) < BAND_M
    assert near[keep].sum() >= 10 and (~near[keep]).sum() >= 10
    assert len(kinds) >= 2  # the boundary was met on pairs of different kinds


def test_min_distance_matches_the_one_state_value(supine):
    bv = batched_validity(supine)
    X = manifold_states(supine, 25, 9)
    m = supine.model
    ref = np.array([m.min_distance(x)[0] for x in X])
    got = bv.min_distance(X)
    # coal's penetration depths of primitives move by ~1e-6 m with its earlier calls
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-6)
    assert (ref < 0).any() and (ref > 0).any()
    # the pair named is at that distance (by the one-state distance of that pair alone)
    d, k = bv.closest_pairs(X)
    np.testing.assert_allclose(d, got, rtol=0, atol=2e-6)
    at = np.array([m.distances(x, np.array([i]))[0] for x, i in zip(X, k, strict=True)])
    np.testing.assert_allclose(at, ref, rtol=0, atol=2e-6)


def test_near_pairs_are_every_pair_nearer_than_the_distance_and_the_smallest(supine):
    """Against every pair's one-state distance: the same pairs nearer than the distance, their
    distances, and the smallest of all; a bad distance or batch is typed."""
    bv = batched_validity(supine)
    m = supine.model
    seen, penetrations = 0, 0
    for x in manifold_states(supine, 20, 10):
        ref = m.distances(x)
        penetrations += ref.min() < 0
        for within in (0.03, 0.1):
            got = bv.near_pairs(x, within)
            np.testing.assert_array_equal(got.pair_indices, np.flatnonzero(ref < within))
            np.testing.assert_allclose(got.distances_m, ref[got.pair_indices], rtol=0, atol=2e-6)
            assert got.min_distance_m == pytest.approx(ref.min(), abs=2e-6)
            seen += len(got.pair_indices)
    assert seen > 0 and penetrations > 0  # some pairs were near, some states penetrate
    for bad in (0.0, -1.0, float("nan"), "3 cm"):
        with pytest.raises(ArgumentError):
            bv.near_pairs(np.zeros(10), bad)
    with pytest.raises(StateError):
        bv.near_pairs(np.zeros((2, 10)), 0.03)


def test_every_mesh_triangle_lies_in_one_bounding_capsule(supine):
    """The conservative model: each triangle's three vertices in one capsule of its body (so
    the capsules contain every triangle, and every vertex)."""
    import coal

    m = supine.model
    for gid, obj in enumerate(m.geom_model.geometryObjects):
        g = obj.geometry
        if not isinstance(g, coal.BVHModelBase):
            continue
        body = m.collision_set.bodies[gid]
        M = np.array(obj.placement.homogeneous)
        V = np.asarray(g.vertices()) @ M[:3, :3].T + M[:3, 3]
        T = np.array([[g.tri_indices(i)[k] for k in range(3)] for i in range(g.num_tris)])
        inside = np.zeros(len(T), dtype=bool)
        for a, b, r in body.capsules:
            ab = b - a
            t = np.clip((V - a) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
            near = np.linalg.norm(V - (a + t[:, None] * ab), axis=1) <= r
            inside |= near[T].all(axis=1)
        assert inside.all(), body.name


def test_rejects_bad_input(supine):
    bv = batched_validity(supine)
    with pytest.raises(StateError, match="shape"):
        bv.check(np.zeros((3, 9)))
    with pytest.raises(StateError, match="row 1"):
        bv.check(np.array([np.zeros(10), np.full(10, np.nan)]))
    assert batched_validity(supine) is bv
    assert len(bv.check(np.zeros((0, 10)))) == 0


def test_certification_in_a_batch_equals_the_one_state_certification(seated):
    """`certify_path` checks a path in one batch; with a `MemoizedValidity` it checks waypoint
    by waypoint: the two certifications are equal, field by field."""
    from planners import certify_path
    from toolkit.validity import MemoizedValidity

    X = manifold_states(seated, 60, 4)
    valid = batched_validity(seated).check(X).valid
    limits = X[:5].copy()
    limits[2, 7] = seated.model.x_upper[7] + 0.1
    for path in (X[valid][:20], X[:30], limits, X[valid][:1]):
        batched = certify_path(seated, path)
        one = certify_path(seated, path, validity=MemoizedValidity(seated.validity))
        assert batched == one
    assert certify_path(seated, X[valid][:1]).ok
    assert "waypoint 2: human_rom" in certify_path(seated, limits).reason
