"""Run a call in a forked worker process that is killed if it outlives its deadline.

Native code that loops without returning to Python (OMPL's atlas sampler, for one) cannot be
stopped from inside the process; a forked child can. The child inherits the parent's memory
(copy on write), so the call needs no pickling, only its result does. The child leaves with
``os._exit`` after sending its result, so no atexit handler (nanobind's leak report among them)
runs there.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import os
import signal
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class DeadlineOutcome(Generic[T]):
    """What came back from the worker.

    Attributes:
        value: The call's return value, or None if it did not return.
        killed: True when the worker was still running at the deadline and was killed.
        error: The exception the call raised, as text (``""`` if none), or why the worker died.
    """

    value: T | None
    killed: bool
    error: str = ""


def _child(fn: Callable[[], object], conn: multiprocessing.connection.Connection) -> None:
    try:
        conn.send((fn(), ""))
    except BaseException as e:  # report everything: the parent must never wait for nothing
        conn.send((None, f"{type(e).__name__}: {e}"))
    finally:
        conn.close()


def run_with_hard_deadline(fn: Callable[[], T], timeout_s: float) -> DeadlineOutcome[T]:
    """Call ``fn()`` in a forked child; kill the child if it has not answered in ``timeout_s``
    [s].

    The child is made with ``os.fork``, not a ``multiprocessing.Process``: a daemonic process
    (a ``multiprocessing.Pool`` worker, for one) may not start processes of that kind, and an
    OMPL planner must work there too.
    """
    recv, send = multiprocessing.Pipe(duplex=False)
    pid = os.fork()
    if pid == 0:  # the child: answer, then leave at once (no atexit handler, no cleanup)
        code = 0
        try:
            recv.close()
            _child(fn, send)
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    send.close()
    exited = False
    try:
        if not recv.poll(timeout_s):
            return DeadlineOutcome(None, True)
        try:
            value, error = recv.recv()
        except EOFError:  # the child died without answering (a crash in native code)
            _, status = os.waitpid(pid, 0)
            exited = True
            return DeadlineOutcome(None, False, f"worker died (exit code {_exit_code(status)})")
        return DeadlineOutcome(value, False, error)
    finally:  # also on KeyboardInterrupt: never leave the worker running
        recv.close()
        if not exited:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)


def _exit_code(status: int) -> int:
    """``multiprocessing``'s convention: the exit code, or minus the signal that ended it."""
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
