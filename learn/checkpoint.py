"""Checkpoints of a trained checker: tensors and plain types only, loadable with weights_only."""

from __future__ import annotations

import io
import json
import math
import pickle
import zipfile
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import torch

from learn.fast_distances import FastDistances
from learn.model import DISTANCE_KINDS, CheckerNet, NetConfig
from learn.train import TrainConfig, TrainResult
from toolkit import CheckpointError
from toolkit.file_kind import HEAD_BYTES, ZIP_ARCHIVE, file_kind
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


def checkpoint_bytes(result: TrainResult, extra: dict[str, Any] | None = None) -> bytes:
    """The bytes of a checkpoint file: weights, bounds, thresholds, config and dataset hash
    (tensors and plain types only), as `save_checkpoint` writes them."""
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
    buf = io.BytesIO()
    torch.save(payload, buf)
    return buf.getvalue()


def save_checkpoint(
    result: TrainResult, path: str | Path, extra: dict[str, Any] | None = None
) -> Path:
    """Write `checkpoint_bytes` to ``path`` (the command line writes them atomically instead)."""
    path = Path(path)
    path.write_bytes(checkpoint_bytes(result, extra))
    return path


def _read_payload(path: str) -> Any:
    """The unpickled payload of a checkpoint file, with `torch.load(weights_only=True)`.

    Raises:
        CheckpointError: naming the file, when it is missing, not a PyTorch file (saying what it
            is instead), truncated or damaged, or holds more than tensors and plain types.
    """
    expected = "expected a .pt checkpoint written by m4c train"
    try:
        with open(path, "rb") as f:
            head = f.read(HEAD_BYTES)
    except FileNotFoundError as exc:
        raise CheckpointError(f"{path}: no such checkpoint") from exc
    except IsADirectoryError as exc:
        raise CheckpointError(f"{path}: is a directory; {expected}") from exc
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    kind = file_kind(head)
    if kind != ZIP_ARCHIVE:
        raise CheckpointError(f"{path}: not a checkpoint: it is {kind}; {expected}")
    try:
        with zipfile.ZipFile(path) as z:
            members = z.namelist()
            damaged = z.testzip()  # the first member whose checksum fails, if any
    # zipfile raises these for damaged directories and members (and NotImplementedError for an
    # unknown compression method, RuntimeError for encryption)
    except (
        OSError,
        EOFError,
        ValueError,
        NotImplementedError,
        RuntimeError,
        zipfile.BadZipFile,
    ) as exc:
        raise CheckpointError(
            f"{path}: truncated or damaged (its zip directory is unreadable); {expected}"
        ) from exc
    if damaged is not None:
        raise CheckpointError(f"{path}: damaged ({damaged} fails its checksum); {expected}")
    if not any(m.endswith("/data.pkl") for m in members):
        shown = ", ".join(members[:3]) + (", ..." if len(members) > 3 else "")
        raise CheckpointError(
            f"{path}: not a checkpoint: it is a zip archive of {shown or 'nothing'}; {expected}"
        )
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CheckpointError(
            f"{path}: holds Python objects other than tensors and plain types, so it was not "
            f"written by m4c train and is not loaded; {expected}"
        ) from exc
    except Exception as exc:  # torch raises many types for damaged archives
        raise CheckpointError(
            f"{path}: truncated or damaged ({type(exc).__name__}); {expected}"
        ) from exc


def _first_line(exc: BaseException, limit: int = 160) -> str:
    """An exception's first line, cut at a word boundary to at most ``limit`` characters."""
    lines = str(exc).strip().splitlines()
    text = lines[0] if lines else type(exc).__name__
    if len(text) > limit:
        text = text[:limit].rsplit(" ", 1)[0] + " ..."
    return text


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load a checkpoint with ``torch.load(weights_only=True)``.

    Raises:
        CheckpointError: naming the file, when it is missing, not a checkpoint (saying what it is
            instead), truncated or damaged, or does not match the checker.
    """
    path = str(path)
    payload = _read_payload(path)
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint")
    try:
        cfg_dict = json.loads(payload["config"])
        cfg_dict["hidden"] = tuple(cfg_dict["hidden"])
        known = {f.name for f in fields(TrainConfig)}
        if cfg_dict.get("features") not in ("capsule", "fast"):
            cfg_dict["pairs"] = None  # ignored by those features (and refused now)
        config = TrainConfig(**{k: v for k, v in cfg_dict.items() if k in known})
        sd = payload["state_dict"]
        lo = sd["normalizer.centre"] - sd["normalizer.half_range"]
        hi = sd["normalizer.centre"] + sd["normalizer.half_range"]
        kin, dist = None, None
        if payload.get("kinematics"):
            structure = json.loads(payload["kinematics"])
            kin = TorchKinematics.from_state_dict(structure, sd, "kinematics.")
        if config.features == "fast":
            dist = FastDistances.from_state_dict(sd, "distances.")
        elif config.features in DISTANCE_KINDS:
            dist = TorchDistances.from_state_dict(sd, "distances.")
        net_config = NetConfig(config.hidden, config.dropout, config.features)
        net = CheckerNet(lo.numpy(), hi.numpy(), net_config, kin, dist)
        net.load_state_dict(sd)
        thresholds = {k: float(v) for k, v in payload["thresholds"].items()}
        if not {"f1", "recall"} <= set(thresholds) or not all(
            0.0 <= t <= 1.0 and math.isfinite(t) for t in thresholds.values()
        ):
            raise ValueError(f"bad thresholds {thresholds}")
        metrics = json.loads(payload["metrics"])
        extra = json.loads(payload.get("extra", "{}"))
    except (KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise CheckpointError(
            f"{path}: checkpoint does not match the checker ({_first_line(exc)})"
        ) from exc
    return Checkpoint(
        net.eval(),
        thresholds,
        config,
        str(payload["dataset_sha256"]),
        metrics,
        extra,
        str(payload.get("scene", "")),
    )
