"""The joint-limit test: the first joint of a state (or of each of a batch) outside its limits.

One comparison for the places that test a whole state's limits: the boundary check of a state
(`CoupledModel.check_state`), the one-state and batched validity tests, timed paths and
corrections (a robot's own limits, as the wiper's or the IK's, are tested where they are).
A NaN compares as inside (NaN states are refused before, by `finite_state`).
"""

from __future__ import annotations

import numpy as np


def first_joint_outside(
    X: np.ndarray, lower: np.ndarray, upper: np.ndarray, slack_rad: float = 0.0
) -> np.ndarray | int:
    """For states ``X`` (N, J) or (J,): the first joint outside ``lower - slack_rad`` ..
    ``upper + slack_rad`` (J,) [rad], or -1 where every joint is inside: an int array (N,), or
    an int for one state."""
    X = np.asarray(X, dtype=float)
    if slack_rad:
        lower, upper = lower - slack_rad, upper + slack_rad
    outside = np.less(X, lower) | np.greater(X, upper)
    if X.ndim == 1:  # the one-state test's hot path
        bad = np.flatnonzero(outside)
        return int(bad[0]) if bad.size else -1
    return np.where(outside.any(axis=-1), np.argmax(outside, axis=-1), -1)
