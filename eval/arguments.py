"""Argument types shared by the command line and the experiments: a bad value is a usage error
naming the option, raised before any work."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from eval.output import check_output_path
from toolkit import ArgumentError, StateError

THRESHOLD_NAMES: tuple[str, ...] = ("f1", "recall")  # learn.THRESHOLD_NAMES, without torch


def number(text: str, kind: type, test: Callable[[Any], bool], what: str) -> Any:
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not test(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    return number(text, int, lambda v: v >= 1, "a whole number >= 1")


def count(text: str) -> int:
    return number(text, int, lambda v: v >= 0, "a whole number >= 0")


def positive(text: str) -> float:
    return number(text, float, lambda v: 0 < v < float("inf"), "a positive number")


def nonnegative(text: str) -> float:
    return number(text, float, lambda v: 0 <= v < float("inf"), "a number >= 0")


def recall_target(text: str) -> float:
    return number(
        text, float, lambda v: 0 < v < 1, "a recall strictly between 0 and 1, such as 0.98"
    )


def threshold(text: str) -> str | float:
    if text in THRESHOLD_NAMES:
        return text
    return number(text, float, lambda v: 0 <= v <= 1, "f1, recall, or a probability in [0, 1]")


def state_vector(text: str, name: str) -> Any:
    import numpy as np

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as exc:
        raise StateError(f"expected comma-separated numbers, got {text!r}", name) from exc
    return np.array(values)


def check_outputs(*outputs: tuple[str, str | None]) -> None:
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


# -- argument groups that several commands and experiments take, defined once here -------------
def add_checkpoints(
    parser: argparse.ArgumentParser, required: bool = False, what: str = ""
) -> None:
    """``--checkpoint [SCENE=]PATH``, repeated: one checkpoint for every scene, or one per scene
    (`eval.experiments.comparison.checkpoints_by_scene` reads them)."""
    parser.add_argument(
        "--checkpoint",
        action="append",
        required=required,
        metavar="[SCENE=]PATH",
        help=what or "learned-checker checkpoint for every scene, or for one (repeat)",
    )


def add_threshold(parser: argparse.ArgumentParser, default: str | None = None) -> None:
    """``--threshold f1|recall|P``: the learned checker's operating point."""
    parser.add_argument(
        "--threshold",
        type=threshold,
        default=default,
        help="the checker's operating point: f1 or recall (stored in the checkpoint), or a "
        f"probability in [0, 1] (default{' with a checker' if default is None else ''}: "
        f"{default or 'f1'})",
    )


def add_time_limits(
    parser: argparse.ArgumentParser, default_s: float | None = None, mppi: bool = True
) -> None:
    """``--time-limit S`` (and ``--mppi-time-limit S``): planning time limits [s]."""
    text = "per plan [s]" + (" (default: the planner's)" if default_s is None else "")
    parser.add_argument("--time-limit", type=positive, default=default_s, help=text)
    if mppi:
        parser.add_argument(
            "--mppi-time-limit", type=positive, help="MPPI's, per plan [s] (default 30)"
        )


def check_checker_options(
    checker: str | None, threshold: str | float | None, planner: Any = None
) -> None:
    """``--threshold`` only with ``--checker``, and ``--checker`` only for a ``planner``
    (`planners.registry.PlannerSpec`, if given) that can use one."""
    if checker is None and threshold is not None:
        raise ArgumentError("--threshold", "needs --checker CHECKPOINT")
    if checker is not None and planner is not None and not planner.uses_checker:
        raise ArgumentError("--checker", f"{planner.name} cannot use a learned checker")


def checkpoint_path(checker: str, scene: str) -> str:
    """The checkpoint file ``--checker`` names: ``builtin`` is the one shipped for ``scene``
    (`learn.pretrained`), anything else a path."""
    from learn.pretrained import BUILTIN, pretrained_checkpoint

    return str(pretrained_checkpoint(scene)) if checker == BUILTIN else checker


def learned_checker(checker: str | None, threshold: str | float | None, scene: str) -> Any:
    """The learned checker ``--checker`` and ``--threshold`` name (the F1 threshold by default),
    checked against ``scene`` (`checkpoint_path`); None without ``--checker``."""
    check_checker_options(checker, threshold)
    if checker is None:
        return None
    from learn.checker import LearnedChecker

    path = checkpoint_path(checker, scene)
    return LearnedChecker(path, "f1" if threshold is None else threshold, scene=scene)
