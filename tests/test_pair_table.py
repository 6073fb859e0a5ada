"""The tabulated two-joint pair bounds and the witness bounds against coal's own answers."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from toolkit import ArgumentError
from toolkit.batched_validity import BAND_M, batched_validity
from toolkit.geometry import pair_table
from toolkit.geometry.pair_table import TWO_PI, build_pair_table, tabulable


def _coal_distance(model, x: np.ndarray, pair: int) -> float:
    m = model
    pin.updateGeometryPlacements(m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(x))
    return pin.computeDistance(m.geom_model, m.geom_data, pair).min_distance


def system_margin(system) -> float:
    return system.scene.tolerances.collision_margin_m


def _worst_states(table, rng: np.random.Generator, n: int) -> np.ndarray:
    """States whose two angles sit at the middle of grid cells (where the bound is loosest),
    at nodes, and anywhere, over more than a whole turn; the other angles random."""
    X = np.column_stack([rng.uniform(-np.pi, np.pi, (n, 6)), rng.uniform(-1.0, 1.0, (n, 4))])
    for k, column in enumerate(table.columns):
        size = table.distance_m.shape[k]
        node = rng.integers(-size, 2 * size, n)
        offset = rng.choice([0.5, 0.0, 0.499], n) * rng.choice([-1.0, 1.0], n)
        offset[: n // 4] = rng.uniform(-0.5, 0.5, n // 4)
        X[:, column] = (node + offset) * TWO_PI / size
    return X


def test_the_robot_pairs_the_capsules_cannot_clear_are_tabulated(supine):
    bv = batched_validity(supine)
    cs = supine.model.collision_set
    names = {frozenset(cs.names(cs.pairs[t.pair])) for t in bv.tables}
    expected = [("base_link", "upper_arm_link"), ("forearm_link", "wrist_2_link")]
    expected.append(("wrist_1_link", "wrist_3_link"))
    assert {frozenset(p) for p in expected} <= names
    assert all(tabulable(supine.model, t.pair) for t in bv.tables)


def test_table_bound_never_exceeds_coal_distance(supine):
    """At cell middles (the loosest), at nodes and anywhere, and near the smallest tabulated
    distance (near contact): the bound is below coal's distance, and within twice the slack."""
    bv = batched_validity(supine)
    rng = np.random.default_rng(11)
    for table in bv.tables:
        X = _worst_states(table, rng, 60)
        a, b = np.unravel_index(
            np.argsort(table.distance_m, axis=None)[:20], table.distance_m.shape
        )
        near = X[:20].copy()  # around the nodes nearest contact
        near[:, table.columns[0]] = (
            (a + rng.uniform(-0.5, 0.5, 20)) * TWO_PI / table.distance_m.shape[0]
        )
        near[:, table.columns[1]] = (
            (b + rng.uniform(-0.5, 0.5, 20)) * TWO_PI / table.distance_m.shape[1]
        )
        X = np.concatenate([X, near])
        coal = np.array([_coal_distance(supine.model, x, table.pair) for x in X])
        bound = table.lower_bound(X)
        assert (bound <= coal + 1e-6).all()
        slack = np.pi * sum(
            L / n for L, n in zip(table.lever_m, table.distance_m.shape, strict=True)
        )
        assert (coal - bound <= 2.0 * slack + 1e-6).all()  # node to state and back
        # and it does its job: it clears most states, the worst placed ones included
        assert np.mean(bound > system_margin(supine) + BAND_M) > 0.5


def test_levers_bound_the_change_of_coal_distance(supine):
    """An independent check of the Lipschitz constants: coal's distance changes by at most
    ``L_k |dq_k|`` when one of the two angles moves alone."""
    bv = batched_validity(supine)
    rng = np.random.default_rng(5)
    for table in bv.tables:
        for k, column in enumerate(table.columns):
            X = rng.uniform(-np.pi, np.pi, (25, 10))
            dq = rng.uniform(-0.3, 0.3, 25)
            Y = X.copy()
            Y[:, column] += dq
            change = [
                abs(
                    _coal_distance(supine.model, x, table.pair)
                    - _coal_distance(supine.model, y, table.pair)
                )
                for x, y in zip(X, Y, strict=True)
            ]
            assert (np.array(change) <= table.lever_m[k] * np.abs(dq) + 1e-6).all()


def test_table_values_are_coal_distances_at_the_nodes(supine, tmp_path, monkeypatch):
    """A small table built afresh (no cache) holds coal's distance at each node; stored on
    disk it is read back equal, and a damaged file or one with wrong values is built again."""
    monkeypatch.setenv(pair_table.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(pair_table, "_BUILT", {})
    model = supine.model
    k = batched_validity(supine).tables[0].pair
    table = build_pair_table(model, k, nodes=64)
    files = list(tmp_path.glob("pair-table-*.npy"))
    assert len(files) == 1
    rng = np.random.default_rng(2)
    for _ in range(12):
        a, b = (int(rng.integers(n)) for n in table.distance_m.shape)
        x = rng.uniform(-1.0, 1.0, 10)
        x[table.columns[0]] = a * TWO_PI / table.distance_m.shape[0]
        x[table.columns[1]] = b * TWO_PI / table.distance_m.shape[1]
        assert abs(table.distance_m[a, b] - _coal_distance(model, x, k)) < 1e-6
    monkeypatch.setattr(pair_table, "_BUILT", {})
    again = build_pair_table(model, k, nodes=64)
    np.testing.assert_array_equal(again.distance_m, table.distance_m)
    files[0].write_bytes(b"not a table")
    monkeypatch.setattr(pair_table, "_BUILT", {})
    rebuilt = build_pair_table(model, k, nodes=64)
    np.testing.assert_array_equal(rebuilt.distance_m, table.distance_m)
    # a well-formed file with wrong values (every distance 1 m farther) is not trusted either
    np.save(files[0], table.distance_m + 1.0)
    monkeypatch.setattr(pair_table, "_BUILT", {})
    rebuilt = build_pair_table(model, k, nodes=64)
    np.testing.assert_array_equal(rebuilt.distance_m, table.distance_m)
    with pytest.raises(ArgumentError, match="not two meshes"):
        build_pair_table(model, next(p for p in range(len(model.pairs)) if not tabulable(model, p)))


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_a_witness_proves_only_collisions_coal_finds(scene, request):
    """Wherever a body's points reach into an obstacle's margin, coal's test collides (and the
    witness bound is never below coal's distance when coal's is positive)."""
    system = request.getfixturevalue(scene)
    m = system.model
    bv = batched_validity(system)
    rng = np.random.default_rng(8)
    X = rng.uniform(m.x_lower, m.x_upper, (120, 10))
    poses = bv.distances.poses(X)
    margin = system.scene.tolerances.collision_margin_m
    proved = 0
    for k in bv.distances.witness_pairs:
        upper = bv.distances.witness_distance(poses, k, np.arange(len(X)))
        for i in np.flatnonzero(np.isfinite(upper)):
            pin.updateGeometryPlacements(
                m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(X[i])
            )
            d = pin.computeDistance(m.geom_model, m.geom_data, int(k)).min_distance
            assert d <= upper[i] + 1e-5 or upper[i] < 0.0  # coal: GJK to ~1e-6 m
            if upper[i] < margin - BAND_M:
                proved += 1
                assert pin.computeCollision(m.geom_model, m.geom_data, int(k))
    assert proved > 20
