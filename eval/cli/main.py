"""The ``m4c`` command line: one subcommand per module of this package.

Each command module has ``add_arguments(parser)`` and ``run(args) -> int`` and imports nothing
heavy at its top level; a subcommand's arguments are added when it runs or shows its help, so
``m4c --help`` stays fast and heavy modules (torch, the planners) are imported only by the
subcommand that needs them. Every output path is checked before the work starts and written
atomically (a temporary file, then a rename), so an interrupted run leaves no file half-written.
Exit codes and one-line errors: `eval.command`.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Sequence

from eval.command import Parser, run_command

DESCRIPTION = (
    "Manip4Care+: plan the motion of a UR5 robot that holds a person's arm by the forearm, "
    "execute it in a physics simulation, export the scene as a URDF, and build, train and "
    "evaluate a learned validity checker."
)

# (name, module, one-line help), in the order of ``m4c --help``
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("plan", "eval.cli.plan", "plan a motion of the arm on a scene"),
    ("execute", "eval.cli.execute", "plan, then execute in a physics simulation under disturbance"),
    (
        "bathe",
        "eval.cli.bathe",
        "bed bathing: a second robot wipes the arm, the holder repositions it between rounds",
    ),
    ("view", "eval.cli.view", "write an offline HTML page that animates a plan or an execution"),
    (
        "export-urdf",
        "eval.cli.export_urdf",
        "write the whole system (robot, arm, scene) as one URDF",
    ),
    (
        "export-trajectory",
        "eval.cli.export_trajectory",
        "write a plan's robot trajectory for a UR robot: rosbag2, FollowJointTrajectory goal, CSV",
    ),
    ("dataset", "eval.cli.dataset", "generate a labelled dataset for the learned checker"),
    ("train", "eval.cli.train", "train the learned checker on one or more datasets"),
    (
        "evaluate",
        "eval.cli.evaluate",
        "evaluate a trained checker on a dataset (e.g. a held-out seed)",
    ),
    ("grasp", "eval.cli.grasp", "choose the grasp that leaves the most of the arm's range valid"),
    (
        "eval",
        "eval.cli.experiment",
        "run an experiment of the paper: results.json, table.md, plots",
    ),
)


class _Version(argparse.Action):
    """``--version``: the package's version and the git commit, found only when asked."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: object) -> None:
        super().__init__(
            option_strings,
            dest,
            nargs=0,
            default=argparse.SUPPRESS,
            help="print the version and commit",
        )

    def __call__(self, parser: argparse.ArgumentParser, *args: object) -> None:
        from eval.provenance import version_text

        print(f"{parser.prog} {version_text()}")
        parser.exit()


def _deferred(module: str):
    return lambda p: importlib.import_module(module).add_arguments(p)


def build_parser() -> argparse.ArgumentParser:
    """The whole parser; each subcommand's arguments are added only once it is used."""
    parser = Parser(prog="m4c", description=DESCRIPTION)
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        p = sub.add_parser(name, help=help_text)
        p.deferred = _deferred(module)
        p.description = help_text[0].upper() + help_text[1:] + "."  # its --help opens with it
    return parser


def _dispatch(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    module = {name: m for name, m, _ in COMMANDS}[args.command]
    return int(importlib.import_module(module).run(args))


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit code (`eval.command`)."""
    return run_command(lambda: _dispatch(argv))


if __name__ == "__main__":
    raise SystemExit(main())
