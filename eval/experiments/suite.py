"""Run every experiment of the paper and write one report.md beside their tables and plots.

    m4c eval all --out results
    python -m eval.experiments.suite --out results --checkpoint checker.pt \\
        --data supine_1.npz seated_1.npz \\
        --onpolicy-checkpoint supine=supine_op.pt --onpolicy-checkpoint seated=seated_op.pt

Every experiment runs at the paper's size (``--trials`` overrides them all) into
``OUT/<experiment>/``, on one executor. What is not given is built first, into ``OUT/artefacts``:
a training dataset per scene (``--positives``, ``--negatives``; seed ``SEED``), a held-out one
(seed ``SEED + 1``, for Table I), the paper's checker (joint-angle features, both scenes,
``--epochs``) for Table I, Table II and the stress test, and an on-policy recall checkpoint per
scene (``--onpolicy-plans`` harvested plans, distance features) for Table III.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from eval import arguments as arg
from eval.command import Parser, run_command
from eval.experiments.frame import SCENES

BUILT_POSITIVES = 1000  # per scene: small, the paper's is 5,000 positives and 25,000 negatives


def add_arguments(p: argparse.ArgumentParser) -> None:
    from eval.experiments.registry import EXPERIMENTS

    p.add_argument("--out", required=True, help="directory of report.md and one per experiment")
    p.add_argument("--trials", type=int, help="trials of every experiment (default: the paper's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenes", nargs="+", default=list(SCENES))
    p.add_argument("--experiments", nargs="+", choices=list(EXPERIMENTS), default=list(EXPERIMENTS))
    arg.add_checkpoints(p, what="the paper's checker (Tables I, II, stress); default: built")
    p.add_argument("--data", nargs="+", help="datasets for Table I; default: built (held out)")
    p.add_argument(
        "--onpolicy-checkpoint",
        action="append",
        metavar="[SCENE=]PATH",
        help="on-policy recall checkpoint(s) (Table III); default: built",
    )
    p.add_argument("--positives", type=int, default=BUILT_POSITIVES, help="built datasets")
    p.add_argument("--negatives", type=int, help="built datasets (default: 5 x positives)")
    p.add_argument("--epochs", type=int, default=100, help="built checkpoints")
    p.add_argument("--onpolicy-plans", type=int, default=50, help="built on-policy checkpoints")
    p.add_argument(
        "--onpolicy-features",
        default="distance",
        help="built on-policy checkpoints: joints, contact or distance (default)",
    )
    p.add_argument("--projection-attempts", type=int, help="analytical_50 (default 2000)")
    p.add_argument("--candidates", type=int, help="stress (default 20)")
    arg.add_time_limits(p)
    p.add_argument("--disturbances", nargs="+", help="execute_50 (default: every one)")
    p.add_argument("--executor", choices=("local", "ray"), default="local")
    p.add_argument("--address", help="Ray cluster HOST:PORT (default: start a local Ray)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--no-progress", action="store_true")


def _build_artefacts(args: argparse.Namespace, art: Path) -> dict[str, Any]:
    """Datasets and checkpoints the options do not give; what was built and how."""
    from eval.experiments.onpolicy import retrain
    from eval.experiments.trials import system_of
    from eval.output import check_output_path
    from learn import Dataset, DatasetConfig, TrainConfig, generate_dataset, save_checkpoint, train
    from toolkit import ArgumentError, CoupledSystem

    progress = not args.no_progress
    negatives = 5 * args.positives if args.negatives is None else args.negatives
    if args.positives < 1 or negatives < 1 or args.epochs < 1 or args.onpolicy_plans < 1:
        raise ArgumentError(
            "--positives", "--positives, --negatives, --epochs, --onpolicy-plans must be >= 1"
        )
    built: dict[str, Any] = {"commands": [], "files": {}}
    chosen = set(args.experiments)
    need_checker = not args.checkpoint and bool(chosen & {"compare", "stress", "checker"})
    need_onpolicy = not args.onpolicy_checkpoint and "onpolicy_50" in chosen
    need_heldout = not args.data and "checker" in chosen
    need_train = need_checker or need_onpolicy
    train_sets: dict[str, Dataset] = {}
    config = DatasetConfig(positives=args.positives, negatives=negatives, workers=args.workers)
    for scene in args.scenes:
        name = CoupledSystem(scene).scene.name
        for tag, seed, needed in (
            ("train", args.seed, need_train),
            ("heldout", args.seed + 1, need_heldout),
        ):
            if not needed:
                continue
            path = check_output_path(art / f"{name}_{tag}.npz", "--out")
            data = generate_dataset(scene, config, seed=seed, progress=progress)
            data.save(path)
            if tag == "train":
                train_sets[scene] = data
            built["files"][f"{name}_{tag}"] = str(path)
            built["commands"].append(
                f"m4c dataset --scene {shlex.quote(scene)} --positives {args.positives} "
                f"--negatives {negatives} --seed {seed} -o {shlex.quote(str(path))}"
            )
    if need_heldout:
        args.data = [built["files"][k] for k in built["files"] if k.endswith("_heldout")]
    if need_checker:
        path = check_output_path(art / "checker.pt", "--out")
        data = Dataset.concatenate(list(train_sets.values()))
        result = train(data, TrainConfig(epochs=args.epochs, seed=args.seed), progress=progress)
        save_checkpoint(result, path)
        args.checkpoint = [str(path)]
        built["files"]["checker"] = str(path)
        files = " ".join(
            shlex.quote(built["files"][f"{CoupledSystem(s).scene.name}_train"]) for s in train_sets
        )
        built["commands"].append(
            f"m4c train --data {files} --epochs {args.epochs} --seed {args.seed} -o {path}"
        )
    if need_onpolicy:
        args.onpolicy_checkpoint = []
        for scene, base in train_sets.items():
            system = system_of(scene)
            name = system.scene.name
            path = check_output_path(art / f"{name}_onpolicy.pt", "--out")
            harvested = check_output_path(art / f"{name}_onpolicy.npz", "--out")
            run = retrain(
                system,
                base,
                args.onpolicy_plans,
                args.epochs,
                args.onpolicy_features,
                seed=args.seed,
                progress=progress,
            )
            run.harvested.save(harvested)
            save_checkpoint(run.result, path, extra={"on_policy_states": len(run.harvested)})
            args.onpolicy_checkpoint.append(f"{scene}={path}")
            built["files"][f"{name}_onpolicy"] = str(path)
            built["onpolicy_report_" + name] = run.report
            built["commands"].append(
                f"python -m eval.experiments.onpolicy --scene {shlex.quote(scene)} --base "
                f"{shlex.quote(built['files'][f'{name}_train'])} --plans {args.onpolicy_plans} "
                f"--epochs {args.epochs} --features {args.onpolicy_features} --seed {args.seed} "
                f"--data-out {harvested} "
                f"--checkpoint-out {path}"
            )
    built["sizes"] = {
        "positives": args.positives,
        "negatives": negatives,
        "epochs": args.epochs,
        "onpolicy_plans": args.onpolicy_plans,
        "onpolicy_features": args.onpolicy_features,
    }
    return built


def _argv(name: str, args: argparse.Namespace, out: Path) -> list[str]:
    """The command line of one experiment from the options of ``all``."""
    argv = ["--out", str(out / name), "--seed", str(args.seed), "--scenes", *args.scenes]
    if args.trials is not None:
        argv += ["--trials", str(args.trials)]
    if args.no_progress:
        argv.append("--no-progress")
    with_checker = {"compare", "stress", "checker"}
    if name in with_checker:
        for c in args.checkpoint or ():
            argv += ["--checkpoint", c]
    if name == "onpolicy_50":
        for c in args.onpolicy_checkpoint or ():
            argv += ["--checkpoint", c]
    if name == "checker" and args.data:
        argv += ["--data", *args.data]
    if name == "analytical_50" and args.projection_attempts is not None:
        argv += ["--projection-attempts", str(args.projection_attempts)]
    if name == "stress" and args.candidates is not None:
        argv += ["--candidates", str(args.candidates)]
    if name == "execute_50" and args.disturbances:
        argv += ["--disturbances", *args.disturbances]
    if args.time_limit is not None:
        argv += ["--time-limit", str(args.time_limit)]
    if args.mppi_time_limit is not None and name in ("compare", "stress", "execute_50"):
        argv += ["--mppi-time-limit", str(args.mppi_time_limit)]
    return argv


def run(args: argparse.Namespace) -> int:
    report = run_all(args)
    print(f"wrote {report}")
    return 0


def run_all(args: argparse.Namespace, executor: Any = None) -> Path:
    """Build what is missing, run the chosen experiments on ``executor`` (default: the one the
    options name, closed at the end) and write ``report.md``; returns its path."""
    from eval.experiments.frame import command_line, prepare_out, run_experiment
    from eval.experiments.registry import add_experiment_parser, experiment
    from eval.experiments.report import write_report
    from eval.experiments.trial_pool import make_trial_pool
    from eval.output import check_output_path, write_atomic
    from toolkit import ArgumentError

    if args.trials is not None and args.trials < 1:
        raise ArgumentError("--trials", f"must be at least 1, got {args.trials}")
    out = prepare_out(args.out)
    check_output_path(out / "report.md", "--out")
    own = executor is None
    if own:
        executor = make_trial_pool(args.executor, args.address, args.workers, not args.no_progress)
    t0 = time.perf_counter()
    try:
        built: dict[str, Any] = {"commands": [], "files": {}}
        if set(args.experiments) & {"compare", "stress", "checker", "onpolicy_50"}:
            built = _build_artefacts(args, prepare_out(out / "artefacts"))
            write_atomic(out / "artefacts" / "built.json", json.dumps(built, indent=1) + "\n")
        parser = argparse.ArgumentParser(prog="m4c eval")
        sub = parser.add_subparsers(dest="experiment")
        for name in args.experiments:
            add_experiment_parser(sub, name)
        written = {}
        for name in args.experiments:
            eargs = parser.parse_args([name, *_argv(name, args, out)])
            eargs.command = "eval"
            eargs.executor, eargs.address, eargs.workers = args.executor, args.address, args.workers
            if not args.no_progress:
                print(f"== {name}: {experiment(name).title}", flush=True)
            written[name] = run_experiment(experiment(name), eargs, executor)
    finally:
        if own:
            executor.close()
    return write_report(out, written, built, time.perf_counter() - t0, command_line(args))


def main(argv: list[str] | None = None) -> int:
    """``python -m eval.experiments.suite``: the same as ``m4c eval all``."""

    def body() -> int:
        parser = Parser(
            prog="python -m eval.experiments.suite", description=__doc__.splitlines()[0]
        )
        add_arguments(parser)
        parser.set_defaults(_parser=parser, experiment="all")
        return run(parser.parse_args(sys.argv[1:] if argv is None else argv))

    return run_command(body)


if __name__ == "__main__":
    raise SystemExit(main())
