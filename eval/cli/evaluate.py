"""``m4c evaluate``: evaluate a trained checker on a dataset (e.g. a held-out seed)."""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True, help="checkpoint written by m4c train")
    p.add_argument("--data", nargs="+", required=True, help="dataset .npz file(s)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from learn import Dataset, evaluate, format_metrics, load_checkpoint
    from learn.checker import require_scene

    checkpoint = load_checkpoint(args.checkpoint)
    data = Dataset.concatenate([Dataset.load(p) for p in args.data])
    require_scene(checkpoint, data.scene)
    metrics = evaluate(checkpoint.net, data, np.arange(len(data)), checkpoint.thresholds)
    metrics["split"] = "evaluation"
    out = {
        "checkpoint": args.checkpoint,
        "dataset_sha256": data.digest(),
        "trained_on_sha256": checkpoint.dataset_sha256,
        "thresholds": checkpoint.thresholds,
        "metrics": metrics,
    }
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print(format_metrics(metrics))
    return 0
