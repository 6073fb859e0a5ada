"""The range-of-motion margin near the shoulder's gimbal, where a coordinate margin is none.

The shoulder's three angles (flexion, abduction, external rotation) are Euler angles: near 90
degrees of abduction flexion and rotation turn the upper arm about nearly the same axis, and
moving them the opposite ways by ``d`` turns the arm by only about ``d |cos(abduction)|``. A
state whose rotation is 0.05 rad inside its range at 93 degrees of abduction is then about
2.6 mrad, as an orientation, from the edge of the range: a tremor carried through the robot's
compliance turns it past. A plan that is to keep ``margin_rad`` of orientation to the edge
needs about ``margin_rad / |cos(abduction)|`` of room in flexion and in rotation there.
At 90 degrees itself no room is enough: the box of angles does not reach every direction out
of the singular orientation (see docs/execution.md, "Where it still fails"). So the need is
capped at `GIMBAL_ROOM_CAP_RAD`, and a plan may still cross 90 degrees of abduction, with
flexion and rotation well inside their ranges, where the most directions stay inside.

`lacking_gimbal_room` is the test, for one state or a batch; the validity checkers apply it
when the system's tolerances ask for it (``Tolerances.gimbal_margin_rad``, the execution's
planning systems).
"""

from __future__ import annotations

import numpy as np

FLEXION, ABDUCTION, ROTATION = 6, 7, 8  # columns of the state
GIMBAL_ROOM_CAP_RAD = 0.8  # the most room flexion and rotation are asked for [rad]


def gimbal_room_rad(abduction_rad: np.ndarray, margin_rad: float) -> np.ndarray:
    """Room (rad) flexion and rotation need at ``abduction_rad`` to keep ``margin_rad`` of
    orientation to the range's edge: ``margin_rad / |cos(abduction)|``, at most
    `GIMBAL_ROOM_CAP_RAD`."""
    c = np.abs(np.cos(np.asarray(abduction_rad, dtype=float)))
    with np.errstate(divide="ignore"):
        return np.minimum(margin_rad / c, GIMBAL_ROOM_CAP_RAD)


def lacking_gimbal_room(
    X: np.ndarray, lower: np.ndarray, upper: np.ndarray, margin_rad: float
) -> np.ndarray:
    """For states ``X`` (N, 10) or (10,) inside ``lower``..``upper`` (10,): where flexion or
    rotation is nearer its range than `gimbal_room_rad` asks (bool, (N,) or scalar)."""
    X = np.asarray(X, dtype=float)
    if margin_rad <= 0.0:
        return np.zeros(X.shape[:-1], dtype=bool)
    need = gimbal_room_rad(X[..., ABDUCTION], margin_rad)
    short = np.zeros(X.shape[:-1], dtype=bool)
    for j in (FLEXION, ROTATION):
        room = np.minimum(X[..., j] - lower[j], upper[j] - X[..., j])
        short |= room < need
    return short
