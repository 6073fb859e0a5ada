"""Start and goal states the way the original protocol draws them."""

from __future__ import annotations

import numpy as np

from toolkit import CoupledSystem, StateError
from toolkit.projectors import AnalyticProjector

MAX_GOAL_TRIES = 5000


def start_state(system: CoupledSystem) -> np.ndarray:
    """The scene's rest pose (10,) [rad]."""
    return system.rest_state()


def continue_robot(
    system: CoupledSystem, reference: np.ndarray, q_H: np.ndarray, step_rad: float = 0.01
) -> np.ndarray | None:
    """Robot angles for arm angles ``q_H`` on the branch reached by moving from ``reference``.

    Follows the straight line from the reference's arm angles to ``q_H`` in small steps, taking the
    branch nearest the previous one at each (collisions ignored), so that the result lies on the
    part of the manifold connected to ``reference``. None if the line leaves the robot's reach.
    """
    projector = AnalyticProjector(system.model, system.constraint, system.ik)
    n = max(1, int(np.ceil(np.abs(q_H - reference[6:]).max() / step_rad)))
    q_R = reference[:6]
    for t in np.linspace(0.0, 1.0, n + 1)[1:]:
        q_R, _ = projector.robot_for_arm(reference[6:] + t * (q_H - reference[6:]), q_R)
        if q_R is None:
            return None
    return q_R


def sample_goal(
    system: CoupledSystem, rng: np.random.Generator, reference: np.ndarray | None = None
) -> np.ndarray:
    """A valid goal: ``q_H`` uniform in the range of motion, clear of body and furniture.

    The arm keeps the scene's goal clearance (0.05 m by default) from the body and the furniture;
    the robot takes the inverse-kinematics branch reached by moving the arm straight from
    ``reference`` (default: the start state; see `continue_robot`); the state must pass every
    validity test.
    """
    m = system.model
    ref = start_state(system) if reference is None else reference
    clearance = system.scene.tolerances.goal_clearance_m
    for _ in range(MAX_GOAL_TRIES):
        q_H = rng.uniform(m.x_lower[6:], m.x_upper[6:])
        x = np.concatenate([ref[:6], q_H])
        if m.human_clearance(x) < clearance:
            continue
        q_R = continue_robot(system, ref, q_H)
        if q_R is None:
            continue
        x = np.concatenate([q_R, q_H])
        if system.validity.is_valid(x):
            return x
    raise StateError(f"no valid goal found in {MAX_GOAL_TRIES} tries", "goal")
