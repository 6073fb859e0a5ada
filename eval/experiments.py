"""``m4c eval NAME``: the paper's experiments, one subcommand each, and ``all`` of them.

Each experiment is also ``python -m eval.NAME``; both run the same code with the same options.
"""

from __future__ import annotations

import argparse
import importlib

from eval.experiment import Experiment, add_common_arguments, run_experiment

# name -> module holding ``EXPERIMENT`` (paper order); ``all`` runs them in this order
EXPERIMENTS: dict[str, str] = {
    "analytical_50": "eval.analytical_50",
    "compare": "eval.compare",
    "stress": "eval.stress",
    "checker": "eval.checker",
    "onpolicy_50": "eval.onpolicy_50",
    "execute_50": "eval.execute_50",
}


def experiment(name: str) -> Experiment:
    """The registered experiment ``name``."""
    return importlib.import_module(EXPERIMENTS[name]).EXPERIMENT


def add_experiment_parser(sub: argparse._SubParsersAction, name: str) -> argparse.ArgumentParser:
    """The parser of one experiment: its own options and the common ones."""
    exp = experiment(name)
    p = sub.add_parser(name, help=exp.title, description=exp.title)
    exp.add_arguments(p)
    add_common_arguments(p, exp)
    p.set_defaults(_parser=p)
    return p


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    for name in EXPERIMENTS:
        add_experiment_parser(sub, name)
    from eval import all as run_all

    p = sub.add_parser("all", help=run_all.__doc__.splitlines()[0])
    run_all.add_arguments(p)
    p.set_defaults(_parser=p)


def run(args: argparse.Namespace) -> int:
    if args.experiment == "all":
        from eval import all as run_all

        return run_all.run(args)
    written = run_experiment(experiment(args.experiment), args)
    print(f"wrote {written.table}")
    print(written.table.read_text(encoding="utf-8"))
    return 0
