"""Training the checker and choosing its thresholds.

Binary cross-entropy with positive-class reweighting (the paper), plus the residual predictor's
mean-squared error on standardised targets; AdamW; 80/20 split; thresholds from the validation
split: maximal F1 subject to FPR <= 0.1, and the recall-calibrated one. Randomness comes from
generators seeded with `TrainConfig.seed` (NumPy: the split; PyTorch: initialisation and dropout
masks, and separately the batch order), never from the global generators.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from learn.dataset import Dataset
from learn.fast_distances import FastDistances
from learn.features import CAPSULE_PAIRS, FAST_PAIRS, capsule_features_of, fast_features_of
from learn.metrics import evaluate, recall_threshold, roc_curve, sweep_f1_threshold
from learn.model import INFERENCE_BATCH, CheckerNet, NetConfig
from toolkit import CoupledSystem
from toolkit.geometry.torch_distances import TorchDistances
from toolkit.geometry.torch_kinematics import TorchKinematics


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (the paper's by default).

    Attributes:
        epochs: Passes over the training split.
        batch_size: Samples per step.
        lr: AdamW learning rate.
        weight_decay: AdamW weight decay.
        val_fraction: Share of samples held out for validation and thresholds.
        pos_weight: Positive-class weight of the BCE loss; ``None`` = negatives / positives.
        recall_target: Recall of the recall-calibrated threshold (the paper: 0.98).
        max_fpr: FPR cap of the F1 threshold sweep.
        residual_weight: Weight of the residual predictor's loss (0 trains the classifier only).
        hidden, dropout, features: Architecture (`NetConfig`).
        pairs: Collision pairs the ``capsule`` and ``fast`` features measure by the capsule
            model (`learn.features.informative_pairs`); ``None``: the kind's default
            (`CAPSULE_PAIRS`, `FAST_PAIRS`).
        lr_decay: Decay the learning rate to zero over the epochs (cosine), for the sharp
            boundaries the ``fast`` features resolve; ``None``: for ``fast`` features only.
        seed: Seed of the split, the initialisation, the dropout masks and the batches.
    """

    epochs: int = 100
    batch_size: int = 512
    lr: float = 1e-3
    weight_decay: float = 1e-5
    val_fraction: float = 0.2
    pos_weight: float | None = None
    recall_target: float = 0.98
    max_fpr: float = 0.1
    residual_weight: float = 1.0
    hidden: tuple[int, ...] = (128, 128, 64)
    dropout: float = 0.05
    features: str = "joints"
    seed: int = 0
    pairs: int | None = None
    lr_decay: bool | None = None

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not 0 < self.val_fraction < 1:
            raise ValueError("epochs and batch_size must be >= 1 and val_fraction in (0, 1)")
        if not self.lr > 0 or self.weight_decay < 0:
            raise ValueError("lr must be positive and weight_decay non-negative")
        if self.pairs is not None and self.pairs < 1:
            raise ValueError(f"pairs must be >= 1, got {self.pairs}")
        if self.pairs is not None and self.features not in ("capsule", "fast"):
            raise ValueError(f"pairs is for capsule and fast features, not {self.features!r}")


@dataclass
class TrainResult:
    """A trained checker and its validation metrics (``train_time_s``: wall time of the
    training loop, including computing the network inputs once; ``validation_indices``: the
    samples of the validation split)."""

    net: CheckerNet
    config: TrainConfig
    thresholds: dict[str, float]
    metrics: dict[str, Any]
    loss_history: list[float]
    train_time_s: float
    dataset_sha256: str
    scene: str = ""
    validation_indices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    roc: tuple[np.ndarray, np.ndarray] = field(default_factory=lambda: (np.zeros(0), np.zeros(0)))


