"""Training the checker, its thresholds and metrics, and checkpoints loadable with weights_only.

Binary cross-entropy with positive-class reweighting (the paper), plus the residual predictor's
mean-squared error on standardised targets; AdamW; 80/20 split; thresholds from the validation
split: maximal F1 subject to FPR <= 0.1, and the recall-calibrated one.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from learn.dataset import Dataset
from learn.distance_features import DistanceFeatures
from learn.metrics import (
    auroc,
    per_source,
    rates,
    recall_threshold,
    roc_curve,
    sweep_f1_threshold,
)
from learn.model import RESIDUAL_TARGETS, CheckerNet, NetConfig
from learn.torch_kinematics import TorchKinematics
from toolkit import CheckpointError, CoupledSystem

CHECKPOINT_FORMAT = "m4c-checker-1"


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
        seed: Seed of the split, the initialisation and the batches.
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

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not 0 < self.val_fraction < 1:
            raise ValueError("epochs and batch_size must be >= 1 and val_fraction in (0, 1)")
        if not self.lr > 0 or self.weight_decay < 0:
            raise ValueError("lr must be positive and weight_decay non-negative")


@dataclass
class TrainResult:
    """A trained checker and its validation metrics (``train_time_s``: wall time of the
    training loop, including computing the network inputs once)."""

    net: CheckerNet
    config: TrainConfig
    thresholds: dict[str, float]
    metrics: dict[str, Any]
    loss_history: list[float]
    train_time_s: float
    dataset_sha256: str
    scene: str = ""
    roc: tuple[np.ndarray, np.ndarray] = field(default_factory=lambda: (np.zeros(0), np.zeros(0)))


def residual_targets(data: Dataset) -> np.ndarray:
    """The residual predictor's targets (N, 4) in the units of `RESIDUAL_TARGETS`."""
    return np.stack(
        [
            np.log10(data.residual_pos_m + 1e-9),
            np.log10(data.residual_rot_rad + 1e-9),
            np.clip(data.min_distance_m, -0.5, 0.5),
            data.rom_margin_rad,
        ],
        axis=1,
    )


