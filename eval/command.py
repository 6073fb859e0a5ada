"""Running one command of the command line: its parser, its exit codes, its errors on one line.

Exit codes: 0 done; 1 a well-formed query that was not solved (its result is printed); 2 an error
the user can fix (a bad scene, state, name, input file or output path), printed on one line; 3 an
unexpected error (a bug), on one line; 130 interrupted (Ctrl-C), on one line; 141 the reader of
stdout went away (a closed pipe: nothing printed, as Unix tools end). `m4c` and every
``python -m eval.experiments.NAME`` run through `run_command`.
"""

from __future__ import annotations

import argparse
import copy
import os
import re
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any, NoReturn

from toolkit import ArgumentError, ToolkitError

EXIT_UNSOLVED = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3  # an unexpected exception: a bug, not a failed query
EXIT_INTERRUPTED = 130  # 128 + SIGINT, as shells report it
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: the reader closed the pipe (``m4c plan | head -3``)
# a value, not an option: a negative number or a comma-separated list that starts with one
# (``--start -1.44,-1.2,...``: every real UR5 state has negative angles)
_NUMBER = r"-?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?"
NEGATIVE_VALUE = re.compile(rf"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,\s*{_NUMBER})*,?$")


class HelpFormatter(argparse.HelpFormatter):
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


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are `ArgumentError`s (one line, exit code 2).

    A subcommand's parser may hold ``deferred``: the function that adds its arguments, called
    the first time the parser parses or formats its help, so that building the whole parser
    imports only what the chosen subcommand needs.
    """

    deferred: Callable[[argparse.ArgumentParser], None] | None = None

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        # argparse takes "-1.44,0.2" for an option; this one takes it for a value (its options
        # never look like negative numbers)
        self._negative_number_matcher = NEGATIVE_VALUE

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


def _close_progress_bars() -> None:
    """End the lines of interrupted tqdm bars, so that the last message starts a line."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
        if not bar.disable and not hasattr(bar, "last_print_t"):
            bar.fp.write("\n")  # interrupted while drawing itself: close() would not end it
        bar.close()


def _quiet_stdout() -> None:
    """Point stdout at /dev/null: what is still buffered for a closed pipe is dropped, quietly
    (as Unix tools end when their reader goes), instead of failing again at exit."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout is not a file (a test's capture)
        pass
    finally:
        os.close(devnull)


def run_command(body: Callable[[], int], prog: str = "m4c") -> int:
    """``body()``'s exit code, with errors and Ctrl-C on one line each, prefixed ``prog:``.

    A `ToolkitError`, `ValueError` or `OSError` is the user's to fix (exit 2); any other exception
    is a bug (exit 3, never 1, "not solved"); Ctrl-C ends it with exit code 130. While it runs,
    SIGINT raises `KeyboardInterrupt` in this process only: forked workers (dataset generation,
    OMPL's guarded search) ignore it and are stopped by this process.
    """
    pid = os.getpid()

    def on_sigint(signum: int, frame: object) -> None:
        if os.getpid() == pid:
            raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, on_sigint) if main_thread else None
    try:
        try:
            code = int(body())
            sys.stdout.flush()  # a closed pipe shows here, not at the interpreter's exit
            return code
        except BrokenPipeError:
            _quiet_stdout()
            return EXIT_BROKEN_PIPE
        except (ToolkitError, ValueError, OSError) as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        except Exception as exc:  # never exit 1 ("not solved") for a bug
            first = (str(exc).strip().splitlines() or [""])[0]
            print(
                f"{prog}: internal error (a bug, please report it): {type(exc).__name__}: {first}",
                file=sys.stderr,
            )
            return EXIT_INTERNAL
    except KeyboardInterrupt:
        _close_progress_bars()
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous)
