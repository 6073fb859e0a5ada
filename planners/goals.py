"""Start and goal states the way the original protocol draws them."""

from __future__ import annotations

import numpy as np

from toolkit import CoupledSystem, StateError
from toolkit.projectors import AnalyticProjector

MAX_GOAL_TRIES = 5000


def start_state(system: CoupledSystem) -> np.ndarray:
    """The scene's rest pose (10,) [rad]."""
    return system.rest_state()


def sample_goal(
    system: CoupledSystem, rng: np.random.Generator, reference: np.ndarray | None = None
) -> np.ndarray:
    """A valid goal: ``q_H`` uniform in the range of motion, clear of body and furniture.

    The arm keeps the scene's goal clearance (0.05 m by default) from the body and the furniture;
    the robot holds it on the inverse-kinematics branch of ``reference`` (default: the start
    state; same configuration flags, see `toolkit.robot_ik.branch_flags`), since no continuous
    path reaches another branch without passing a singularity; the state must pass every
    validity test.
    """
    m = system.model
    ref = start_state(system) if reference is None else reference
    projector = AnalyticProjector(m, system.constraint, system.ik)
    clearance = system.scene.tolerances.goal_clearance_m
    for _ in range(MAX_GOAL_TRIES):
        q_H = rng.uniform(m.x_lower[6:], m.x_upper[6:])
        x = np.concatenate([ref[:6], q_H])
        if m.human_clearance(x) < clearance:
            continue
        q_R = system.ik.same_branch(projector.transform_grasp_human_to_world(q_H), ref[:6])
        if q_R is None:
            continue
        x = np.concatenate([q_R, q_H])
        if system.validity.is_valid(x):
            return x
    raise StateError(f"no valid goal found in {MAX_GOAL_TRIES} tries", "goal")
