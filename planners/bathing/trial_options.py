"""How a bathing trial runs (`planners.bathing.bathe`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from planners.bathing.next_pose import METHODS, NextPoseOptions
from planners.bathing.wiping_execution import WipingControl
from toolkit.errors import ArgumentError


@dataclass(frozen=True)
class BathingOptions:
    """How a trial runs.

    Attributes:
        coverage: Stop once this share of the targets is wiped.
        rounds: Rounds of wiping at most (repositionings: one fewer).
        next_pose: ``optimised`` or ``random`` (`planners.bathing.choose_next_pose`).
        next_pose_options: Its candidates, weights and steps.
        tries: Ranked poses the holder tries to reach per repositioning, best first.
        planner: The holder's planner (a `planners.plan` name).
        plan_time_limit_s: Each of its plans' time limit [s] (None: the planner's default).
        disturbance: A `toolkit.physics.DISTURBANCES` name (or several joined by ``+``) acting
            through the whole trial; None: the default.
        control: The wiper's timing and force loop (None: the defaults of `WipingControl` at
            the task's speeds, ``[wiper] joint_speed_rad_s`` and ``pad_speed_m_s``).
        hold_s: The holder's hold per recovery in simulated time [s] (None: as long as the
            recovery took; `planners.execution.execute`).
    """

    coverage: float = 0.95
    rounds: int = 10
    next_pose: str = "optimised"
    next_pose_options: NextPoseOptions = field(default_factory=NextPoseOptions)
    tries: int = 3
    planner: str = "crrtc"
    plan_time_limit_s: float | None = None
    disturbance: str | None = None
    control: WipingControl | None = None
    hold_s: float | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.coverage, int | float) and 0.0 < self.coverage <= 1.0):
            raise ArgumentError("coverage", f"must be a share in (0, 1], got {self.coverage!r}")
        if not (isinstance(self.rounds, int) and self.rounds >= 1):
            raise ArgumentError("rounds", f"must be an integer >= 1, got {self.rounds!r}")
        if self.next_pose not in METHODS:
            raise ArgumentError("next_pose", f"one of {', '.join(METHODS)}, got {self.next_pose!r}")
        if not (isinstance(self.tries, int) and self.tries >= 1):
            raise ArgumentError("tries", f"must be an integer >= 1, got {self.tries!r}")
