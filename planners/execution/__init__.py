"""Executing a plan in the physics model: the monitor that acts, force limiting, repair from the
physical state, slip estimation, timed paths checked between waypoints."""

from planners.execution.actions import ACTIONS, Event
from planners.execution.context import ExecutionContext, execution_context, planning_system
from planners.execution.executor import Push, execute
from planners.execution.record import QUASI_STATIC_S, Record
from planners.execution.repair import Correction, certify_correction, correct, reconnect
from planners.execution.result import OUTCOMES, ExecutionResult
from planners.execution.slip import SlipEstimate, estimate_slip
from planners.execution.timed_path import timed_correction, timed_path

__all__ = [
    "ACTIONS",
    "OUTCOMES",
    "QUASI_STATIC_S",
    "Correction",
    "Event",
    "ExecutionContext",
    "ExecutionResult",
    "Push",
    "Record",
    "SlipEstimate",
    "certify_correction",
    "correct",
    "estimate_slip",
    "execute",
    "execution_context",
    "planning_system",
    "reconnect",
    "timed_correction",
    "timed_path",
]
