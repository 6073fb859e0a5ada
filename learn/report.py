"""Reporting a trained checker: the per-source metrics table and the validation ROC figure."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from learn.train import TrainResult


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
