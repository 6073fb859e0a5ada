"""Start and goal states the way the original protocol draws them, and the original's goal
filter."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolkit import CoupledSystem, StateError
from toolkit.model import ROBOT_LINKS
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
    for _ in range(MAX_GOAL_TRIES):
        x = goal_for_arm(system, rng.uniform(m.x_lower[6:], m.x_upper[6:]), ref, projector)
        if x is not None:
            return x
    if reference is not None:
        verdict = system.validity.is_valid(ref)
        if not verdict:  # the goals are drawn on its branch: say what is wrong with it
            raise StateError(
                f"invalid ({verdict.reason}: {verdict.detail}); no valid goal found on its "
                f"inverse-kinematics branch in {MAX_GOAL_TRIES} tries",
                "start",
            )
    raise StateError(f"no valid goal found in {MAX_GOAL_TRIES} tries", "goal")


def goal_for_arm(
    system: CoupledSystem,
    q_H: np.ndarray,
    reference: np.ndarray,
    projector: AnalyticProjector | None = None,
) -> np.ndarray | None:
    """The state holding the arm at ``q_H`` (4) [rad] with the robot on the IK branch of
    ``reference`` (10), if it is a goal `sample_goal` would draw (the arm the goal clearance
    from the body and the furniture, the state valid); else None."""
    m = system.model
    x = np.concatenate([reference[:6], q_H])
    if m.human_clearance(x) < system.scene.tolerances.goal_clearance_m:
        return None
    projector = projector or AnalyticProjector(m, system.constraint, system.ik)
    q_R = system.ik.same_branch(projector.transform_grasp_human_to_world(q_H), reference[:6])
    if q_R is None:
        return None
    x = np.concatenate([q_R, q_H])
    return x if system.validity.is_valid(x) else None


ORIGINAL_MAX_TURN_RAD = math.pi / 2  # the original's bound on a robot joint's turn per half
ORIGINAL_ROBOT_CLEARANCE_M = 0.05  # the robot at the goal, from the body and the bed


@dataclass(frozen=True)
class GoalFilterVerdict:
    """Whether the original Manip4Care's goal filter admits a query, and why not.

    Attributes:
        admitted: The filter keeps the goal.
        reason: Why it does not (``""`` when admitted).
        max_turn_rad: The largest turn of a robot joint between the IK chain's start, middle
            and end [rad] (NaN if a pose of the chain is out of reach).
        robot_clearance_m: The robot's smallest distance from the body and the furniture at the
            chain's end [m] (NaN if out of reach).
    """

    admitted: bool
    reason: str
    max_turn_rad: float
    robot_clearance_m: float


def original_goal_filter(
    system: CoupledSystem, start: np.ndarray, goal: np.ndarray
) -> GoalFilterVerdict:
    """The original's goal test, on our model: the arm interpolated from ``start`` to ``goal``
    (start, middle, end), the robot solved for each pose nearest the previous solution (its IK
    chain); the goal is kept only if no robot joint turns by more than `ORIGINAL_MAX_TURN_RAD`
    between two of them and the robot at the end keeps `ORIGINAL_ROBOT_CLEARANCE_M` from the
    body and the furniture (`docs/paper.md`, "The goals are harder than the original's")."""
    m = system.model
    start, goal = m.check_state(start, "start"), m.check_state(goal, "goal")
    projector = system.projector("analytic")
    q_R, chain = start[:6], [start[:6]]
    for q_H in (0.5 * (start[6:] + goal[6:]), goal[6:]):
        q_R, why = projector.robot_for_arm(q_H, q_R)
        if q_R is None:
            return GoalFilterVerdict(False, f"a pose of the IK chain is {why}", math.nan, math.nan)
        chain.append(q_R)
    turn = float(np.abs(np.diff(np.array(chain), axis=0)).max())
    end = np.concatenate([chain[-1], goal[6:]])
    kinds = {o.name for o in system.scene.obstacles if o.kind in ("body", "furniture")}
    robot = set(ROBOT_LINKS)
    pairs = [
        k
        for k, p in enumerate(m.pairs)
        if (p.first in robot and p.second in kinds) or (p.second in robot and p.first in kinds)
    ]
    clearance = float(m.distances(end, np.array(pairs)).min()) if pairs else math.inf
    if turn > ORIGINAL_MAX_TURN_RAD:
        return GoalFilterVerdict(False, f"a robot joint turns {turn:.2f} rad", turn, clearance)
    if clearance < ORIGINAL_ROBOT_CLEARANCE_M:
        reason = f"the robot is {clearance * 100:.1f} cm from the body or furniture"
        return GoalFilterVerdict(False, reason, turn, clearance)
    return GoalFilterVerdict(True, "", turn, clearance)
