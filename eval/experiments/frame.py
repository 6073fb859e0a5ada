"""The frame every experiment shares: common options, the trial pool, and the three outputs.

An experiment is an `Experiment`: its own options and a ``run(ctx) -> Outcome``. The frame
parses ``--trials --seed --out --executor --address --workers --scenes --no-progress``, checks
the output directory before any work, runs the experiment's trials through the trial pool
(`eval.experiments.trial_pool`), and writes into ``--out``:

- ``results.json``: every trial with every metric, the summary, the configuration, and the
  provenance (command, executor, package versions, git commit);
- ``table.md``: our numbers with the paper's in the adjacent columns;
- PNG plots.

Same seed, same ``results.json`` and ``table.md`` whatever the trial pool, wall-clock times aside:
`strip_timings` removes them (and the provenance) for a comparison.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import shlex
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from eval.command import Parser, run_command
from eval.output import check_output_path, write_atomic
from eval.provenance import git_state
from toolkit import ArgumentError, OutputPathError

SCHEMA = "m4c-experiment-1"
SCENES: tuple[str, ...] = ("supine", "seated")
VERSIONED = ("numpy", "pin", "coal", "ompl", "torch", "mujoco", "toppra", "ray", "manip4care-plus")
# keys whose values are wall-clock measurements (they differ from run to run)
WALL_CLOCK_KEYS = frozenset(
    {
        "planning_time_s",
        "initial_planning_time_s",
        "total_planning_time_s",
        "wall_time_s",
        "train_time_s",
        "elapsed_s",
        "median_time_us",
        "real_time_factor",
    }
)
# options of the frame that say how to run, not what: kept out of ``config``
_RUN_OPTIONS = ("out", "executor", "address", "workers", "no_progress", "command")


@dataclass(frozen=True)
class Outcome:
    """What an experiment returns to the frame.

    Attributes:
        trials: One JSON-ready record per trial.
        summary: One JSON-ready row per table row.
        table: The body of ``table.md`` (Markdown), the paper's numbers beside ours.
        plots: File name (``*.png``) -> a function that draws that plot (a matplotlib Figure).
        extra: Further top-level sections of ``results.json``.
    """

    trials: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    table: str
    plots: dict[str, Callable[[], Any]] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Context:
    """What ``run`` gets: the parsed options, the trial pool and the output directory."""

    args: argparse.Namespace
    pool: Any
    out: Path
    progress: bool

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], desc: str = "") -> list[Any]:
        """Run ``fn`` on every item through the trial pool; results in item order."""
        return self.pool.map(fn, items, desc=desc)


@dataclass(frozen=True)
class Experiment:
    """One experiment of the paper.

    Attributes:
        name: ``python -m eval.<name>`` and ``m4c eval <name>``.
        title: The table's heading (which table or section of the paper).
        default_trials: The paper's size (``--trials`` default).
        add_arguments: Adds the experiment's own options to a parser.
        run: Runs the experiment.
        trials_are: What ``--trials`` counts, for the table's heading.
    """

    name: str
    title: str
    default_trials: int
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[Context], Outcome]
    trials_are: str = "trials per planner and scene"


@dataclass(frozen=True)
class Written:
    """The files a run wrote."""

    out: Path
    results: Path
    table: Path
    plots: tuple[Path, ...]


def add_common_arguments(parser: argparse.ArgumentParser, exp: Experiment) -> None:
    """The options every experiment takes."""
    parser.add_argument(
        "--trials", type=int, default=exp.default_trials, help=f"default {exp.default_trials}"
    )
    parser.add_argument("--seed", type=int, default=0, help="trial i uses seed SEED + i")
    parser.add_argument("--out", required=True, help="directory for results.json, table.md, *.png")
    parser.add_argument(
        "--scenes", nargs="+", default=list(SCENES), help="scene names or TOML paths"
    )
    parser.add_argument("--executor", choices=("local", "ray"), default="local")
    parser.add_argument("--address", help="Ray cluster HOST:PORT (default: start a local Ray)")
    parser.add_argument(
        "--workers", type=int, default=2, help="local processes, or the CPUs of a local Ray"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def _versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def command_line(args: argparse.Namespace) -> str:
    """``m4c eval NAME`` with every option that differs from its default (``--out`` always):
    a command that reruns the experiment, however it was started."""
    parser = getattr(args, "_parser", None)
    words = ["m4c", "eval", str(getattr(args, "experiment", ""))]
    for action in parser._actions if parser is not None else ():
        if not action.option_strings or action.dest in ("help", "_parser"):
            continue
        value = getattr(args, action.dest, None)
        if value == action.default and action.dest != "out":
            continue
        flag = action.option_strings[-1]
        if action.nargs == 0:  # store_true
            words += [flag] if value else []
        elif isinstance(value, list | tuple) and action.nargs in ("+", "*"):
            words += [flag, *(str(v) for v in value)]
        elif isinstance(value, list | tuple):  # action="append": the flag once per value
            words += [w for v in value for w in (flag, str(v))]
        elif value is not None:
            words += [flag, str(value)]
    return shlex.join(words)


def provenance(args: argparse.Namespace, executor: Any) -> dict[str, Any]:
    """The command, executor, versions and git commit of a run."""
    return {
        "command": command_line(args),
        "argv": list(sys.argv),
        "out": str(args.out),
        "executor": {"name": executor.name, "workers": executor.workers},
        "python": platform.python_version(),
        "versions": _versions(),
        "git": git_state(),
    }


def config_of(args: argparse.Namespace) -> dict[str, Any]:
    """The options that decide the results (not how or where they were run)."""
    return {
        k: v
        for k, v in sorted(vars(args).items())
        if k not in _RUN_OPTIONS and not k.startswith("_")
    }


def jsonable(obj: Any) -> Any:
    """``obj`` with NumPy scalars and arrays as Python values and non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, str):  # numpy scalar or array
        return jsonable(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def strip_timings(doc: Any) -> Any:
    """``doc`` without wall-clock values (`WALL_CLOCK_KEYS`, anywhere) and without the
    provenance: what must be identical for the same seed."""
    if isinstance(doc, dict):
        return {
            k: strip_timings(v)
            for k, v in doc.items()
            if k not in WALL_CLOCK_KEYS and k != "provenance"
        }
    if isinstance(doc, list):
        return [strip_timings(v) for v in doc]
    return doc


def check_common(args: argparse.Namespace) -> None:
    """Reject impossible common options (one typed error naming the option)."""
    if args.trials < 1:
        raise ArgumentError("--trials", f"must be at least 1, got {args.trials}")
    if args.workers < 1:
        raise ArgumentError("--workers", f"must be at least 1, got {args.workers}")
    if args.address and args.executor != "ray":
        raise ArgumentError("--address", "only applies to --executor ray")
    if not args.scenes:
        raise ArgumentError("--scenes", "needs at least one scene")


def prepare_out(out: str | Path, plot_names: Iterable[str] = ()) -> Path:
    """Create ``out`` (and its parents) and check that every output file can be written."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise OutputPathError("exists and is not a directory", str(path), "--out")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(
            f"cannot create the directory ({exc.strerror})", str(path), "--out"
        ) from exc
    for name in ("results.json", "table.md", *plot_names):
        check_output_path(path / name, "--out")
    return path


def heading(exp: Experiment, args: argparse.Namespace) -> str:
    """The table's heading: the experiment's title and the size it ran at, beside the paper's."""
    trials = getattr(args, "trials", None)
    if trials is None:
        return exp.title
    paper = "" if trials == exp.default_trials else f" (the paper: {exp.default_trials})"
    return f"{exp.title}; {exp.trials_are}: {trials}{paper}"


def write_outputs(exp: Experiment, ctx: Context, outcome: Outcome) -> Written:
    """Write ``results.json``, ``table.md`` and the plots of one run."""
    from eval.experiments.plots import (
        finish_plot,  # matplotlib only once there is something to plot
    )

    doc = {
        "schema": SCHEMA,
        "experiment": exp.name,
        "title": exp.title,
        "provenance": provenance(ctx.args, ctx.pool),
        "config": config_of(ctx.args),
        "summary": outcome.summary,
        "trials": outcome.trials,
        **outcome.extra,
    }
    results = write_atomic(ctx.out / "results.json", json.dumps(jsonable(doc), indent=1) + "\n")
    command = doc["provenance"]["command"]
    text = f"# {heading(exp, ctx.args)}\n\n`{command}`\n\n{outcome.table.strip()}\n"
    table = write_atomic(ctx.out / "table.md", text)
    plots = []
    for name, draw in outcome.plots.items():
        plots.append(finish_plot(draw, ctx.out / name))
    return Written(ctx.out, results, table, tuple(plots))


def run_experiment(exp: Experiment, args: argparse.Namespace, pool: Any = None) -> Written:
    """Run ``exp`` with parsed ``args``: on ``pool`` if given (it stays open), else on the
    trial pool the options name (closed at the end)."""
    from eval.experiments.trial_pool import make_trial_pool

    check_common(args)
    out = prepare_out(args.out)
    own = pool is None
    if own:
        pool = make_trial_pool(args.executor, args.address, args.workers, not args.no_progress)
    try:
        ctx = Context(args, pool, out, not args.no_progress)
        outcome = exp.run(ctx)
        return write_outputs(exp, ctx, outcome)
    finally:
        if own:
            pool.close()


def experiment_parser(exp: Experiment, parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``parser`` with ``exp``'s own options and the common ones (`command_line` reads them)."""
    exp.add_arguments(parser)
    add_common_arguments(parser, exp)
    parser.set_defaults(_parser=parser, experiment=exp.name)
    return parser


def run_and_show(exp: Experiment, args: argparse.Namespace) -> int:
    """Run ``exp`` and print where its table is, and the table."""
    written = run_experiment(exp, args)
    print(f"wrote {written.table}")
    print(written.table.read_text(encoding="utf-8"))
    return 0


def main_of(exp: Experiment) -> Callable[[Sequence[str] | None], int]:
    """``main(argv)`` for ``python -m eval.experiments.<name>``: the same as ``m4c eval <name>``."""

    def main(argv: Sequence[str] | None = None) -> int:
        def body() -> int:
            parser = Parser(prog=f"python -m eval.experiments.{exp.name}", description=exp.title)
            args = experiment_parser(exp, parser).parse_args(sys.argv[1:] if argv is None else argv)
            return run_and_show(exp, args)

        return run_command(body)

    return main
