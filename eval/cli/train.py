"""``m4c train``: train the learned checker on one or more datasets."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from eval import arguments as arg
from eval.output import write_atomic
from toolkit import StateError


def add_arguments(p: argparse.ArgumentParser) -> None:
    from learn.model import FEATURES
    from learn.train import TrainConfig

    d = TrainConfig()
    p.add_argument("--data", nargs="+", required=True, help="dataset .npz file(s)")
    p.add_argument("-o", "--output", required=True, help="checkpoint file to write")
    p.add_argument("--epochs", type=arg.positive_int, default=d.epochs)
    p.add_argument("--batch-size", type=arg.positive_int, default=d.batch_size)
    p.add_argument("--lr", type=arg.positive, default=d.lr, help="learning rate")
    p.add_argument("--weight-decay", type=arg.nonnegative, default=d.weight_decay)
    p.add_argument(
        "--pos-weight", type=arg.positive, default=None, help="default: negatives/positives"
    )
    p.add_argument(
        "--recall-target",
        type=arg.recall_target,
        default=d.recall_target,
        help="recall of the recall threshold, in (0, 1)",
    )
    p.add_argument(
        "--features",
        default=d.features,
        choices=FEATURES,
        help="the network's inputs (learn.model.NetConfig); joints are the paper's",
    )
    p.add_argument(
        "--hidden",
        default=",".join(str(h) for h in d.hidden),
        help="hidden layer sizes, comma-separated (the paper's)",
    )
    p.add_argument(
        "--pairs",
        type=arg.positive_int,
        default=None,
        help="collision pairs the capsule and fast features measure by capsules "
        "(default: 24 capsule, 28 fast)",
    )
    p.add_argument(
        "--lr-decay",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="cosine decay of the learning rate to zero (default: for fast features only)",
    )
    p.add_argument("--seed", type=int, default=d.seed, help="seed of the split and the network")
    p.add_argument("--roc", metavar="FILE.png", help="also write the ROC curve here")
    p.add_argument("--metrics", metavar="FILE.json", help="also write the metrics here")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")


def _hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(v) for v in text.split(","))
    except ValueError as exc:
        raise StateError(f"expected comma-separated integers, got {text!r}", "--hidden") from exc
    if not sizes or min(sizes) < 1:
        raise StateError(f"layer sizes must be positive, got {text!r}", "--hidden")
    return sizes


def _png_bytes(render: Callable[[Path], object]) -> bytes:
    """The bytes of a figure that ``render`` writes to the path it is given (a temporary one)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "figure.png"
        render(path)
        return path.read_bytes()


def run(args: argparse.Namespace) -> int:
    from learn import Dataset, TrainConfig, format_metrics, plot_roc, train
    from learn.checkpoint import checkpoint_bytes

    arg.check_outputs(("-o", args.output), ("--roc", args.roc), ("--metrics", args.metrics))
    config = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        weight_decay=args.weight_decay,
        pos_weight=args.pos_weight,
        recall_target=args.recall_target,
        features=args.features,
        hidden=_hidden(args.hidden),
        seed=args.seed,
        pairs=args.pairs,
        lr_decay=args.lr_decay,
    )
    data = Dataset.concatenate([Dataset.load(p) for p in args.data])
    result = train(data, config, progress=True)
    out = {
        "checkpoint": args.output,
        "train_time_s": result.train_time_s,
        "auroc": result.metrics["auroc"],
        "threshold_f1": result.thresholds["f1"],
        "threshold_recall": result.thresholds["recall"],
        **{k: result.metrics["f1"][k] for k in ("accuracy", "precision", "recall", "fpr")},
        "per_source": result.metrics["f1"]["per_source"],
        "metrics": result.metrics,
        "final_loss": result.loss_history[-1],
        "dataset_sha256": result.dataset_sha256,
    }
    write_atomic(args.output, checkpoint_bytes(result), "-o")
    if args.metrics:
        write_atomic(args.metrics, json.dumps(out, indent=2), "--metrics")
    if args.roc:
        write_atomic(args.roc, _png_bytes(lambda p: plot_roc(result, p)), "--roc")
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print(format_metrics(result.metrics))
        print(f"trained in {result.train_time_s:.1f} s; checkpoint written to {args.output}")
    return 0
