"""The m4c command line: plan, export-urdf, dataset, train, evaluate, and the subcommands of the
`SUBCOMMANDS` table.

Exit codes: 0 done; 1 a well-formed query that was not solved (its result is printed); 2 an error
the user can fix (a bad scene, state, name, input file or output path), printed on one line; 3 an
unexpected error (a bug), on one line; 130 interrupted (Ctrl-C), on one line. Every output path
is checked before the work starts and written atomically (a temporary file, then a rename), so an
interrupted run leaves no file half-written. A subcommand's arguments are added when it runs or
shows its help, so heavy modules (torch, the planners) are imported only by the subcommand that
needs them.
"""

from __future__ import annotations

import argparse
import copy
import importlib
import json
import os
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from eval.output import check_output_path, write_atomic
from toolkit import ArgumentError, StateError, ToolkitError, export_urdf, load_scene

EXIT_UNSOLVED = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3  # an unexpected exception: a bug, not a failed query
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it
DESCRIPTION = (
    "Manip4Care+: plan the motion of a UR5 robot that holds a person's arm by the forearm, "
    "export the scene as a URDF, and build, train and evaluate a learned validity checker."
)
THRESHOLD_NAMES: tuple[str, ...] = ("f1", "recall")  # learn.THRESHOLD_NAMES, without torch


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("manip4care-plus")
    except PackageNotFoundError:
        return "(not installed)"