def scene_features(
    data: Dataset, features: str, pairs: int | None = None
) -> tuple[TorchKinematics | None, TorchDistances | FastDistances | None]:
    """The scene-specific feature modules that ``features`` needs for ``data`` (kinematics for
    contact and distance features, collision geometry for distance features)."""
    if features == "joints":
        return None, None
    if "+" in data.scene:
        raise ValueError(f"{features} features need a single-scene dataset, got {data.scene}")
    model = CoupledSystem(data.scene).model
    kin = TorchKinematics.from_tree(model.tree)
    dist = None
    if features == "distance":
        dist = TorchDistances.from_collision_set(model.collision_set)
    elif features == "capsule":
        dist = capsule_features_of(model, data.x, pairs or CAPSULE_PAIRS)
    elif features == "fast":
        dist = fast_features_of(model, data.x[data.valid], pairs or FAST_PAIRS)
    return kin, dist


def network_inputs(net: CheckerNet, x: np.ndarray, batch: int = INFERENCE_BATCH) -> torch.Tensor:
    """The network inputs of states ``x`` (N, 10), computed once (they do not change in
    training: features are a fixed function of the state), as the checker computes them
    (`CheckerNet.inference_inputs`)."""
    with torch.no_grad():
        return torch.cat([net.inference_inputs(x[i : i + batch]) for i in range(0, len(x), batch)])


def split(n: int, config: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """The training and validation indices of ``n`` samples under ``config`` (its seed and
    validation fraction), as `train` splits them."""
    perm = np.random.default_rng(config.seed).permutation(n)
    n_val = max(1, round(config.val_fraction * n))
    return perm[n_val:], perm[:n_val]


def train(data: Dataset, config: TrainConfig, progress: bool = True) -> TrainResult:
    """Train on ``data`` (80/20 split), choose thresholds, and evaluate on the validation split."""
    if data.valid.all() or not data.valid.any():
        raise ValueError("the dataset needs both valid and invalid states")
    train_idx, val_idx = split(len(data), config)
    kin, dist = scene_features(data, config.features, config.pairs)
    net_config = NetConfig(config.hidden, config.dropout, config.features)
    net_gen = torch.Generator().manual_seed(config.seed)  # initialisation, then dropout masks
    net = CheckerNet(data.x_lower, data.x_upper, net_config, kin, dist, generator=net_gen)
    targets = data.residual_targets()
    mean = targets[train_idx].mean(axis=0)
    std = targets[train_idx].std(axis=0) + 1e-6
    net.target_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
    net.target_std.copy_(torch.as_tensor(std, dtype=torch.float32))
    t0 = time.perf_counter()
    Z = network_inputs(net, data.x[train_idx])
    Y = torch.as_tensor(data.valid[train_idx], dtype=torch.float32)
    T = torch.as_tensor((targets[train_idx] - mean) / std, dtype=torch.float32)
    n_pos = float(Y.sum())
    pos_weight = config.pos_weight if config.pos_weight is not None else (len(Y) - n_pos) / n_pos
    bce = nn.BCEWithLogitsLoss(pos_weight=torch.tensor(pos_weight))
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    batch_gen = torch.Generator().manual_seed(config.seed)
    decay = config.features == "fast" if config.lr_decay is None else config.lr_decay
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, config.epochs) if decay else None
    history: list[float] = []
    for _ in tqdm(range(config.epochs), desc="train", unit="epoch", disable=not progress):
        net.train()
        perm = torch.randperm(len(Z), generator=batch_gen)
        total = 0.0
        for i in range(0, len(Z), config.batch_size):
            b = perm[i : i + config.batch_size]
            logit, pred = net.heads(Z[b])
            loss = bce(logit, Y[b]) + config.residual_weight * ((pred - T[b]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        history.append(total / len(Z))
        if schedule is not None:
            schedule.step()
    train_time = time.perf_counter() - t0
    probs, _ = net.predict(data.x[val_idx])
    labels = data.valid[val_idx]
    f1 = sweep_f1_threshold(probs, labels, config.max_fpr)
    rec = recall_threshold(probs, labels, config.recall_target)
    thresholds = {"f1": f1.threshold, "recall": rec.threshold}
    metrics = evaluate(net, data, val_idx, thresholds)
    return TrainResult(
        net,
        config,
        thresholds,
        metrics,
        history,
        train_time,
        data.digest(),
        scene=data.scene,
        validation_indices=val_idx,
        roc=roc_curve(probs, labels),
    )
