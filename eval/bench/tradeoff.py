"""Learned checkers' quality against their cost, on one held-out dataset, in one run.

    python -m eval.bench.tradeoff --held-out supine-1.npz --train supine-2.npz supine-3.npz \\
        supine-4.npz --checkpoint supine-fast.pt supine-fast-96-96.pt --plot tradeoff.png

Per checkpoint: the held-out AUROC; the threshold whose false-positive rate on the checkpoint's
own validation split is at most ``--max-fpr`` (the split of `learn.train.split` over the
``--train`` files, concatenated as `m4c train --data` reads them; only when they are the files
the checkpoint was trained on, by their digest), and the held-out recall on projected positives
and FPR at it; the CPU time per state of `LearnedChecker.probability` over all held-out states
(one thread, batched) against the one-state test (`ValidityChecker.is_valid`) on the first
``--test-states`` held-out states on the contact manifold (sources ``projected`` and
``failed_projection``). ``--plot`` draws states/s against 1 - AUROC, with the goal lines (AUROC
0.999, 10x the one-state test's rate).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import numpy as np

from eval.bench.validity import cpu_per_state, machine_line
from eval.output import check_output_path, write_atomic
from toolkit.errors import ToolkitError

GOAL_AUROC = 0.999
GOAL_RATIO = 10.0  # times cheaper than the one-state test


def rows(args: argparse.Namespace) -> dict:
    """The measurements (see the module docstring)."""
    from learn import Dataset, LearnedChecker, auroc, fpr_threshold
    from learn.train import split
    from toolkit import CoupledSystem

    held = Dataset.load(args.held_out)
    train = Dataset.concatenate([Dataset.load(p) for p in args.train]) if args.train else None
    trained_on = train.digest() if train is not None else None
    system = CoupledSystem(held.scene)
    on_manifold = np.isin(held.source, ("projected", "failed_projection"))
    xs = held.x[on_manifold][: args.test_states]
    if not len(xs):
        raise ToolkitError(f"{args.held_out} holds no states on the contact manifold")
    system.validity.is_valid(xs[0])
    one, _ = cpu_per_state(lambda: [system.validity.is_valid(x) for x in xs], len(xs))
    out = []
    for path in args.checkpoint:
        checker = LearnedChecker(path, "f1", scene=held.scene)
        config = checker.checkpoint.config
        checker.probability(held.x[:256])
        cost, p = cpu_per_state(lambda c=checker: c.probability(held.x), len(held))
        row = {
            "checkpoint": os.path.basename(path),
            "features": config.features,
            "hidden": list(config.hidden),
            "auroc": auroc(p, held.valid),
            "threshold": None,
            "projected_recall": None,
            "fpr": None,
            "us_per_state": cost * 1e6,
            "states_per_s": 1.0 / cost,
            "vs_one_state": one / cost,
        }
        if train is not None and trained_on == checker.checkpoint.dataset_sha256:
            _, val = split(len(train), config)
            t = fpr_threshold(checker.probability(train.x[val]), train.valid[val], args.max_fpr)
            pred = p >= t.threshold
            projected = (held.source == "projected") & held.valid
            row["threshold"] = t.threshold
            row["projected_recall"] = float(pred[projected].mean()) if projected.any() else None
            row["fpr"] = float(pred[~held.valid].mean()) if (~held.valid).any() else None
        out.append(row)
    return {
        "scene": held.scene,
        "held_out": str(args.held_out),
        "held_out_states": len(held),
        "one_state_us": one * 1e6,
        "one_state_states": len(xs),
        "max_fpr": args.max_fpr,
        "checkpoints": out,
    }


def table(result: dict) -> str:
    """The measurements as a Markdown table ("-": no threshold, see the module docstring)."""
    lines = [
        f"one-state test: {result['one_state_us']:.1f} us/state on {result['one_state_states']} "
        f"held-out manifold states ({result['scene']})",
        f"| checkpoint | features | hidden | held-out AUROC | projected recall / FPR at "
        f"validation FPR <= {result['max_fpr']} | us/state | states/s | vs one-state |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in result["checkpoints"]:
        rates = " / ".join(
            "-" if v is None else f"{v:.4f}" for v in (r["projected_recall"], r["fpr"])
        )
        rates = "-" if r["threshold"] is None else rates
        lines.append(
            f"| {r['checkpoint']} | {r['features']} | {'-'.join(map(str, r['hidden']))} | "
            f"{r['auroc']:.5f} | {rates} | {r['us_per_state']:.2f} | {r['states_per_s']:,.0f} | "
            f"{r['vs_one_state']:.1f}x |"
        )
    return "\n".join(lines)


def plot(result: dict) -> bytes:
    """States/s against held-out 1 - AUROC (both on log axes), one labelled point per
    checkpoint, with the goal lines; PNG bytes."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.0, 4.8))
    for k, r in enumerate(result["checkpoints"]):
        point = (r["states_per_s"], max(1.0 - r["auroc"], 1e-6))
        ax.scatter(*point, color="tab:blue")
        label = Path(r["checkpoint"]).stem
        offset = (5, 6 if k % 2 == 0 else -10)  # alternate, so that close points stay legible
        ax.annotate(label, point, fontsize=7, xytext=offset, textcoords="offset points")
    rate = GOAL_RATIO * 1e6 / result["one_state_us"]
    goal = f"{GOAL_RATIO:.0f}x the one-state test's rate ({rate:,.0f} states/s)"
    ax.axvline(rate, color="tab:red", ls="--", lw=1, label=goal)
    ax.axhline(1.0 - GOAL_AUROC, color="tab:green", ls="--", lw=1, label=f"AUROC {GOAL_AUROC}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.invert_yaxis()  # better up
    ax.set_xlabel("states/s (batched, one thread)")
    ax.set_ylabel("1 - held-out AUROC")
    ax.set_title(f"learned checkers, {result['scene']}: cost against quality (goal: upper right)")
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m eval.bench.tradeoff", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--held-out", required=True, help="held-out dataset (.npz)")
    ap.add_argument("--train", nargs="*", default=[], help="the checkpoints' training files")
    ap.add_argument("--checkpoint", nargs="+", required=True, help="checkpoints to measure")
    ap.add_argument("--max-fpr", type=float, default=0.01, help="validation FPR of the threshold")
    ap.add_argument("--test-states", type=int, default=3000, help="states for the one-state test")
    ap.add_argument("--plot", help="write states/s against AUROC to this PNG")
    ap.add_argument("--json", help="write the measurements to this file")
    args = ap.parse_args(argv)
    if not 0.0 <= args.max_fpr < 1.0:
        ap.error(f"--max-fpr must lie in [0, 1), got {args.max_fpr}")
    if args.test_states < 1:
        ap.error("--test-states must be >= 1")
    try:
        for path, flag in ((args.plot, "--plot"), (args.json, "--json")):
            if path:
                check_output_path(path, flag)
        import torch

        torch.set_num_threads(1)
        shown = sys.argv[1:] if argv is None else argv
        print(f"command: python -m eval.bench.tradeoff {' '.join(shown)}")
        print(machine_line())
        result = rows(args)
        print(table(result))
        if args.json:
            write_atomic(args.json, json.dumps(result, indent=2), "--json")
        if args.plot:
            write_atomic(args.plot, plot(result), "--plot")
    except (ToolkitError, ValueError, OSError) as exc:
        print(f"python -m eval.bench.tradeoff: error: {exc}", file=sys.stderr)
        return 2
    return 0 if all(math.isfinite(r["auroc"]) for r in result["checkpoints"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
