"""Classifier metrics (AUROC, thresholded rates, per-source breakdown, threshold selection) and
the checker's metrics on labelled samples."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from learn.dataset import Dataset
from learn.model import RESIDUAL_TARGETS, CheckerNet


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (a tie between classes counts one half); NaN with one class."""
    labels = np.asarray(labels, dtype=bool)
    if labels.all() or not labels.any():
        return float("nan")
    from sklearn.metrics import roc_auc_score  # a second of import: only where it is used

    return float(roc_auc_score(labels, scores))


def roc_curve(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """False- and true-positive rates at every distinct score, from (0, 0) to (1, 1)."""
    from sklearn.metrics import roc_curve as sk_roc_curve

    fpr, tpr, _ = sk_roc_curve(np.asarray(labels, dtype=bool), scores, drop_intermediate=False)
    return fpr, tpr


@dataclass(frozen=True)
class Rates:
    """Thresholded classifier rates."""

    threshold: float
    accuracy: float
    precision: float
    recall: float
    fpr: float
    f1: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def rates(probs: np.ndarray, labels: np.ndarray, threshold: float) -> Rates:
    """Accuracy, precision, recall, false-positive rate and F1 at ``threshold``."""
    labels = np.asarray(labels, dtype=bool)
    pred = np.asarray(probs) >= threshold
    tp = int((pred & labels).sum())
    fp = int((pred & ~labels).sum())
    fn = int((~pred & labels).sum())
    tn = int((~pred & ~labels).sum())
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else float("nan")
    fpr = fp / (fp + tn) if fp + tn else float("nan")
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return Rates(threshold, (tp + tn) / len(labels), precision, recall, fpr, f1)


def sweep_f1_threshold(
    probs: np.ndarray, labels: np.ndarray, max_fpr: float = 0.1, grid: np.ndarray | None = None
) -> Rates:
    """The threshold in 0.05..0.95 maximising F1 subject to FPR <= ``max_fpr``.

    If no threshold meets the cap, the one with the smallest FPR is returned.
    """
    grid = np.round(np.arange(0.05, 0.951, 0.01), 2) if grid is None else grid
    all_rates = [rates(probs, labels, float(t)) for t in grid]
    feasible = [r for r in all_rates if r.fpr <= max_fpr]
    if not feasible:
        return min(all_rates, key=lambda r: r.fpr)
    return max(feasible, key=lambda r: (r.f1, r.threshold))


def recall_threshold(probs: np.ndarray, labels: np.ndarray, target_recall: float = 0.98) -> Rates:
    """The highest threshold whose recall is at least ``target_recall``."""
    pos = np.sort(np.asarray(probs)[np.asarray(labels, dtype=bool)])
    if len(pos) == 0:
        return rates(probs, labels, 0.5)
    k = int(np.floor((1.0 - target_recall) * len(pos)))
    return rates(probs, labels, float(pos[min(k, len(pos) - 1)]))


def fpr_threshold(probs: np.ndarray, labels: np.ndarray, max_fpr: float = 0.01) -> Rates:
    """The lowest threshold whose false-positive rate is at most ``max_fpr``."""
    neg = np.sort(np.asarray(probs)[~np.asarray(labels, dtype=bool)])
    allowed = int(np.floor(max_fpr * len(neg)))
    if allowed >= len(neg):
        return rates(probs, labels, 0.0)
    return rates(probs, labels, float(np.nextafter(neg[len(neg) - allowed - 1], np.inf)))


def per_source(
    probs: np.ndarray, labels: np.ndarray, sources: np.ndarray, threshold: float
) -> dict[str, dict[str, float]]:
    """Per data source: samples, accuracy, and recall (positive sources) or FPR (negative ones)."""
    out: dict[str, dict[str, float]] = {}
    for s in np.unique(sources):
        mask = sources == s
        r = rates(probs[mask], labels[mask], threshold)
        row: dict[str, float] = {"samples": int(mask.sum()), "accuracy": r.accuracy}
        if labels[mask].any():
            row["recall"] = r.recall
        if (~labels[mask]).any():
            row["fpr"] = r.fpr
        out[str(s)] = row
    return out


def evaluate(
    net: CheckerNet, data: Dataset, idx: np.ndarray, thresholds: dict[str, float]
) -> dict[str, Any]:
    """Metrics on samples ``idx``: AUROC, rates at both thresholds, per-source table, residual
    correlations (the predictor's, and the validity probability's with the true residuals)."""
    probs, res = net.predict(data.x[idx])
    labels = data.valid[idx]
    targets = data.residual_targets()[idx]
    near = data.source[idx] != "uniform"
    out: dict[str, Any] = {
        "samples": len(idx),
        "auroc": auroc(probs, labels),
        "residual_predictor_correlation": {
            name: float(np.corrcoef(res[:, j], targets[:, j])[0, 1])
            for j, name in enumerate(RESIDUAL_TARGETS)
        },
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
