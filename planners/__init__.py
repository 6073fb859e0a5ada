"""Planners on the contact manifold: Constraint-RRTConnect (ours and OMPL's) and MPPI."""

from planners.checker_mode import CHECKER_MODES, StateChecker
from planners.crrtc import CRRTConnect, CRRTConnectOptions
from planners.goals import sample_goal, start_state
from planners.lattice import LatticeResult, LatticeSearch
from planners.mppi import MPPIPlanner
from planners.mppi_options import MPPIOptions
from planners.ompl_adapter import OMPLOptions
from planners.plan import GOAL_MODES, goal_alternatives, plan
from planners.registry import PLANNERS, PlannerSpec, planner_names, planner_spec
from planners.result import Certification, PlanResult, SearchResult, certify_path, densify_path

__all__ = [
    "CHECKER_MODES",
    "GOAL_MODES",
    "PLANNERS",
    "CRRTConnect",
    "CRRTConnectOptions",
    "Certification",
    "LatticeResult",
    "LatticeSearch",
    "MPPIOptions",
    "MPPIPlanner",
    "OMPLOptions",
    "PlanResult",
    "PlannerSpec",
    "SearchResult",
    "StateChecker",
    "certify_path",
    "densify_path",
    "goal_alternatives",
    "plan",
    "planner_names",
    "planner_spec",
    "sample_goal",
    "start_state",
]
