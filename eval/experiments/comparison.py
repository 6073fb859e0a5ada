"""Planner-comparison tables shared by ``compare``, ``stress``, ``onpolicy_50`` and
``execute_50``: trial records summarised per group, our columns beside the paper's, the plots.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from eval import arguments as arg
from eval.experiments import plots
from eval.experiments.tables import (
    NA,
    count,
    describe,
    fmt_count,
    fmt_ms,
    fmt_value,
    groups,
    markdown,
    values,
)
from eval.experiments.trials import PLANNER_LABELS, runnable, system_of
from toolkit import ArgumentError, UnknownNameError

# per-trial metrics summarised per group: successes are counted, the rest described; those of
# the motion only over the trials whose initial plan succeeded (a task that never started has
# no motion to measure), the others over every trial
COUNTED = ("task_success", "initial_plan_success")
OVER_ALL = (
    "initial_planning_time_s",
    "total_planning_time_s",
    "ee_displacement_m",
    "projection_calls",
    "checker_acceptance_rate",
)
OVER_PLANNED = (
    "executed_time_s",
    "ee_move_distance_m",
    "goal_error_m",
    "max_contact_pos_error_m",
    "max_contact_rot_error_rad",
    "joint_limit_violation_fraction",
    "replans",
    "repairs",
    "peak_grasp_force_n",
    "min_clearance_m",
    "max_rom_overshoot_rad",
)
DESCRIBED = OVER_ALL + OVER_PLANNED


@dataclass(frozen=True)
class Column:
    """A table column: our statistic of ``key``, then the paper's ``paper_key`` beside it.

    Attributes:
        header: Column heading.
        key: The summary key (a `COUNTED` or `DESCRIBED` metric).
        digits: Decimals.
        paper_key: The paper's key in its table (None: the paper has no such column).
        stat: ``ms`` (mean ± std), ``max`` or ``mean`` for described metrics.
    """

    header: str
    key: str
    digits: int = 3
    paper_key: str | None = None
    stat: str = "ms"


def add_planner_arguments(p: argparse.ArgumentParser, planners: Sequence[str]) -> None:
    """``--planners``, ``--checkpoint``, ``--threshold``, ``--time-limit``, ``--mppi-time-limit``,
    ``--disturbance`` and ``--plan-only``."""
    p.add_argument(
        "--planners",
        nargs="+",
        default=list(planners),
        choices=runnable(),
        help=f"default: {' '.join(planners)}",
    )
    arg.add_checkpoints(p, what="checkpoint of the learned filter, for every scene or one (repeat)")
    arg.add_threshold(p, default="f1")
    arg.add_time_limits(p)
    p.add_argument("--disturbance", help="execution disturbance (default: tremor)")
    p.add_argument("--plan-only", action="store_true", help="plan without executing")


def checkpoints_by_scene(
    specs: Sequence[str] | None, scenes: Sequence[str], needed: bool, flag: str = "--checkpoint"
) -> dict[str, str]:
    """``{scene argument: checkpoint path}`` from ``PATH`` (every scene) and ``SCENE=PATH``; a
    built-in scene without one takes the checker shipped for it (`learn.pretrained`) where
    ``needed``.

    Raises:
        ArgumentError: a missing file, a scene not run, or no checkpoint for a scene that needs one.
    """
    names = {s: system_of(s).scene.name for s in scenes}
    out: dict[str, str] = {}
    for spec in specs or ():
        scene, sep, path = spec.rpartition("=")
        if not Path(path).is_file():
            raise ArgumentError(flag, f"no such checkpoint file: {path}")
        targets = [s for s in scenes if not sep or scene in (s, names[s])]
        if sep and not targets:
            raise ArgumentError(flag, f"scene {scene!r} is not among --scenes {' '.join(scenes)}")
        for s in targets:
            out[s] = path
    missing = [s for s in scenes if s not in out]
    if needed and missing:  # the checker shipped for a built-in scene (learn.pretrained)
        from learn.pretrained import PRETRAINED_SCENES, pretrained_checkpoint

        for s in [s for s in missing if names[s] in PRETRAINED_SCENES and s == names[s]]:
            out[s] = str(pretrained_checkpoint(names[s]))
        missing = [s for s in scenes if s not in out]
    if needed and missing:
        raise ArgumentError(
            flag,
            f"needed (learned-filter planner) for {', '.join(missing)}: no checker is shipped "
            "for a scene of one's own",
        )
    return out


def check_disturbances(names: Sequence[str]) -> None:
    """Raise `UnknownNameError` for a disturbance the execution does not have."""
    from toolkit.physics import DISTURBANCES

    for name in names:
        if name not in DISTURBANCES:
            raise UnknownNameError("disturbance", name, DISTURBANCES)


def time_limit(args: argparse.Namespace, planner: str) -> float | None:
    """The planning time limit of a planner label from ``--time-limit``/``--mppi-time-limit``."""
    for flag, v in (("--time-limit", args.time_limit), ("--mppi-time-limit", args.mppi_time_limit)):
        if v is not None and not v > 0:
            raise ArgumentError(flag, f"must be a positive number of seconds, got {v}")
    return args.mppi_time_limit if planner == "mppi" else args.time_limit


def with_derived_rows(
    rows: list[dict[str, Any]], records: list[dict[str, Any]], keys: Sequence[str]
) -> list[dict[str, Any]]:
    """``rows`` and, after each MPPI row, the derived row of its trials whose goals the original's
    goal filter admits (``mppi-paper``: MPPI on the original's kind of goals)."""
    out = []
    for row in rows:
        out.append(row)
        if row.get("planner") != "mppi":
            continue
        mine = [
            {**r, "planner": "mppi-paper"}
            for r in records
            if all(r.get(k) == row[k] for k in keys) and r.get("original_goal_admitted")
        ]
        out += summarize(mine, keys) if mine else []
    return out


def summarize(records: list[dict[str, Any]], keys: Sequence[str]) -> list[dict[str, Any]]:
    """One row per group of ``keys``: successes counted, the other metrics described (those of
    `OVER_PLANNED` over the trials whose initial plan succeeded)."""
    rows = []
    for key, rs in groups(records, *keys).items():
        row: dict[str, Any] = dict(zip(keys, key, strict=True))
        row["trials"] = len(rs)
        for k in COUNTED:
            row[k] = count(rs, k)
        planned = [r for r in rs if r.get("initial_plan_success")]
        for k in OVER_ALL:
            row[k] = describe(values(rs, k))
        for k in OVER_PLANNED:
            row[k] = describe(values(planned, k))
        rows.append(row)
    return rows


def _cell(row: dict[str, Any], col: Column) -> str:
    v = row.get(col.key)
    if col.key in COUNTED:
        return fmt_count(v)
    if v is None:
        return NA
    return fmt_ms(v, col.digits) if col.stat == "ms" else fmt_value(v[col.stat], col.digits)


def _paper_cell(ref: dict[str, Any] | None, col: Column) -> str:
    v = None if ref is None else ref.get(col.paper_key)  # type: ignore[arg-type]
    if v is None:
        return NA
    return fmt_count(v) if col.key in COUNTED else fmt_ms(v, col.digits)


def comparison_table(
    rows: list[dict[str, Any]],
    keys: Sequence[str],
    columns: Sequence[Column],
    paper: Callable[[dict[str, Any]], dict[str, Any] | None],
) -> str:
    """A Markdown table: the group keys, then each column with the paper's beside it where the
    paper has that column (``paper(row)``: the paper's entry for the row, or None)."""
    header = [("planner" if k == "planner" else k) for k in keys]
    for c in columns:
        header += [c.header, "paper"] if c.paper_key else [c.header]
    body = []
    for row in rows:
        ref = paper(row)
        cells = [PLANNER_LABELS[row[k]].display if k == "planner" else str(row[k]) for k in keys]
        for c in columns:
            cells.append(_cell(row, c))
            if c.paper_key:
                cells.append(_paper_cell(ref, c))
        body.append(cells)
    note = (
        "Mean ± sample standard deviation over the trials; the motion's metrics (move distance, "
        "contact error, execution, replans, grasp force) over the trials whose initial plan "
        "succeeded."
    )
    return markdown(header, body) + "\n\n" + note


def label(row: dict[str, Any], keys: Sequence[str]) -> str:
    """A group's name in plots: ``planner / scene [/ ...]``."""
    return " / ".join(str(row[k]) for k in keys)


def comparison_plots(
    records: list[dict[str, Any]],
    rows: list[dict[str, Any]],
    keys: Sequence[str],
    paper: Callable[[dict[str, Any]], dict[str, Any] | None],
    success_key: str,
    title: str,
) -> dict[str, Callable[[], Any]]:
    """Planning times (log axis), success bars beside the paper's, contact-error histograms."""
    grouped = list(groups(records, *keys).values())  # in the order of ``rows``
    names = [label(r, keys) for r in rows]
    times = {n: values(rs, "initial_planning_time_s") for n, rs in zip(names, grouped, strict=True)}
    paper_times = {}
    for n, r in zip(names, rows, strict=True):
        ref = paper(r)
        t = None if ref is None else ref.get("initial_planning_time_s")
        if t is not None:
            paper_times[n] = t[0]
    errors = {
        n: values(rs, "max_contact_pos_error_m") for n, rs in zip(names, grouped, strict=True)
    }
    return {
        "planning_time.png": partial(
            plots.times_figure, times, f"{title}: initial planning time", paper_times
        ),
        "success.png": partial(
            plots.success_figure,
            names,
            [r[success_key] for r in rows],
            [(paper(r) or {}).get(success_key) for r in rows],
            f"{title}: {success_key.replace('_', ' ')}",
        ),
        "residual_pos.png": partial(
            plots.histogram_figure,
            errors,
            "largest contact position error [m]",
            f"{title}: contact position error",
        ),
    }
