"""Bed bathing's planning and execution: the arm pose to reposition to next
(`choose_next_pose`), the wiper's strokes over the skin at one pose (`plan_wiping`), their
execution with the pad's force regulated (`execute_wiping`), and a whole trial (`bathe`)."""

from planners.bathing.next_pose import (
    METHODS,
    NextPose,
    NextPoseOptions,
    ScoredPose,
    choose_next_pose,
)
from planners.bathing.trial import bathe, random_start
from planners.bathing.trial_options import BathingOptions
from planners.bathing.trial_result import BathingResult, BathingRound
from planners.bathing.wiping import Stroke, WipingPlan, plan_wiping
from planners.bathing.wiping_execution import WipingControl, WipingExecution, execute_wiping

__all__ = [
    "METHODS",
    "BathingOptions",
    "BathingResult",
    "BathingRound",
    "NextPose",
    "NextPoseOptions",
    "ScoredPose",
    "Stroke",
    "WipingControl",
    "WipingExecution",
    "WipingPlan",
    "bathe",
    "choose_next_pose",
    "execute_wiping",
    "plan_wiping",
    "random_start",
]
