"""Choosing the arm pose to move to next, so that the wiper reaches what is left to wipe.

``method="random"`` is the original's generator: ``candidates`` valid arm poses drawn at random
(`planners.goals.sample_goal`: the range of motion, clear of the body and the bed, the holder on
its IK branch), each scored ``(1 - closeness_weight)`` x the share of the remaining targets the
wiper reaches there (`toolkit.bathing.reach_targets`) plus ``closeness_weight`` x its closeness
(1 minus the arm's largest joint change over pi), the best score kept.

``method="optimised"`` draws the same candidates and ranks them by the remaining targets they
expose first and their closeness second (fewest rounds first, then the shortest repositioning),
then climbs from the best ``refine`` of them by coordinate steps of the arm's four joints (the
holder re-solved on its branch, each state valid) while that rank rises; so it exposes at least
as many remaining targets as any candidate of the draw. Both return every pose they scored, best
first: whether the planner reaches one is for the caller to find out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.goals import goal_for_arm, sample_goal
from toolkit import CoupledSystem
from toolkit.bathing import Reach, SkinTargets, WiperModel, reach_targets
from toolkit.errors import ArgumentError

METHODS = ("optimised", "random")


@dataclass(frozen=True)
class NextPoseOptions:
    """How the next pose is chosen.

    Attributes:
        candidates: Valid arm poses drawn at random (the original: 50).
        closeness_weight: The score's weight on closeness; the rest on the exposed share (the
            original: 0.1).
        refine: With ``optimised``, the best candidates climbed from.
        steps_rad: With ``optimised``, the coordinate steps tried, largest first [rad].
    """

    candidates: int = 50
    closeness_weight: float = 0.1
    refine: int = 2
    steps_rad: tuple[float, ...] = (0.3, 0.15, 0.075)

    def __post_init__(self) -> None:
        if self.candidates < 1:
            raise ArgumentError("candidates", "must be at least 1")
        if not 0.0 <= self.closeness_weight <= 1.0:
            raise ArgumentError("closeness_weight", "must lie in [0, 1]")
        if self.refine < 0:
            raise ArgumentError("refine", "must be at least 0")
        if not self.steps_rad or any(not s > 0.0 for s in self.steps_rad):
            raise ArgumentError("steps_rad", "expected positive steps")


@dataclass(frozen=True)
class ScoredPose:
    """A candidate: the state (10), its score, the remaining targets the wiper reaches there,
    its closeness, and the reach."""

    state: np.ndarray
    score: float
    exposed: int
    closeness: float
    reach: Reach


@dataclass(frozen=True)
class NextPose:
    """The poses scored, best first, and how they were found.

    Attributes:
        ranked: Every scored pose, best first (the first is the choice).
        method: ``optimised`` or ``random``.
        drawn: Candidates drawn at random.
        evaluations: Poses scored in all (the reach computed for each).
        best_drawn_exposed: The most remaining targets a pose of the draw exposes.
    """

    ranked: tuple[ScoredPose, ...]
    method: str
    drawn: int
    evaluations: int
    best_drawn_exposed: int

    @property
    def best(self) -> ScoredPose:
        return self.ranked[0]


def _closeness(x_now: np.ndarray, x: np.ndarray) -> float:
    return 1.0 - min(1.0, float(np.abs(x[6:] - x_now[6:]).max()) / math.pi)


def choose_next_pose(
    system: CoupledSystem,
    wiper: WiperModel,
    targets: SkinTargets,
    x_now: np.ndarray,
    remaining: np.ndarray,
    rng: np.random.Generator,
    method: str = "optimised",
    options: NextPoseOptions | None = None,
) -> NextPose:
    """Score arm poses for the targets still to wipe (``remaining``, (N,) bool) from the
    holder-and-arm state ``x_now`` (10); see the module.

    Raises:
        ArgumentError: an unknown method or ``remaining`` of the wrong shape.
    """
    if method not in METHODS:
        raise ArgumentError("method", f"unknown {method!r}; one of {', '.join(METHODS)}")
    options = options or NextPoseOptions()
    remaining = targets.mask(remaining, "remaining")
    x_now = system.model.check_state(x_now, "x_now")
    left = max(int(remaining.sum()), 1)
    w = options.closeness_weight

    scores: dict[bytes, ScoredPose] = {}  # the climb comes back to poses it scored

    def score(x: np.ndarray) -> ScoredPose:
        found = scores.get(x.tobytes())
        if found is not None:
            return found
        reach = reach_targets(wiper, system.model, x, targets, only=remaining)
        exposed = int((reach.reachable & remaining).sum())
        close = _closeness(x_now, x)
        found = ScoredPose(x, (1.0 - w) * exposed / left + w * close, exposed, close, reach)
        scores[x.tobytes()] = found
        return found

    rank = _RANKS[method]
    scored = [score(sample_goal(system, rng, reference=x_now)) for _ in range(options.candidates)]
    drawn_best = max(p.exposed for p in scored)
    scored.sort(key=rank)
    if method == "optimised":
        for start in list(scored[: options.refine]):
            scored += _climb(system, start, score, rank, options.steps_rad)
        scored.sort(key=rank)
    return NextPose(tuple(scored), method, options.candidates, len(scored), drawn_best)


# sort keys, best first: the original's score; the most remaining targets, then the closest
_RANKS = {
    "random": lambda p: -p.score,
    "optimised": lambda p: (-p.exposed, -p.closeness),
}


def _climb(system, start: ScoredPose, score, rank, steps_rad) -> list[ScoredPose]:
    """Coordinate ascent on the arm's joints from ``start`` by ``rank``: every pose scored."""
    m, projector = system.model, system.projector("analytic")
    best, seen = start, []
    for step in steps_rad:
        improved = True
        while improved:
            improved = False
            for j in range(4):
                for sign in (1.0, -1.0):
                    q_H = best.state[6:].copy()
                    q_H[j] += sign * step
                    if q_H[j] < m.x_lower[6 + j] or q_H[j] > m.x_upper[6 + j]:
                        continue
                    x = goal_for_arm(system, q_H, best.state, projector)
                    if x is None:
                        continue  # not a pose `sample_goal` would draw
                    cand = score(x)
                    seen.append(cand)
                    if rank(cand) < rank(best):
                        best, improved = cand, True
    return seen
