"""The forked worker: a value comes back, an exception comes back as text, a loop is killed."""

from __future__ import annotations

import os
import time

import numpy as np

from planners.hard_deadline import run_with_hard_deadline


def test_the_value_comes_back_from_the_child() -> None:
    parent = os.getpid()
    out = run_with_hard_deadline(lambda: (os.getpid(), np.arange(3.0)), 10.0)
    assert not out.killed and out.error == ""
    pid, arr = out.value
    assert pid != parent  # it ran in another process
    np.testing.assert_array_equal(arr, [0.0, 1.0, 2.0])


def test_an_exception_comes_back_as_text() -> None:
    def boom() -> None:
        raise ValueError("bad input")

    out = run_with_hard_deadline(boom, 10.0)
    assert out.value is None and not out.killed
    assert out.error == "ValueError: bad input"


def test_a_call_that_never_returns_is_killed_at_the_deadline() -> None:
    def spin() -> None:
        while True:
            pass

    t0 = time.perf_counter()
    out = run_with_hard_deadline(spin, 0.3)
    assert out.killed and out.value is None
    assert time.perf_counter() - t0 < 2.0


def test_a_child_that_dies_is_reported() -> None:
    out = run_with_hard_deadline(lambda: os._exit(3), 10.0)
    assert out.value is None and not out.killed
    assert "exit code 3" in out.error