class _HelpFormatter(argparse.HelpFormatter):
    """Help that shows each option's default (unless it has none or its text gives it)."""

    @staticmethod
    def _has_default(action: argparse.Action) -> bool:
        no_default = any(action.default is v for v in (None, False, argparse.SUPPRESS))
        return bool(action.option_strings) and not no_default

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if not self._has_default(action) or "default" in text:
            return text
        return f"{text} (default: %(default)s)"

    def _format_action(self, action: argparse.Action) -> str:
        if action.help is None and self._has_default(action):  # an option without help text
            action = copy.copy(action)
            action.help = "default: %(default)s"
        return super()._format_action(action)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are `ArgumentError`s (one line, exit code 2).

    A subcommand's parser may hold ``deferred``: the function that adds its arguments, called
    the first time the parser parses or formats its help, so that building the whole parser
    imports only what the chosen subcommand needs.
    """

    deferred: Callable[[argparse.ArgumentParser], None] | None = None

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def _build(self) -> None:
        if self.deferred is not None:
            add, self.deferred = self.deferred, None
            add(self)

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        self._build()
        return super().parse_known_args(args, namespace)

    def format_help(self) -> str:
        self._build()
        return super().format_help()

    def format_usage(self) -> str:
        self._build()
        return super().format_usage()

    def error(self, message: str) -> NoReturn:
        raise ArgumentError(self.prog, message)


# -- argument types: a bad value is a usage error naming the option, before any work ----------
def _number(text: str, kind: type, test: Callable[[Any], bool], what: str) -> Any:
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not test(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    return _number(text, int, lambda v: v >= 1, "a whole number >= 1")


def _count(text: str) -> int:
    return _number(text, int, lambda v: v >= 0, "a whole number >= 0")


def _positive(text: str) -> float:
    return _number(text, float, lambda v: 0 < v < float("inf"), "a positive number")


def _nonnegative(text: str) -> float:
    return _number(text, float, lambda v: 0 <= v < float("inf"), "a number >= 0")


def _recall_target(text: str) -> float:
    return _number(
        text, float, lambda v: 0 < v < 1, "a recall strictly between 0 and 1, such as 0.98"
    )


def _threshold(text: str) -> str | float:
    if text in THRESHOLD_NAMES:
        return text
    return _number(text, float, lambda v: 0 <= v <= 1, "f1, recall, or a probability in [0, 1]")


def _vector(text: str, name: str) -> Any:
    import numpy as np

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as exc:
        raise StateError(f"expected comma-separated numbers, got {text!r}", name) from exc
    return np.array(values)


def _check_outputs(*outputs: tuple[str, str | None]) -> None:
    """Check every given output path, as ``(flag, path)``, before any work; two options may not
    name the same file.

    Raises:
        OutputPathError: a path that cannot be written.
        ArgumentError: two options naming one file.
    """
    seen: dict[Path, str] = {}
    for flag, path in outputs:
        if path is None:
            continue
        key = check_output_path(path, flag).resolve()
        if key in seen:
            raise ArgumentError(flag, f"{path} is also the file of {seen[key]}")
        seen[key] = flag


# -- subcommand arguments --------------------------------------------------------------------------
def _subcommand(
    sub: argparse._SubParsersAction, name: str, help_text: str, add: Callable[[Any], None]
) -> None:
    p = sub.add_parser(name, help=help_text)
    p.deferred = add


def _plan_arguments(p: argparse.ArgumentParser) -> None:
    from planners.plan import GOAL_MODES
    from planners.registry import PLANNERS, all_of, planner_names

    groups: dict[tuple[str, ...], list[str]] = {}
    for spec in PLANNERS.values():
        groups.setdefault(spec.spaces, []).append(spec.name)
    spaces = "; ".join(
        f"{n[0]}{' etc.' * (len(n) > 1)}: {'|'.join(sp)}" for sp, n in groups.items()
    )
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("--seed", type=int, default=0, help="the planner's random seed")
    p.add_argument("--start", help="start state: 10 comma-separated angles [rad] (default: rest)")
    p.add_argument(
        "--project-start",
        action="store_true",
        help="project a start off the contact manifold (default: refuse it; the JSON's "
        "stats.start_change_rad records the change)",
    )
    p.add_argument(
        "--project-goal",
        action="store_true",
        help="project a --goal-mode state goal off the contact manifold (default: refuse it)",
    )
    p.add_argument("--goal", help="goal state: 10 comma-separated angles [rad] (default: sampled)")
    p.add_argument("--goal-seed", type=int, help="seed of the goal sampler (default: --seed)")
    p.add_argument(
        "--goal-mode",
        default="arm",
        choices=GOAL_MODES,
        help="arm: reach the goal's arm angles, the robot in any posture that holds them; "
        "state: reach the goal state exactly, robot joints included",
    )
    p.add_argument(
        "--planner",
        default="crrtc",
        choices=planner_names(),
        help="crrtc (the paper's constrained RRT-Connect), mppi, or an OMPL planner",
    )
    p.add_argument(
        "--space",
        choices=all_of("spaces"),
        help=f"where the planner searches (default: the planner's first): {spaces}",
    )
    p.add_argument(
        "--projector",
        default="analytic",
        choices=all_of("projectors"),
        help="how states are brought onto the contact manifold (the states where the gripper "
        "holds the arm): analytic solves the robot in closed form for the arm's angles; "
        "dls and handshake iterate on every joint (crrtc's joint space needs one of these)",
    )
    p.add_argument(
        "--time-limit",
        type=_positive,
        default=None,
        help="search time limit [s] (default: the planner's, 30 for mppi, else 10)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")
    p.add_argument("-o", "--output", metavar="FILE.json", help="also write the JSON result here")
    p.add_argument(
        "--view", metavar="FILE.html", help="also write an offline HTML animation of the path"
    )
    p.add_argument(
        "--timed",
        action="store_true",
        help="time the path with toppra under the scene's [timing] limits (JSON: trajectory)",
    )
    p.add_argument("--checker", metavar="CHECKPOINT", help="learned checker (from m4c train)")
    p.add_argument(
        "--checker-mode",
        choices=all_of("checker_modes"),
        help="how the learned checker takes part (default: filter with --checker, else off; "
        "OMPL planners: no bias)",
    )
    p.add_argument(
        "--threshold",
        type=_threshold,
        help="the checker's operating point: f1 or recall (stored in the checkpoint), or a "
        "probability in [0, 1] (default with --checker: f1)",
    )


def _add_plan(sub: argparse._SubParsersAction) -> None:
    _subcommand(sub, "plan", "plan a motion of the arm on a scene", _plan_arguments)


def _dataset_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("--positives", type=_positive_int, default=5000, help="valid states")
    p.add_argument("--negatives", type=_count, default=25000, help="invalid states")
    p.add_argument("--seed", type=int, default=0, help="seed of the samples")
    p.add_argument("--workers", type=_positive_int, default=2, help="processes (or Ray CPUs)")
    p.add_argument(
        "--executor",
        default="local",
        choices=("local", "ray"),
        help="local processes, or Ray (--address HOST:PORT, else a local Ray)",
    )
    p.add_argument("--address", help="Ray cluster HOST:PORT (with --executor ray)")
    p.add_argument("-o", "--output", required=True, help=".npz file to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout, only")


def _add_dataset(sub: argparse._SubParsersAction) -> None:
    help_text = "generate a labelled dataset for the learned checker"
    _subcommand(sub, "dataset", help_text, _dataset_arguments)


def _train_arguments(p: argparse.ArgumentParser) -> None:
    from learn.model import FEATURES
    from learn.train import TrainConfig

    d = TrainConfig()
    p.add_argument("--data", nargs="+", required=True, help="dataset .npz file(s)")
    p.add_argument("-o", "--output", required=True, help="checkpoint file to write")
    p.add_argument("--epochs", type=_positive_int, default=d.epochs)
    p.add_argument("--batch-size", type=_positive_int, default=d.batch_size)
    p.add_argument("--lr", type=_positive, default=d.lr, help="learning rate")
    p.add_argument("--weight-decay", type=_nonnegative, default=d.weight_decay)
    p.add_argument(
        "--pos-weight", type=_positive, default=None, help="default: negatives/positives"
    )
    p.add_argument(
        "--recall-target",
        type=_recall_target,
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
        type=_positive_int,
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


def _add_train(sub: argparse._SubParsersAction) -> None:
    help_text = "train the learned checker on one or more datasets"
    _subcommand(sub, "train", help_text, _train_arguments)


def _evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True, help="checkpoint written by m4c train")
    p.add_argument("--data", nargs="+", required=True, help="dataset .npz file(s)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    help_text = "evaluate a trained checker on a dataset (e.g. a held-out seed)"
    _subcommand(sub, "evaluate", help_text, _evaluate_arguments)


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-urdf", help="write the whole system (robot, arm, scene) as one URDF")
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("-o", "--output", required=True, help="URDF file to write")
    p.add_argument(
        "--mesh-dir",
        metavar="DIR",
        help="copy the robot's meshes into DIR and name them by paths relative to the URDF, so "
        "the URDF and DIR can be moved together (default: absolute paths on this machine)",
    )


# Subcommands that live in their own modules: (name, module, one-line help). Each module has
# ``add_arguments(parser)`` and ``run(args) -> int`` and imports nothing heavy at its top level,
# so that ``m4c --help`` stays fast.
SUBCOMMANDS: tuple[tuple[str, str, str], ...] = (
    ("view", "eval.view", "write an offline HTML page that animates a plan or an execution"),
    ("grasp", "eval.grasp", "choose the grasp that leaves the most of the arm's range valid"),
    ("execute", "eval.execute", "plan, then execute in a physics simulation under disturbance"),
    ("eval", "eval.experiments", "run an experiment of the paper: results.json, table.md, plots"),
)


def _module_arguments(module: str) -> Callable[[argparse.ArgumentParser], None]:
    return lambda p: importlib.import_module(module).add_arguments(p)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="m4c", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_plan(sub)
    _add_export(sub)
    _add_dataset(sub)
    _add_train(sub)
    _add_evaluate(sub)
    for name, module, help_text in SUBCOMMANDS:
        _subcommand(sub, name, help_text, _module_arguments(module))
    for action in sub._choices_actions:  # each subcommand's --help opens with its one-liner
        p = sub.choices[action.dest]
        if p.description is None and action.help:
            p.description = action.help[0].upper() + action.help[1:] + "."
    return parser


# -- plan ---------------------------------------------------------------------------------------
def _checker_summary(args: argparse.Namespace, checker: Any, mode: str, stats: dict) -> dict | None:
    """What the learned checker did, for the text and the JSON (None without a checker)."""
    if checker is None:
        return None
    counts = {
        k: int(stats.get(k, 0))
        for k in (
            "checker_states",
            "offered",
            "checker_accepted",
            "checker_rejected",
            "analytic_rejected",
        )
    }
    return {
        "checkpoint": args.checker,
        "mode": mode,
        "threshold": args.threshold if args.threshold is not None else "f1",
        "threshold_value": float(checker.threshold),
        **counts,
    }


def _nodes(n: int) -> str:
    return f"{n} node" + "s" * (n != 1)


def _summary(out: dict) -> str:
    """The plan's result in words: what planned, the outcome, the search, the checker."""
    lines = [
        f"scene {out['scene']}, seed {out['seed']}: planner {out['planner']}, space "
        f"{out['space']}, projector {out['projector']}"
    ]
    ms = out["planning_time_s"] * 1e3
    if out["success"]:
        lines.append(
            f"solved in {ms:.1f} ms: {out['waypoints']} waypoints; contact error at most "
            f"{out['max_contact_pos_error_m']:.2e} m, {out['max_contact_rot_error_rad']:.2e} rad"
        )
    else:
        lines.append(f"not solved ({ms:.1f} ms): {out['reason']}")
    if out.get("trajectory"):
        lines.append(f"timed (toppra): {out['trajectory']['duration_s']:.2f} s of motion")
    trees = out["tree_sizes"]
    if len(trees) == 2:
        lines.append(f"search trees: {_nodes(trees[0])} from the start, {trees[1]} from the goal")
    elif trees:
        lines.append(f"search trees: {', '.join(map(_nodes, trees))}")
    if out["projection_calls"]:
        lines.append(
            f"projections onto the contact manifold: {out['projection_successes']} of "
            f"{out['projection_calls']} succeeded"
        )
    c = out["checker"]
    if c is None:
        lines.append("learned checker: none (the analytical validity test judged every state)")
    else:
        lines.append(
            f"learned checker {c['checkpoint']}: mode {c['mode']}, threshold {c['threshold']} = "
            f"{c['threshold_value']:.3f}; {c['checker_states']} states scored, "
            f"{c['checker_accepted']} accepted and {c['checker_rejected']} rejected by it, "
            f"{c['analytic_rejected']} rejected before it by the analytical test"
        )
    return "\n".join(lines)