def split_indices(
    n: int, val_fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Shuffled train and validation indices."""
    perm = rng.permutation(n)
    n_val = max(1, round(val_fraction * n))
    return perm[n_val:], perm[:n_val]


def predict(net: CheckerNet, x: np.ndarray, batch: int = 8192) -> tuple[np.ndarray, np.ndarray]:
    """Validity probabilities (N,) and residual predictions (N, 4) in evaluation mode."""
    net.eval()
    probs, res = [], []
    with torch.no_grad():
        for i in range(0, len(x), batch):
            xb = torch.as_tensor(x[i : i + batch], dtype=torch.float64)
            logit, standard = net.heads(net.inputs(xb))
            probs.append(torch.sigmoid(logit).numpy())
            res.append(net.unstandardise(standard).numpy())
    return np.concatenate(probs).astype(float), np.concatenate(res).astype(float)


def evaluate(
    net: CheckerNet, data: Dataset, idx: np.ndarray, thresholds: dict[str, float]
) -> dict[str, Any]:
    """Metrics on samples ``idx``: AUROC, rates at both thresholds, per-source table, residual
    correlations (the predictor's, and the validity probability's with the true residuals)."""
    probs, res = predict(net, data.x[idx])
    labels = data.valid[idx]
    targets = residual_targets(data)[idx]
    corr = {}
    for j, name in enumerate(RESIDUAL_TARGETS):
        corr[name] = float(np.corrcoef(res[:, j], targets[:, j])[0, 1])
    near = data.source[idx] != "uniform"
    out: dict[str, Any] = {
        "samples": len(idx),
        "auroc": auroc(probs, labels),
        "residual_predictor_correlation": corr,
        "probability_vs_residual_pos_correlation": float(
            np.corrcoef(probs[near], data.residual_pos_m[idx][near])[0, 1]
        ),
        "probability_vs_residual_rot_correlation": float(
            np.corrcoef(probs[near], data.residual_rot_rad[idx][near])[0, 1]
        ),
    }
    for name, t in thresholds.items():
        out[name] = {
            **rates(probs, labels, t).as_dict(),
            "per_source": per_source(probs, labels, data.source[idx], t),
        }
    return out


def scene_features(
    data: Dataset, features: str
) -> tuple[TorchKinematics | None, DistanceFeatures | None]:
    """The scene-specific feature modules that ``features`` needs for ``data`` (kinematics for
    contact and distance features, collision geometry for distance features)."""
    if features == "joints":
        return None, None
    if "+" in data.scene:
        raise ValueError(f"{features} features need a single-scene dataset, got {data.scene}")
    model = CoupledSystem(data.scene).model
    kin = TorchKinematics.from_model(model)
    return kin, (DistanceFeatures.from_model(model) if features == "distance" else None)


def network_inputs(net: CheckerNet, x: np.ndarray, batch: int = 8192) -> torch.Tensor:
    """The network inputs of states ``x`` (N, 10), computed once (they do not change in
    training: features are a fixed function of the state)."""
    with torch.no_grad():
        return torch.cat(
            [
                net.inputs(torch.as_tensor(x[i : i + batch], dtype=torch.float64))
                for i in range(0, len(x), batch)
            ]
        )


def train(data: Dataset, config: TrainConfig, progress: bool = True) -> TrainResult:
    """Train on ``data`` (80/20 split), choose thresholds, and evaluate on the validation split."""
    if data.valid.all() or not data.valid.any():
        raise ValueError("the dataset needs both valid and invalid states")
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    train_idx, val_idx = split_indices(len(data), config.val_fraction, rng)
    kin, dist = scene_features(data, config.features)
    net = CheckerNet(
        data.x_lower,
        data.x_upper,
        NetConfig(config.hidden, config.dropout, config.features),
        kin,
        dist,
    )
    targets = residual_targets(data)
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
    gen = torch.Generator().manual_seed(config.seed)
    history: list[float] = []
    for _ in tqdm(range(config.epochs), desc="train", unit="epoch", disable=not progress):
        net.train()
        perm = torch.randperm(len(Z), generator=gen)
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
    train_time = time.perf_counter() - t0
    probs, _ = predict(net, data.x[val_idx])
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
        roc=roc_curve(probs, labels),
    )


def save_checkpoint(
    result: TrainResult, path: str | Path, extra: dict[str, Any] | None = None
) -> Path:
    """Save weights, bounds, thresholds, config and dataset hash (tensors and plain types only)."""
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "state_dict": {k: v.detach().clone() for k, v in result.net.state_dict().items()},
        "thresholds": dict(result.thresholds),
        "config": json.dumps(asdict(result.config)),
        "dataset_sha256": result.dataset_sha256,
        "metrics": json.dumps(result.metrics),
        "extra": json.dumps(extra or {}),
        "scene": result.scene,
        "kinematics": (
            json.dumps(result.net.kinematics.structure())
            if result.net.kinematics is not None
            else ""
        ),
    }
    torch.save(payload, path)
    return path


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint."""

    net: CheckerNet
    thresholds: dict[str, float]
    config: TrainConfig
    dataset_sha256: str
    metrics: dict[str, Any]
    extra: dict[str, Any]
    scene: str


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load a checkpoint with ``torch.load(weights_only=True)``; raises `CheckpointError` for a
    missing, corrupt or mismatched file."""
    path = str(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise CheckpointError(f"{path}: no such checkpoint") from exc
    except Exception as exc:  # torch raises many types for corrupt files
        first = str(exc).strip().splitlines()[0][:120] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: not a readable checkpoint ({first})") from exc
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint")
    try:
        cfg_dict = json.loads(payload["config"])
        cfg_dict["hidden"] = tuple(cfg_dict["hidden"])
        known = {f.name for f in fields(TrainConfig)}
        config = TrainConfig(**{k: v for k, v in cfg_dict.items() if k in known})
        sd = payload["state_dict"]
        lo = sd["normalizer.centre"] - sd["normalizer.half_range"]
        hi = sd["normalizer.centre"] + sd["normalizer.half_range"]
        kin, dist = None, None
        if payload.get("kinematics"):
            st = json.loads(payload["kinematics"])
            kin = TorchKinematics(
                st["parents"],
                st["state_index"],
                st["frame_joints"],
                sd["kinematics.placements"].numpy(),
                sd["kinematics.axes"].numpy(),
                sd["kinematics.frame_placements"].numpy(),
            )
        if config.features == "distance":
            dist = DistanceFeatures.from_state_dict(sd, "distances.")
        net = CheckerNet(
            lo.numpy(),
            hi.numpy(),
            NetConfig(config.hidden, config.dropout, config.features),
            kin,
            dist,
        )
        net.load_state_dict(sd)
        thresholds = {k: float(v) for k, v in payload["thresholds"].items()}
        if not {"f1", "recall"} <= set(thresholds) or not all(
            0.0 <= t <= 1.0 and math.isfinite(t) for t in thresholds.values()
        ):
            raise ValueError(f"bad thresholds {thresholds}")
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{path}: checkpoint does not match the checker ({exc})") from exc
    net.eval()
    return Checkpoint(
        net,
        thresholds,
        config,
        str(payload["dataset_sha256"]),
        json.loads(payload["metrics"]),
        json.loads(payload.get("extra", "{}")),
        str(payload.get("scene", "")),
    )


def plot_roc(result: TrainResult, path: str | Path) -> Path:
    """Write the validation ROC curve as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fpr, tpr = result.roc
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot(fpr, tpr, label=f"AUROC {result.metrics['auroc']:.4f}")
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    for name, marker in (("f1", "o"), ("recall", "s")):
        r = result.metrics[name]
        ax.plot(r["fpr"], r["recall"], marker, label=f"{name} threshold {r['threshold']:.2f}")
    ax.set_xlabel("false-positive rate")
    ax.set_ylabel("recall (true-positive rate)")
    ax.set_title("learned constraint checker, validation split")
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def format_metrics(metrics: dict[str, Any], paper: bool = True) -> str:
    """A readable table of the per-source metrics at both thresholds (the paper's Table I)."""
    paper_table = {
        "projected": "Recall 0.783",
        "failed_projection": "FPR 0.013",
        "hard_negative": "FPR 0.171",
        "uniform": "FPR 0.000",
    }
    split = metrics.get("split", "validation")
    lines = [f"AUROC {metrics['auroc']:.4f} on {metrics['samples']} {split} samples"]
    for name in ("f1", "recall"):
        r = metrics[name]
        lines.append(
            f"[{name} threshold {r['threshold']:.3f}] accuracy {r['accuracy']:.4f}  precision "
            f"{r['precision']:.4f}  recall {r['recall']:.4f}  FPR {r['fpr']:.4f}"
        )
        lines.append(
            f"  {'source':18} {'samples':>8} {'accuracy':>9} {'recall/FPR':>14}"
            + (f"  {'paper':>13}" if paper else "")
        )
        for src, row in r["per_source"].items():
            rate = f"recall {row['recall']:.4f}" if "recall" in row else f"FPR {row['fpr']:.4f}"
            lines.append(
                f"  {src:18} {row['samples']:8d} {row['accuracy']:9.4f} {rate:>14}"
                + (f"  {paper_table.get(src, ''):>13}" if paper else "")
            )
    corr = metrics["residual_predictor_correlation"]
    lines.append(
        "residual predictor correlation with truth: "
        + ", ".join(f"{k} {v:.3f}" for k, v in corr.items())
    )
    lines.append(
        f"validity probability vs residual correlation (near-manifold samples): pos "
        f"{metrics['probability_vs_residual_pos_correlation']:.3f}, rot "
        f"{metrics['probability_vs_residual_rot_correlation']:.3f} (paper: -0.529, -0.544)"
    )
    return "\n".join(lines)
