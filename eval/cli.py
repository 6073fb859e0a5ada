"""The ``m4c`` command line: ``plan``, ``export-urdf``, ``dataset``, ``train`` and ``evaluate``.

Errors a user can fix (bad scene, bad state, unknown name) print one line and exit with code 2;
a query that is well-formed but not solved prints its result and exits with code 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import numpy as np

from toolkit import (
    ArgumentError,
    CoupledSystem,
    StateError,
    ToolkitError,
    export_urdf,
    load_scene,
)

EXIT_UNSOLVED = 1
EXIT_USAGE = 2


def _vector(text: str, name: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as exc:
        raise StateError(f"expected comma-separated numbers, got {text!r}", name) from exc
    return np.array(values)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are `ArgumentError`s (one line, exit code 2)."""

    def error(self, message: str) -> NoReturn:
        raise ArgumentError(self.prog, message)


def _add_plan(sub: argparse._SubParsersAction) -> None:
    from planners.plan import GOAL_MODES
    from planners.registry import PLANNERS, all_of, planner_names

    groups: dict[tuple[str, ...], list[str]] = {}
    for spec in PLANNERS.values():
        groups.setdefault(spec.spaces, []).append(spec.name)
    spaces = "; ".join(
        f"{n[0]}{' etc.' * (len(n) > 1)}: {'|'.join(sp)}" for sp, n in groups.items()
    )
    p = sub.add_parser("plan", help="plan a motion of the arm on a scene")
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("--seed", type=int, default=0, help="planner random seed")
    p.add_argument("--start", help="start state: 10 comma-separated angles [rad] (default: rest)")
    p.add_argument("--goal", help="goal state: 10 comma-separated angles [rad] (default: sampled)")
    p.add_argument("--goal-seed", type=int, help="seed of the goal sampler (default: --seed)")
    p.add_argument(
        "--goal-mode",
        default="arm",
        choices=GOAL_MODES,
        help="arm (any robot branch, default) or state (exact)",
    )
    p.add_argument("--planner", default="crrtc", choices=planner_names(), help="default: crrtc")
    p.add_argument(
        "--space",
        choices=all_of("spaces"),
        help=f"the planner's, its first by default: {spaces}",
    )
    p.add_argument("--projector", default="analytic", choices=all_of("projectors"))
    p.add_argument(
        "--time-limit",
        type=float,
        default=None,
        help="search time limit [s] (default: the planner's, 30 for mppi, else 10)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")
    p.add_argument("-o", "--output", help="also write the JSON result to this file")
    p.add_argument("--checker", help="learned-checker checkpoint (from m4c train)")
    p.add_argument(
        "--checker-mode",
        choices=all_of("checker_modes"),
        help="default: filter with --checker, else off (OMPL planners: no bias)",
    )
    p.add_argument("--threshold", help="f1 (default), recall, or a probability in [0, 1]")


def _add_dataset(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="generate a labelled dataset for the learned checker")
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("--positives", type=int, default=5000)
    p.add_argument("--negatives", type=int, default=25000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="processes")
    p.add_argument("-o", "--output", required=True, help=".npz file to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout, only")


def _add_train(sub: argparse._SubParsersAction) -> None:
    from learn.train import TrainConfig

    d = TrainConfig()
    p = sub.add_parser("train", help="train the learned checker on one or more datasets")
    p.add_argument("--data", nargs="+", required=True, help="dataset .npz file(s)")
    p.add_argument("-o", "--output", required=True, help="checkpoint file to write")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--weight-decay", type=float, default=d.weight_decay)
    p.add_argument("--pos-weight", type=float, default=None, help="default: negatives/positives")
    p.add_argument("--recall-target", type=float, default=d.recall_target)
    p.add_argument(
        "--features",
        default=d.features,
        help="joints (the paper), contact or distance (see learn.model.NetConfig)",
    )
    p.add_argument(
        "--hidden",
        default=",".join(str(h) for h in d.hidden),
        help="hidden layer sizes, comma-separated (the paper: 128,128,64)",
    )
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--roc", help="also write the ROC curve to this PNG")
    p.add_argument("--metrics", help="also write the metrics to this JSON file")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate a trained checker on a dataset (e.g. a held-out seed)"
    )
    p.add_argument("--checkpoint", required=True, help="checkpoint written by m4c train")
    p.add_argument("--data", nargs="+", required=True, help="dataset .npz file(s)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-urdf", help="write the whole system (robot, arm, scene) as one URDF")
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("-o", "--output", required=True, help="URDF file to write")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="m4c", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_plan(sub)
    _add_export(sub)
    _add_dataset(sub)
    _add_train(sub)
    _add_evaluate(sub)
    return parser


def _summary(out: dict) -> str:
    lines = [
        f"scene {out['scene']}  seed {out['seed']}  planner {out['planner']}/{out['space']}  "
        f"projector {out['projector']}",
        f"success: {out['success']}" + (f"  ({out['reason']})" if out["reason"] else ""),
        f"planning time: {out['planning_time_s'] * 1e3:.1f} ms   waypoints: {out['waypoints']}   "
        f"trees: {out['tree_sizes']}",
        f"projections: {out['projection_successes']}/{out['projection_calls']} succeeded",
    ]
    if out["success"]:
        lines.append(
            f"max contact error: {out['max_contact_pos_error_m']:.2e} m, "
            f"{out['max_contact_rot_error_rad']:.2e} rad"
        )
    return "\n".join(lines)


