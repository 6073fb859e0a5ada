"""Bed bathing's planning: the arm pose to reposition to next (`choose_next_pose`) and the
wiper's strokes over the skin at one pose (`plan_wiping`)."""

from planners.bathing.next_pose import (
    METHODS,
    NextPose,
    NextPoseOptions,
    ScoredPose,
    choose_next_pose,
)
from planners.bathing.wiping import Stroke, WipingPlan, plan_wiping

__all__ = [
    "METHODS",
    "NextPose",
    "NextPoseOptions",
    "ScoredPose",
    "Stroke",
    "WipingPlan",
    "choose_next_pose",
    "plan_wiping",
]
