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