def run_plan(args: argparse.Namespace) -> int:
    from planners.goals import sample_goal
    from planners.plan import plan
    from planners.registry import planner_spec

    spec = planner_spec(args.planner)
    if args.goal and args.goal_seed is not None:
        raise ArgumentError("--goal-seed", "has no effect with --goal")
    if not args.checker and args.checker_mode not in (None, "off"):
        raise ArgumentError("--checker-mode", f"{args.checker_mode!r} needs --checker CHECKPOINT")
    if not args.checker and args.threshold is not None:
        raise ArgumentError("--threshold", "needs --checker CHECKPOINT")
    if args.checker and not spec.uses_checker:
        raise ArgumentError("--checker", f"{spec.name} cannot use a learned checker")
    options = spec.options(args.checker_mode or ("filter" if args.checker else "off"))
    if args.time_limit is not None and not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise ArgumentError(
            "--time-limit", f"must be a positive number of seconds, not {args.time_limit}"
        )
    system = CoupledSystem(load_scene(args.scene))
    start = _vector(args.start, "start") if args.start else system.rest_state()
    if args.goal:
        goal = _vector(args.goal, "goal")
    else:
        goal_seed = args.seed if args.goal_seed is None else args.goal_seed
        ref = system.model.check_state(start, "start")
        goal = sample_goal(system, np.random.default_rng(goal_seed), reference=ref)
    checker = None
    if args.checker:
        from learn.checker import LearnedChecker

        checker = LearnedChecker(args.checker, args.threshold or "f1", scene=system.scene.name)
    result = plan(
        system,
        start,
        goal,
        planner=args.planner,
        space=args.space,
        projector=args.projector,
        time_limit_s=args.time_limit,
        seed=args.seed,
        goal_mode=args.goal_mode,
        options=options,
        checker=checker,
    )
    out = result.to_json()
    if args.output:
        Path(args.output).write_text(json.dumps(out), encoding="utf-8")
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print(_summary(out))
        if args.output:
            print(f"result written to {args.output}")
    return 0 if result.success else EXIT_UNSOLVED


def run_export(args: argparse.Namespace) -> int:
    path = export_urdf(load_scene(args.scene), args.output)
    print(f"wrote {path}")
    return 0


def run_dataset(args: argparse.Namespace) -> int:
    from learn.dataset import DatasetConfig, generate_dataset

    config = DatasetConfig(positives=args.positives, negatives=args.negatives, workers=args.workers)
    t0 = time.perf_counter()
    data = generate_dataset(load_scene(args.scene), config, seed=args.seed, progress=True)
    elapsed = time.perf_counter() - t0
    path = data.save(args.output)
    summary = {
        "output": str(path),
        "samples": len(data),
        "valid": int(data.valid.sum()),
        "sources": {s: int((data.source == s).sum()) for s in np.unique(data.source)},
        "projection_stats": {k: v for k, v in data.stats.items() if k != "config"},
        "time_s": elapsed,
        "scene": data.scene,
        "seed": data.seed,
    }
    if args.json:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        print(f"wrote {path}: {len(data)} states ({summary['valid']} valid) in {elapsed:.1f} s")
        for name, st in summary["projection_stats"].items():
            print(
                f"  {name}: {st['attempts']} attempts, {st['state_invalid']} state-invalid, "
                f"{st['not_converged']} not converged, {st['unreachable']} unreachable, "
                f"{st['robot_limits']} only outside the robot's limits"
            )
    return 0


def _hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(v) for v in text.split(","))
    except ValueError as exc:
        raise StateError(f"expected comma-separated integers, got {text!r}", "--hidden") from exc
    if not sizes or min(sizes) < 1:
        raise StateError(f"layer sizes must be positive, got {text!r}", "--hidden")
    return sizes


def run_train(args: argparse.Namespace) -> int:
    from learn import Dataset, TrainConfig, format_metrics, plot_roc, save_checkpoint, train

    data = Dataset.concatenate([Dataset.load(p) for p in args.data])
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
    )
    result = train(data, config, progress=True)
    save_checkpoint(result, args.output)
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
    if args.metrics:
        Path(args.metrics).write_text(json.dumps(out, indent=2), encoding="utf-8")
    if args.roc:
        plot_roc(result, args.roc)
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print(format_metrics(result.metrics))
        print(f"trained in {result.train_time_s:.1f} s; checkpoint written to {args.output}")
    return 0


def run_evaluate(args: argparse.Namespace) -> int:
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


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "plan":
            return run_plan(args)
        if args.command == "dataset":
            return run_dataset(args)
        if args.command == "train":
            return run_train(args)
        if args.command == "evaluate":
            return run_evaluate(args)
        return run_export(args)
    except (ToolkitError, ValueError) as exc:
        print(f"m4c: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
