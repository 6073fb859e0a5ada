"""Checkpoints of a trained checker: tensors and plain types only, loadable with weights_only."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import torch

from learn.model import CheckerNet, NetConfig
from learn.train import TrainConfig, TrainResult
from toolkit import CheckpointError
from toolkit.geometry.torch_distances import TorchDistances
from toolkit.geometry.torch_kinematics import TorchKinematics

CHECKPOINT_FORMAT = "m4c-checker-1"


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
            structure = json.loads(payload["kinematics"])
            kin = TorchKinematics.from_state_dict(structure, sd, "kinematics.")
        if config.features == "distance":
            dist = TorchDistances.from_state_dict(sd, "distances.")
        net_config = NetConfig(config.hidden, config.dropout, config.features)
        net = CheckerNet(lo.numpy(), hi.numpy(), net_config, kin, dist)
        net.load_state_dict(sd)
        thresholds = {k: float(v) for k, v in payload["thresholds"].items()}
        if not {"f1", "recall"} <= set(thresholds) or not all(
            0.0 <= t <= 1.0 and math.isfinite(t) for t in thresholds.values()
        ):
            raise ValueError(f"bad thresholds {thresholds}")
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{path}: checkpoint does not match the checker ({exc})") from exc
    return Checkpoint(
        net.eval(),
        thresholds,
        config,
        str(payload["dataset_sha256"]),
        json.loads(payload["metrics"]),
        json.loads(payload.get("extra", "{}")),
        str(payload.get("scene", "")),
    )
