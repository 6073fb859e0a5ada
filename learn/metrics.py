"""Classifier metrics: AUROC, thresholded rates, per-source breakdown, threshold selection."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def auroc(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the ROC curve (Mann-Whitney U with average ranks for ties)."""
    labels = np.asarray(labels, dtype=bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    sorted_scores = np.asarray(scores)[order]
    i = 0
    while i < len(sorted_scores):  # average ranks over ties
        j = i
        while j + 1 < len(sorted_scores) and sorted_scores[j + 1] == sorted_scores[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def roc_curve(scores: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """False- and true-positive rates over every threshold (descending scores)."""
    labels = np.asarray(labels, dtype=bool)
    order = np.argsort(-np.asarray(scores), kind="mergesort")
    tp = np.cumsum(labels[order])
    fp = np.cumsum(~labels[order])
    tpr = np.concatenate([[0.0], tp / max(labels.sum(), 1)])
    fpr = np.concatenate([[0.0], fp / max((~labels).sum(), 1)])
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
