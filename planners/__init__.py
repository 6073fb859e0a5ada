"""Planners on the contact manifold: Constraint-RRTConnect (ours and OMPL's) and MPPI."""

from planners.crrtc import CRRTConnect, CRRTConnectOptions, SearchResult
from planners.goals import sample_goal, start_state
from planners.mppi import MPPIOptions, MPPIPlanner
from planners.plan import GOAL_MODES, goal_alternatives, plan, planner_names
from planners.result import Certification, PlanResult, certify_path, densify_path

__all__ = [
    "GOAL_MODES",
    "CRRTConnect",
    "CRRTConnectOptions",
    "Certification",
    "MPPIOptions",
    "MPPIPlanner",
    "PlanResult",
    "SearchResult",
    "certify_path",
    "densify_path",
    "goal_alternatives",
    "plan",
    "planner_names",
    "sample_goal",
    "start_state",
]
