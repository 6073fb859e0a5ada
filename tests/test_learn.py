"""Learned checker: labels, normalisation, training, checkpoints, thresholds, planner modes."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import torch

from learn import (
    Dataset,
    DatasetConfig,
    LearnedChecker,
    TrainConfig,
    auroc,
    generate_dataset,
    load_checkpoint,
    rates,
    recall_threshold,
    save_checkpoint,
    sweep_f1_threshold,
    train,
)
from learn.model import Normalizer
from learn.onpolicy import OnPolicyConfig, harvest
from planners import CRRTConnectOptions, certify_path, plan, sample_goal
from toolkit import CheckpointError, DatasetError
from toolkit.geometry.torch_kinematics import TorchKinematics


@pytest.fixture(scope="module")
def trained(small_data):
    return train(small_data, TrainConfig(epochs=40, features="contact"), progress=False)


def test_dataset_composition_and_labels_agree_with_the_analytical_checker(small_data, seated):
    assert len(small_data) == 360
    counts = {s: int((small_data.source == s).sum()) for s in np.unique(small_data.source)}
    assert counts == {
        "projected": 60,
        "failed_projection": 60,
        "hard_negative": 120,
        "uniform": 120,
    }
    assert small_data.valid[small_data.source == "projected"].all()
    assert not small_data.valid[small_data.source != "projected"].any()
    rng = np.random.default_rng(0)
    for i in rng.choice(len(small_data), 60, replace=False):
        x = small_data.x[i]
        assert seated.validity.is_valid(x).valid == small_data.valid[i]
        err = seated.constraint.error(x)
        assert err.pos_m == pytest.approx(small_data.residual_pos_m[i], abs=1e-12)
        assert err.rot_rad == pytest.approx(small_data.residual_rot_rad[i], abs=1e-12)
    for name in ("handshake", "analytic"):
        st = small_data.stats[name]
        failures = st["not_converged"] + st["unreachable"] + st["robot_limits"]
        valid = int(((small_data.source == "projected") & (small_data.projector == name)).sum())
        # every attempt ends valid (a positive), state-invalid, or failed for a reason
        assert valid > 0 and st["attempts"] == valid + st["state_invalid"] + failures, (name, st)
    assert small_data.stats["analytic"]["not_converged"] == 0  # closed form: it cannot


def test_dataset_is_reproducible_whatever_the_workers():
    cfg = DatasetConfig(positives=8, negatives=16, chunk_size=4, workers=1)  # two chunks
    a = generate_dataset("supine", cfg, seed=5, progress=False)
    b = generate_dataset("supine", dataclasses.replace(cfg, workers=2), seed=5, progress=False)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.source, b.source)


def test_dataset_round_trips_and_rejects_corrupt_files(small_data, tmp_path):
    path = small_data.save(tmp_path / "d.npz")
    back = Dataset.load(path)
    np.testing.assert_array_equal(back.x, small_data.x)
    np.testing.assert_array_equal(back.valid, small_data.valid)
    assert back.digest() == small_data.digest() and back.scene == "seated"
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError):
        Dataset.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "partial.npz", x=small_data.x)
    with pytest.raises(DatasetError, match="missing"):
        Dataset.load(tmp_path / "partial.npz")


def test_normalisation_round_trips(seated):
    n = Normalizer(seated.model.x_lower, seated.model.x_upper).double()
    x = torch.as_tensor(
        np.random.default_rng(1).uniform(seated.model.x_lower, seated.model.x_upper, (50, 10))
    )
    z = n(x)
    assert z.abs().max() <= 1.0
    torch.testing.assert_close(n.inverse(z), x)
    bounds = torch.as_tensor(np.stack([seated.model.x_lower, seated.model.x_upper]))
    torch.testing.assert_close(
        n(bounds), torch.tensor([[-1.0] * 10, [1.0] * 10], dtype=torch.float64)
    )


def test_torch_kinematics_equals_pinocchio(supine):
    kin = TorchKinematics.from_tree(supine.model.tree)
    X = np.random.default_rng(2).uniform(supine.model.x_lower, supine.model.x_upper, (15, 10))
    _, grasp = kin(torch.as_tensor(X))
    for i, x in enumerate(X):
        T_r = supine.model.transform_grasp_robot_to_world(x).homogeneous
        T_h = supine.model.transform_grasp_human_to_world(x).homogeneous
        np.testing.assert_allclose(grasp[i, 0].numpy(), T_r, atol=1e-12)
        np.testing.assert_allclose(grasp[i, 1].numpy(), T_h, atol=1e-12)


def test_training_lowers_the_loss_and_separates_the_classes(trained):
    assert trained.loss_history[-1] < 0.5 * trained.loss_history[0]
    assert trained.metrics["auroc"] > 0.8
    assert 0.05 <= trained.thresholds["f1"] <= 0.95


def test_checkpoint_reloads_to_identical_predictions(trained, small_data, tmp_path):
    path = save_checkpoint(trained, tmp_path / "c.pt")
    raw = torch.load(path, weights_only=True)  # the safe loader reads it
    assert raw["dataset_sha256"] == small_data.digest()
    back = load_checkpoint(path)
    a, ra = trained.net.predict(small_data.x)
    b, rb = back.net.predict(small_data.x)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ra, rb)
    assert back.thresholds == trained.thresholds and back.scene == "seated"


def test_corrupt_and_mismatched_checkpoints_raise(trained, tmp_path):
    (tmp_path / "bad.pt").write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="no such"):
        load_checkpoint(tmp_path / "missing.pt")
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "other.pt")
    path = save_checkpoint(trained, tmp_path / "c.pt")
    with pytest.raises(CheckpointError, match="scene"):
        LearnedChecker(path, "f1", scene="supine")  # contact features hold seated's kinematics
    with pytest.raises(CheckpointError):
        LearnedChecker(path, "1.5")


def test_auroc_matches_pairwise_definition():
    rng = np.random.default_rng(4)
    scores = np.round(rng.uniform(size=80), 1)  # with ties
    labels = rng.uniform(size=80) < 0.4
    pos, neg = scores[labels], scores[~labels]
    ref = np.mean(
        [1.0 if p > n else 0.5 if p == n else 0.0 for p, n in itertools.product(pos, neg)]
    )
    assert auroc(scores, labels) == pytest.approx(ref)


def test_threshold_sweep_respects_the_fpr_cap():
    rng = np.random.default_rng(5)
    labels = rng.uniform(size=2000) < 0.2
    probs = np.clip(0.35 * labels + rng.normal(0.4, 0.2, 2000), 0, 1)
    best = sweep_f1_threshold(probs, labels, max_fpr=0.1)
    assert best.fpr <= 0.1
    for t in np.round(np.arange(0.05, 0.951, 0.01), 2):  # no feasible threshold has better F1
        r = rates(probs, labels, float(t))
        if r.fpr <= 0.1:
            assert r.f1 <= best.f1 + 1e-12
    rec = recall_threshold(probs, labels, 0.98)
    assert rec.recall >= 0.98


class RecordingChecker:
    """Wraps a checker and records every state it is asked about."""

    def __init__(self, inner: LearnedChecker) -> None:
        self.inner = inner
        self.threshold = inner.threshold
        self.seen: list[np.ndarray] = []

    def probability(self, x: np.ndarray) -> np.ndarray:
        self.seen.extend(np.atleast_2d(x))
        return self.inner.probability(x)


@pytest.mark.parametrize("mode", ["filter", "learned", "bias"])
def test_checker_modes(mode, trained, seated):
    checker = RecordingChecker(LearnedChecker(load_checkpoint_from(trained), "recall"))
    start = seated.rest_state()
    goal = sample_goal(seated, np.random.default_rng(1001))
    r = plan(
        seated,
        start,
        goal,
        seed=0,
        time_limit_s=5.0,
        checker=checker,
        options=CRRTConnectOptions(checker_mode=mode, try_direct=False),
    )
    assert checker.seen, "the checker was never consulted"
    for x in checker.seen:  # projection is mandatory in every mode: nothing off the manifold
        assert seated.constraint.error(x).pos_m < 1e-6
    if mode == "filter":  # ... and in filter mode nothing the analytical test rejected
        assert all(seated.validity.is_valid(x).valid for x in checker.seen)
    if mode == "bias":
        assert "checker_rejected" not in r.stats
    assert r.success, r.reason
    assert certify_path(seated, r.path).ok


def load_checkpoint_from(trained):
    from learn import Checkpoint

    return Checkpoint(
        trained.net,
        trained.thresholds,
        trained.config,
        trained.dataset_sha256,
        trained.metrics,
        {},
        trained.scene,
    )


def test_residual_gradient_matches_finite_differences_and_repair_lowers_prediction(trained, seated):
    import copy

    net64 = copy.deepcopy(trained.net).double()  # exact finite differences need float64
    ckpt = dataclasses.replace(load_checkpoint_from(trained), net=net64)
    checker = LearnedChecker(ckpt, "f1")
    x = seated.rest_state()[None] + np.random.default_rng(6).normal(0, 0.03, (3, 10))
    g = checker.residual_gradient(x)
    eps = 1e-6
    for j in range(10):
        dx = np.zeros(10)
        dx[j] = eps
        f = lambda y: checker.residuals(y)[:, :2].sum(axis=1)  # noqa: E731
        fd = (f(x + dx) - f(x - dx)) / (2 * eps)
        np.testing.assert_allclose(g[:, j], fd, rtol=1e-4, atol=1e-6)
    repaired = checker.repair(x, steps=10)
    before = checker.residuals(x)[:, :2].sum(axis=1)
    after = checker.residuals(repaired)[:, :2].sum(axis=1)
    assert np.all(after <= before)


def test_on_policy_harvest_labels_planner_states(seated):
    data = harvest(
        seated,
        OnPolicyConfig(plans=2, seeds_per_waypoint=1, waypoint_stride=5),
        np.random.default_rng(0),
        progress=False,
    )
    assert len(data) > 0
    way = data.source == "on_policy_waypoint"
    assert data.valid[way].all()  # waypoints of certified plans are valid
    for x, v in zip(data.x[:20], data.valid[:20], strict=True):
        assert seated.validity.is_valid(x).valid == v


def test_checker_refuses_malformed_states_by_name(small_checkpoint):
    checker = LearnedChecker(small_checkpoint, "f1")
    with pytest.raises(ValueError, match=r"shape \(N, 10\)"):
        checker.probability(np.zeros((2, 9)))
    bad = np.zeros((3, 10))
    bad[2, 4] = np.inf
    with pytest.raises(ValueError, match="state 2 holds NaN or infinite"):
        checker.probability(bad)
    assert checker.probability(np.zeros((0, 10))).shape == (0,)
