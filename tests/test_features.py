"""The checker's scene features: scaling, and a distance checker that trains and reloads."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from learn import LearnedChecker, TrainConfig, load_checkpoint, save_checkpoint, train
from learn.features import DISTANCE_SCALES_M, distance_feature_count, distance_features
from toolkit import CheckpointError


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


def test_distance_checker_trains_reloads_and_keeps_its_scene(small_data, tmp_path):
    result = train(small_data, TrainConfig(epochs=30, features="distance"), progress=False)
    assert result.loss_history[-1] < 0.5 * result.loss_history[0]
    path = save_checkpoint(result, tmp_path / "d.pt")
    back = load_checkpoint(path)
    a, ra = result.net.predict(small_data.x)
    b, rb = back.net.predict(small_data.x)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)
    with pytest.raises(CheckpointError, match="scene"):
        LearnedChecker(path, "f1", scene="supine")
    raw = torch.load(path, weights_only=True)
    del raw["state_dict"]["distances.points"]
    torch.save(raw, tmp_path / "broken.pt")
    with pytest.raises(CheckpointError, match="does not match"):
        load_checkpoint(tmp_path / "broken.pt")


def test_capsule_distances_are_the_batched_tests_bounds(seated):
    """The ``capsule`` features' distances equal `NumpyDistances.pair_distances` on their pairs
    (float32 points: to 1e-6 m), so they never read above coal's."""
    from learn.features import capsule_distances, informative_pairs
    from toolkit.geometry import NumpyDistances
    from toolkit.geometry.torch_kinematics import TorchKinematics

    m = seated.model
    nd = NumpyDistances.from_model(m)
    X = seated.rest_state() + np.random.default_rng(2).normal(0.0, 0.4, (200, 10))
    pairs = informative_pairs(nd, X, 12)
    assert len(pairs) == 12 == len(set(pairs))
    kinds = {cs.kind for cs in (m.collision_set.pairs[k] for k in pairs)}
    assert kinds == {"points", "segments"}
    with torch.no_grad():
        got = capsule_distances(nd, pairs)(
            TorchKinematics.from_tree(m.tree).poses(torch.as_tensor(X))
        )
    ref = nd.pair_distances(X)[:, pairs]
    np.testing.assert_allclose(got.numpy(), ref, rtol=0, atol=1e-6)
    coal = np.array([m.distances(x, pairs) for x in X[:20]])
    free = coal > 1e-3
    assert np.all(got.numpy()[:20][free] <= coal[free] + 1e-6)


def test_capsule_checker_trains_and_reloads(small_data, tmp_path):
    result = train(
        small_data, TrainConfig(epochs=20, features="capsule", hidden=(32, 32)), progress=False
    )
    path = save_checkpoint(result, tmp_path / "c.pt")
    back = load_checkpoint(path)
    np.testing.assert_array_equal(
        result.net.probability(small_data.x), back.net.probability(small_data.x)
    )
    np.testing.assert_allclose(
        back.net.probability(small_data.x), back.net.predict(small_data.x)[0], atol=1e-6
    )
    assert back.net.distances.pairs < len(small_data.x)  # a subset of the pairs
