"""The ``m4c`` command line: `main`, its parser, and its exit codes (`eval.command`)."""

from eval.cli.main import COMMANDS, build_parser, main
from eval.command import EXIT_INTERNAL, EXIT_INTERRUPTED, EXIT_UNSOLVED, EXIT_USAGE

__all__ = [
    "COMMANDS",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_UNSOLVED",
    "EXIT_USAGE",
    "build_parser",
    "main",
]
