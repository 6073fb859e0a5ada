"""What the monitor does, by name, and the events it logs."""

from __future__ import annotations

from typing import NamedTuple

SLOW_DOWN = "slow down"  # the trajectory's time runs slower (force above the slow fraction)
SPEED_RESTORED = "speed restored"  # back to full speed
HOLD = "hold"  # the robot holds its measured position (a limit, a margin, while it plans)
YIELD = "yield"  # the robot floats and gives way to the arm (force near the limit)
RESUME = "resume"  # the force has fallen: back to tracking (after a repair onto the plan)
REPAIR = "repair"  # the physical state reconnected to the plan by a certified segment
REPLAN = "replan"  # a new plan from the repaired physical state
REGRASP_ESTIMATE = "re-grasp estimate"  # the cuff's new place on the forearm, estimated
ABORT = "abort"  # the task ends here, failed
NOTE = "note"  # something worth knowing that changes nothing (a push injected, a plan failed)

ACTIONS: tuple[str, ...] = (
    ABORT,
    HOLD,
    NOTE,
    REGRASP_ESTIMATE,
    REPAIR,
    REPLAN,
    RESUME,
    SLOW_DOWN,
    SPEED_RESTORED,
    YIELD,
)


class Event(NamedTuple):
    """One thing the monitor did: at ``time_s`` of simulated time [s], ``action`` (one of
    `ACTIONS`), and why or with what result (``detail``)."""

    time_s: float
    action: str
    detail: str
