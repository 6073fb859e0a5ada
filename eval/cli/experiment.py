"""``m4c eval NAME``: run an experiment of the paper (results.json, table.md, plots), ``all`` of
them with one report, or one of our own (``bathing``)."""

from __future__ import annotations

import argparse

from eval.experiments import suite
from eval.experiments.frame import run_and_show
from eval.experiments.registry import (
    EXPERIMENTS,
    OWN_EXPERIMENTS,
    add_experiment_parser,
    experiment,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    for name in (*EXPERIMENTS, *OWN_EXPERIMENTS):
        add_experiment_parser(sub, name)
    p = sub.add_parser("all", help=suite.__doc__.splitlines()[0])
    suite.add_arguments(p)
    p.set_defaults(_parser=p)


def run(args: argparse.Namespace) -> int:
    if args.experiment == "all":
        return suite.run(args)
    return run_and_show(experiment(args.experiment), args)
