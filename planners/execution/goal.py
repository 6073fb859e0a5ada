"""The task's goal: when the arm is there, and goals near it that a plan can keep margins to.

A task succeeds with the grasp within the scene's ``goal_tolerance_m`` and
``goal_tolerance_rad`` of the goal's (`at_goal`). A goal that lies inside the execution's
planning margins (near the range of motion, or at the shoulder's gimbal with too little room)
would drop every margin for the whole plan (`planners.execution.context`); `goal_inside_margins`
finds instead the state inside them whose shoulder turns least from the goal's, within half the
tolerance, and `goal_within_tolerance` any valid state there (a slipped cuff holds the forearm
elsewhere). The executor records how far either moved the goal; success is still judged on the
goal given.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from toolkit import CoupledSystem
from toolkit.gimbal import ABDUCTION, gimbal_room_rad
from toolkit.physics.shoulder import ShoulderAngles

GOAL_SEARCH_TRIES = 300  # arm poses tried around an unreachable goal
GOAL_SEARCH_RAD = 0.15  # the largest change of an arm angle tried [rad]
INWARD_RAD = 1e-4  # a moved goal sits this far inside the narrowed range, not on its edge [rad]
ROOM_FACTOR = 1.05  # the gimbal room asked for, a little more than the abduction it ends at needs


def at_goal(
    system: CoupledSystem, x: np.ndarray, goal_x: np.ndarray, fraction: float = 1.0
) -> bool:
    """Whether ``x`` is within ``fraction`` of the scene's goal tolerances of ``goal_x``."""
    spec = system.scene.execution
    a = system.model.transform_grasp_human_to_world(x)
    b = system.model.transform_grasp_human_to_world(goal_x)
    d = np.linalg.norm(a.translation - b.translation)
    angle = np.linalg.norm(pin.log3(a.rotation.T @ b.rotation))
    return bool(
        d <= fraction * spec.goal_tolerance_m and angle <= fraction * spec.goal_tolerance_rad
    )


def grasp_distance_m(system: CoupledSystem, a: np.ndarray, b: object) -> float:
    """How far apart the grasp points of states ``a`` and ``b`` are [m]."""
    m = system.model
    pa = m.transform_grasp_human_to_world(np.asarray(a, dtype=float)).translation
    pb = m.transform_grasp_human_to_world(np.asarray(b, dtype=float)).translation
    return float(np.linalg.norm(pa - pb))


def goal_inside_margins(
    base: CoupledSystem, planning: CoupledSystem, goal: object
) -> np.ndarray | None:
    """A valid state of ``planning`` (the margins' system) within half the task's goal
    tolerance of ``goal`` (`at_goal` on ``base``), or None.

    The elbow is clipped into ``planning``'s range; the shoulder takes the angles inside that
    range, narrowed by the room the gimbal margin asks for at its abduction
    (`toolkit.gimbal.gimbal_room_rad`), whose orientation is nearest the goal's
    (`ShoulderAngles.nearest_inside`: near the gimbal that slides flexion and rotation along the
    direction that barely turns the arm); the robot is solved for those angles."""
    g = np.asarray(goal, dtype=float)
    m = planning.model
    lo, hi = m.x_lower[6:] + INWARD_RAD, m.x_upper[6:] - INWARD_RAD
    margin = planning.scene.tolerances.gimbal_margin_rad
    arm = g[6:].copy()
    arm[3] = np.clip(arm[3], lo[3], hi[3])
    shoulder = ShoulderAngles(m.tree)
    for _ in range(3):  # the room depends on the abduction each pass arrives at
        need = ROOM_FACTOR * float(gimbal_room_rad(arm[ABDUCTION - 6], margin)) if margin else 0.0
        box_lo, box_hi = lo[:3].copy(), hi[:3].copy()
        box_lo[[0, 2]] += need
        box_hi[[0, 2]] -= need
        if np.any(box_lo > box_hi):
            return None
        arm[:3] = shoulder.nearest_inside(g[6:9], box_lo, box_hi)[0]
    q_R, _ = planning.projector("analytic").robot_for_arm(arm, g[:6])
    if q_R is None:
        return None
    x = np.concatenate([q_R, arm])
    if at_goal(base, x, g, 0.5) and planning.validity.is_valid(x).valid:
        return x
    return None


def goal_within_tolerance(
    base: CoupledSystem, system: CoupledSystem, goal: object, seed: int
) -> np.ndarray | None:
    """A valid state of ``system`` whose arm is within half the task's goal tolerance of
    ``goal``'s (`at_goal` on ``base``, the scene's grasp), nearest first: arm angles perturbed
    by up to `GOAL_SEARCH_RAD`, growing, the robot solved for each; or None."""
    g = np.asarray(goal, dtype=float)
    proj = system.projector("analytic")
    m = system.model
    rng = np.random.default_rng([seed, 7])
    for k in range(GOAL_SEARCH_TRIES):
        r = GOAL_SEARCH_RAD * (k + 1) / GOAL_SEARCH_TRIES
        arm = np.clip(g[6:] + rng.uniform(-r, r, 4), m.x_lower[6:], m.x_upper[6:])
        q_R, _ = proj.robot_for_arm(arm, g[:6])
        if q_R is None:
            continue
        x = np.concatenate([q_R, arm])
        if at_goal(base, x, g, 0.5) and system.validity.is_valid(x).valid:
            return x
    return None
