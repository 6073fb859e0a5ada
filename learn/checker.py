"""`LearnedChecker`: a trained checkpoint as the planner's `StateChecker`, plus residual repair."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from learn.checkpoint import Checkpoint, load_checkpoint
from toolkit import CheckpointError

THRESHOLD_NAMES: tuple[str, ...] = ("f1", "recall")


def require_scene(checkpoint: Checkpoint, scene: str) -> None:
    """Raise `CheckpointError` when a checkpoint that holds a scene's kinematics (contact or
    distance features) is used on another scene."""
    if checkpoint.scene and checkpoint.scene != scene and checkpoint.net.kinematics is not None:
        raise CheckpointError(
            f"checkpoint was trained on scene {checkpoint.scene!r} with its kinematics; "
            f"it cannot check scene {scene!r}"
        )


def resolve_threshold(checkpoint: Checkpoint, threshold: str | float) -> float:
    """A stored operating point by name (``f1``, ``recall``) or an explicit value in [0, 1]."""
    if isinstance(threshold, str) and threshold in checkpoint.thresholds:
        return checkpoint.thresholds[threshold]
    try:
        value = float(threshold)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(
            f"threshold must be one of {', '.join(checkpoint.thresholds)} or a number in [0, 1], "
            f"got {threshold!r}"
        ) from exc
    if not 0.0 <= value <= 1.0:
        raise CheckpointError(f"threshold {value} is outside [0, 1]")
    return value


class LearnedChecker:
    """Batched validity probabilities, residual predictions and their input gradients.

    Attributes:
        threshold: Probability at or above which a state is predicted valid.
        checkpoint: The loaded checkpoint.
    """

    def __init__(
        self,
        checkpoint: Checkpoint | str | Path,
        threshold: str | float = "f1",
        scene: str | None = None,
    ) -> None:
        self.checkpoint = (
            checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
        )
        if scene is not None:
            require_scene(self.checkpoint, scene)
        self.threshold = resolve_threshold(self.checkpoint, threshold)
        self.net = self.checkpoint.net.eval()

    @staticmethod
    def _as_batch(x: np.ndarray) -> np.ndarray:
        arr = np.atleast_2d(np.asarray(x, dtype=float))
        if arr.ndim != 2 or arr.shape[1] != 10:
            raise ValueError(f"expected states of shape (N, 10), got {arr.shape}")
        if not np.isfinite(arr).all():
            bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
            raise ValueError(f"state {bad} holds NaN or infinite values")
        return arr

    def probability(self, x: np.ndarray) -> np.ndarray:
        """Predicted validity probability (N,) of states (N, 10) (the classifier alone)."""
        return self.net.probability(self._as_batch(x))

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Predicted (log10 pos [m], log10 rot [rad], min distance [m], ROM margin [rad]) (N, 4)."""
        return self.net.predict(self._as_batch(x))[1]

    def residual_gradient(self, x: np.ndarray) -> np.ndarray:
        """Gradient (N, 10) of the predicted log10 contact errors (position + rotation)."""
        xt = torch.as_tensor(self._as_batch(x)).requires_grad_(True)
        r = self.net.residuals(xt)
        (r[:, 0] + r[:, 1]).sum().backward()
        assert xt.grad is not None
        return xt.grad.numpy().astype(float)

    def repair(self, x: np.ndarray, steps: int = 20, step_rad: float = 0.01) -> np.ndarray:
        """Push drifted states back toward the manifold by descending the predicted residual.

        Normalised gradient steps of ``step_rad`` (max over joints), halved whenever the
        prediction stops decreasing; meant to run before the analytical projector.
        """
        cur = self._as_batch(x).copy()
        step = np.full(len(cur), step_rad)
        pred = self.residuals(cur)[:, :2].sum(axis=1)
        for _ in range(steps):
            g = self.residual_gradient(cur)
            scale = np.abs(g).max(axis=1, keepdims=True) + 1e-12
            trial = cur - step[:, None] * g / scale
            new_pred = self.residuals(trial)[:, :2].sum(axis=1)
            better = new_pred < pred
            cur[better] = trial[better]
            pred[better] = new_pred[better]
            step[~better] *= 0.5
        return cur
