"""The experiments' figures (PNG, matplotlib without a display): planning-time distributions on a
log axis, success bars beside the paper's, histograms, and the ROC curve.

Each ``*_figure`` function returns a `matplotlib.figure.Figure`; `finish_plot` writes one.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eval.output import write_atomic

MIN_TIME_S = 1e-4  # planning times are drawn no lower than this on the log axis [s]


def _figure(width: float, height: float) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110)


def finish_plot(draw: Callable[[], Any], path: Path) -> Path:
    """Draw a figure and write it as PNG to ``path`` (atomically)."""
    fig = draw()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return write_atomic(path, buf.getvalue())


def times_figure(
    groups: dict[str, Sequence[float]], title: str, paper: dict[str, float] | None = None
) -> Any:
    """One row per group on a log time axis: every trial as a dot, the interquartile range as a
    bar, the median as a tick; the paper's mean as a red diamond where ``paper`` has one."""
    labels = list(groups)
    fig = _figure(7.0, 0.9 + 0.45 * max(1, len(labels)))
    ax = fig.add_subplot()
    rng = np.random.default_rng(0)  # vertical jitter of the dots only
    data = [np.maximum(np.asarray(groups[k], dtype=float), MIN_TIME_S) for k in labels]
    for i, d in enumerate(data):  # interquartile range as a bar, the median as a tick
        if len(d):
            q25, q50, q75 = np.percentile(d, [25, 50, 75])
            ax.plot([q25, q75], [i, i], "-", lw=6, color="C0", alpha=0.25, solid_capstyle="butt")
            ax.plot([q50], [i], "|", ms=16, mew=2, color="C0")
    for i, d in enumerate(data):
        ax.plot(d, i + rng.uniform(-0.12, 0.12, len(d)), "o", ms=3, alpha=0.6, color="C0")
        if paper and paper.get(labels[i]) is not None:
            ax.plot(paper[labels[i]], i, "D", color="C3", ms=6, label="paper (mean)")
    ax.set_xscale("log")
    ax.set_yticks(range(len(labels)), labels)
    ax.set_ylim(-0.6, len(labels) - 0.4)
    ax.set_xlabel("planning time [s] (log)")
    ax.set_title(title)
    handles, names = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles[:1], names[:1], loc="best", fontsize=8)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    return fig


def success_figure(
    labels: Sequence[str],
    ours: Sequence[tuple[int, int] | None],
    paper: Sequence[tuple[int, int] | None],
    title: str,
    ylabel: str = "success rate",
) -> Any:
    """Grouped bars: our success rate beside the paper's, each annotated with its count."""
    fig = _figure(max(5.0, 0.9 * len(labels) + 2), 3.6)
    ax = fig.add_subplot()
    x = np.arange(len(labels))
    for off, name, counts, color in ((-0.2, "ours", ours, "C0"), (0.2, "paper", paper, "C7")):
        rates = [c[0] / c[1] if c else 0.0 for c in counts]
        ax.bar(x + off, rates, 0.38, label=name, color=color)
        for xi, c, r in zip(x, counts, rates, strict=True):
            text = f"{c[0]}/{c[1]}" if c else "—"
            ax.text(xi + off, r + 0.02, text, ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, labels, rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 1.15)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    return fig


def histogram_figure(
    groups: dict[str, Sequence[float]],
    xlabel: str,
    title: str,
    log: bool = True,
    paper: dict[str, float] | None = None,
) -> Any:
    """Overlaid histograms of one quantity per group (log-spaced bins when ``log``); the paper's
    means as dashed vertical lines where ``paper`` has them."""
    fig = _figure(6.0, 3.6)
    ax = fig.add_subplot()
    allv = np.concatenate([np.asarray(v, dtype=float) for v in groups.values()] or [np.zeros(0)])
    refs = {k: v for k, v in (paper or {}).items() if v is not None and (v > 0 or not log)}
    allv = np.concatenate([allv, np.asarray(list(refs.values()), dtype=float)])
    allv = allv[np.isfinite(allv)]
    if log:
        allv = allv[allv > 0]
    if len(allv):
        lo, hi = allv.min(), allv.max()
        if log:
            bins = np.geomspace(lo, hi * 1.0001 if hi > lo else lo * 10, 25)
            ax.set_xscale("log")
        else:
            bins = np.linspace(lo, hi if hi > lo else lo + 1, 25)
        for name, v in groups.items():
            v = np.asarray(v, dtype=float)
            v = v[np.isfinite(v) & ((v > 0) if log else True)]
            if len(v):
                ax.hist(v, bins=bins, alpha=0.55, label=f"{name} (n={len(v)})")
        for (name, v), color in zip(refs.items(), ("C3", "C2", "C4", "C5"), strict=False):
            ax.axvline(v, ls="--", color=color, label=f"paper mean, {name}")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("trials")
    ax.set_title(title)
    return fig


def roc_figure(
    fpr: np.ndarray,
    tpr: np.ndarray,
    auroc: float,
    points: dict[str, tuple[float, float]],
    paper: dict[str, tuple[float, float]] | None = None,
    title: str = "learned checker ROC",
) -> Any:
    """The ROC curve, our operating points (FPR, recall) as markers, the paper's as crosses."""
    fig = _figure(4.8, 4.6)
    ax = fig.add_subplot()
    ax.plot(fpr, tpr, label=f"ours, AUROC {auroc:.4f}")
    ax.plot([0, 1], [0, 1], "k:", lw=0.8)
    for (name, (f, t)), m in zip(points.items(), "os^v", strict=False):
        ax.plot(f, t, m, label=f"ours, {name} threshold")
    for name, (f, t) in (paper or {}).items():
        ax.plot(f, t, "x", ms=8, mew=2, label=f"paper, {name} threshold")
    ax.set_xlabel("false-positive rate")
    ax.set_ylabel("recall (true-positive rate)")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=7)
    return fig
