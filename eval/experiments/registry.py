"""The paper's experiments by name, in the paper's order, and our own: ``m4c eval NAME`` and
``python -m eval.experiments.NAME`` run the same code with the same options."""

from __future__ import annotations

import argparse
import importlib

from eval.experiments.frame import Experiment, experiment_parser

# name -> module holding ``EXPERIMENT`` (paper order); ``m4c eval all`` runs them in this order
EXPERIMENTS: dict[str, str] = {
    "analytical_50": "eval.experiments.analytical_50",
    "compare": "eval.experiments.compare",
    "stress": "eval.experiments.stress",
    "checker": "eval.experiments.checker",
    "onpolicy_50": "eval.experiments.onpolicy_50",
    "execute_50": "eval.experiments.execute_50",
}


# experiments of our own, beyond the paper's (``m4c eval NAME``; not part of ``m4c eval all``)
OWN_EXPERIMENTS: dict[str, str] = {
    "bathing": "eval.experiments.bathing",
}


def experiment(name: str) -> Experiment:
    """The registered experiment ``name`` (the paper's or our own)."""
    return importlib.import_module({**EXPERIMENTS, **OWN_EXPERIMENTS}[name]).EXPERIMENT


def add_experiment_parser(sub: argparse._SubParsersAction, name: str) -> argparse.ArgumentParser:
    """The parser of one experiment: its own options and the common ones."""
    exp = experiment(name)
    return experiment_parser(exp, sub.add_parser(name, help=exp.title, description=exp.title))