def _where(out: dict, args: argparse.Namespace) -> list[str]:
    """Where the path went, or how to get it."""
    lines = []
    if args.output:
        lines.append(f"result and path written to {args.output} (JSON)")
    if args.view:
        lines.append(
            f"animation written to {args.view}: open it in a browser"
            if out["outputs"]["view"]
            else f"no path, so no animation written to {args.view}"
        )
    if out["success"] and not args.output:
        hints = ["--json prints it", "-o FILE.json saves it"]
        if not args.view:
            hints.append("--view FILE.html animates it")
        lines.append(f"the path's {out['waypoints']} waypoints: {', '.join(hints)}")
    return lines


def _viewer() -> Callable[..., Path]:
    try:
        from eval.view import write_view
    except ImportError as exc:
        raise ArgumentError("--view", f"the viewer is not available ({exc})") from exc
    return write_view


def run_plan(args: argparse.Namespace) -> int:
    import numpy as np

    from planners.goals import sample_goal
    from planners.plan import plan
    from planners.registry import planner_spec
    from toolkit import CoupledSystem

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
    _check_outputs(("-o", args.output), ("--view", args.view))
    write_view = _viewer() if args.view else None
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

        threshold = "f1" if args.threshold is None else args.threshold
        checker = LearnedChecker(args.checker, threshold, scene=system.scene.name)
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
        project_start=args.project_start,
        project_goal=args.project_goal,
    )
    if args.timed and result.success:
        import dataclasses

        from planners.timing import time_parameterize

        result = dataclasses.replace(result, trajectory=time_parameterize(system, result.path))
    out = result.to_json()
    mode = str(getattr(options, "checker_mode", "off"))
    out["checker"] = _checker_summary(args, checker, mode, out["stats"])
    view = args.view if args.view and result.success else None
    out["outputs"] = {"json": args.output, "view": view}
    if view:
        title = f"{system.scene.name}: {args.planner}, seed {args.seed}"
        traj = result.trajectory
        states, times = (result.path, None) if traj is None else (traj.positions, traj.times_s)
        write_view(system, states, view, times_s=times, title=title, flag="--view")
    if args.output:
        write_atomic(args.output, json.dumps(out), "-o")
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print("\n".join([_summary(out), *_where(out, args)]))
    return 0 if result.success else EXIT_UNSOLVED


def run_export(args: argparse.Namespace) -> int:
    check_output_path(args.output, "-o")
    path = export_urdf(load_scene(args.scene), args.output, mesh_dir=args.mesh_dir)
    print(f"wrote {path}" + (f" and its meshes under {args.mesh_dir}" if args.mesh_dir else ""))
    return 0


def run_dataset(args: argparse.Namespace) -> int:
    import time

    import numpy as np

    from learn.dataset import Dataset, DatasetConfig, generate_dataset

    output = Dataset.file_path(args.output)  # "-o d" writes d.npz; "-o a_directory" is refused
    _check_outputs(("-o", args.output))
    _check_outputs(("-o", str(output)))
    config = DatasetConfig(positives=args.positives, negatives=args.negatives, workers=args.workers)
    scene = load_scene(args.scene)
    map_fn = None
    if args.executor != "local" or args.address:
        from eval.executor import make_executor

        map_fn = make_executor(args.executor, args.address, args.workers).map
    t0 = time.perf_counter()
    data = generate_dataset(scene, config, seed=args.seed, progress=True, map_fn=map_fn)
    elapsed = time.perf_counter() - t0
    path = write_atomic(output, data.to_bytes(), "-o")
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


def _png_bytes(render: Callable[[Path], object]) -> bytes:
    """The bytes of a figure that ``render`` writes to the path it is given (a temporary one)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "figure.png"
        render(path)
        return path.read_bytes()


def run_train(args: argparse.Namespace) -> int:
    from learn import Dataset, TrainConfig, format_metrics, plot_roc, train
    from learn.checkpoint import checkpoint_bytes

    _check_outputs(("-o", args.output), ("--roc", args.roc), ("--metrics", args.metrics))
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


def run_evaluate(args: argparse.Namespace) -> int:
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


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "plan": run_plan,
    "export-urdf": run_export,
    "dataset": run_dataset,
    "train": run_train,
    "evaluate": run_evaluate,
}


def _run(argv: Sequence[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command in COMMANDS:
            return COMMANDS[args.command](args)
        module = dict((n, m) for n, m, _ in SUBCOMMANDS)[args.command]
        return int(importlib.import_module(module).run(args))
    except (ToolkitError, ValueError, OSError) as exc:
        print(f"m4c: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # never exit 1 ("not solved") for a bug
        first = (str(exc).strip().splitlines() or [""])[0]
        print(
            f"m4c: internal error (a bug, please report it): {type(exc).__name__}: {first}",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


def _close_progress_bars() -> None:
    """End the lines of interrupted tqdm bars, so that the last message starts a line."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
        if not bar.disable and not hasattr(bar, "last_print_t"):
            bar.fp.write("\n")  # interrupted while drawing itself: close() would not end it
        bar.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; Ctrl-C ends it with one line and exit code 130.

    While it runs, SIGINT raises `KeyboardInterrupt` in this process only: forked workers
    (dataset generation, OMPL's guarded search) ignore it and are stopped by this process.
    """
    pid = os.getpid()

    def on_sigint(signum: int, frame: object) -> None:
        if os.getpid() == pid:
            raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, on_sigint) if main_thread else None
    try:
        return _run(argv)
    except KeyboardInterrupt:
        _close_progress_bars()
        print("m4c: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous)


if __name__ == "__main__":
    raise SystemExit(main())
