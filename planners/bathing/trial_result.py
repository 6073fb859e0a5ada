"""What a bathing trial returns (`planners.bathing.bathe`): its rounds and its figures."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.bathing.next_pose import NextPose
from planners.bathing.trial_options import BathingOptions
from planners.bathing.wiping import WipingPlan
from planners.bathing.wiping_execution import WipingExecution
from planners.execution import ExecutionResult
from toolkit.physics import DEFAULT_DISTURBANCE


@dataclass(frozen=True)
class BathingRound:
    """One round: the wiping at one arm pose and the repositioning after it.

    Attributes:
        index: The round's number, from 0.
        state: The holder-and-arm state the round wiped at, as read (10) [rad].
        reachable: Targets still to wipe that the wiper reached there.
        plan: The wiper's motion.
        wiping: Its execution.
        wiped: Targets this round wiped (new ones).
        coverage: The share of all targets wiped after it.
        coverage_by_region: The same per region.
        planning_s: Wall time of its reach and its strokes [s].
        next_pose: The next-pose choice after it, or None (the last round).
        choice_s: Its wall time [s].
        repositioning: The holder's executions toward the ranked poses, in order (the last
            one the move that succeeded, if any).
        repositioned: Whether the holder reached a chosen pose.
    """

    index: int
    state: np.ndarray
    reachable: int
    plan: WipingPlan
    wiping: WipingExecution
    wiped: int
    coverage: float
    coverage_by_region: dict[str, float]
    planning_s: float
    next_pose: NextPose | None = None
    choice_s: float = 0.0
    repositioning: tuple[ExecutionResult, ...] = ()
    repositioned: bool = False


@dataclass(frozen=True)
class BathingResult:
    """A trial.

    Attributes:
        task: The task's name; scene: the scene's.
        options: As run.
        seed: The trial's seed (its generator draws the poses and the free moves; the
            disturbance has its own).
        start: The holder-and-arm state it started at (10) [rad].
        success: The coverage goal met with every wiping and every repositioning valid and no
            force above its limit.
        reason: "" on success, else why not (the first).
        coverage: The share of the targets wiped; coverage_by_region: per region.
        targets: How many targets there are (those under the cuff left out).
        wiped_at_s: Per target, the simulated time it was wiped (N,) [s]; NaN: not wiped.
        rounds: Every round.
        repositionings: Moves of the holder that reached their pose.
        simulated_s: The trial's simulated time [s]; wall_s: its wall time [s].
        planning_s: Wall time spent planning: the wiper's reach and strokes, the next poses,
            the holder's plans [s].
        peak_pad_force_n: The largest pad force of any step [N].
        peak_grasp_force_n: The largest grasp force of any step, wiping or moving [N].
        contact_s, in_band_s: How long the pad pressed on the skin, and with the force in
            the band [s].
        band_n: The force band [N]; grasp_force_limit_n: the grasp's quasi-static limit [N].
    """

    task: str
    scene: str
    options: BathingOptions
    seed: int
    start: np.ndarray
    success: bool
    reason: str
    coverage: float
    coverage_by_region: dict[str, float]
    targets: int
    wiped_at_s: np.ndarray
    rounds: tuple[BathingRound, ...]
    repositionings: int
    simulated_s: float
    wall_s: float
    planning_s: float
    peak_pad_force_n: float
    peak_grasp_force_n: float
    contact_s: float
    in_band_s: float
    band_n: tuple[float, float]
    grasp_force_limit_n: float

    @property
    def real_time_factor(self) -> float:
        """Simulated time per wall time."""
        return self.simulated_s / self.wall_s if self.wall_s > 0 else math.inf

    def coverage_over_time(self) -> list[tuple[float, dict[str, float]]]:
        """The coverage per region after each round, at its simulated end time."""
        return [(r.wiping.end_s, dict(r.coverage_by_region)) for r in self.rounds]

    def to_json(self) -> dict[str, Any]:
        """A summary per round and the trial's figures (the plans' arrays left out but the
        wiper's and the holder's recorded motion, for the viewer)."""
        o = self.options
        return {
            "task": self.task,
            "scene": self.scene,
            "seed": self.seed,
            "options": {
                "coverage": o.coverage,
                "rounds": o.rounds,
                "next_pose": o.next_pose,
                "candidates": o.next_pose_options.candidates,
                "tries": o.tries,
                "planner": o.planner,
                "disturbance": o.disturbance or DEFAULT_DISTURBANCE,
            },
            "start": self.start.tolist(),
            "success": self.success,
            "reason": self.reason,
            "coverage": self.coverage,
            "coverage_by_region": self.coverage_by_region,
            "targets": self.targets,
            "repositionings": self.repositionings,
            "simulated_s": self.simulated_s,
            "wall_s": self.wall_s,
            "real_time_factor": self.real_time_factor,
            "planning_s": self.planning_s,
            "peak_pad_force_n": self.peak_pad_force_n,
            "peak_grasp_force_n": self.peak_grasp_force_n,
            "contact_s": self.contact_s,
            "in_band_s": self.in_band_s,
            "band_n": list(self.band_n),
            "grasp_force_limit_n": self.grasp_force_limit_n,
            "wiped_at_s": [None if math.isnan(t) else t for t in self.wiped_at_s],
            "rounds": [_round_json(r) for r in self.rounds],
        }


def _round_json(r: BathingRound) -> dict[str, Any]:
    w = r.wiping
    return {
        "index": r.index,
        "state": r.state.tolist(),
        "reachable": r.reachable,
        "strokes": len(r.plan.strokes),
        "planned_wiped": int(r.plan.wiped.sum()),
        "wiped": r.wiped,
        "coverage": r.coverage,
        "coverage_by_region": r.coverage_by_region,
        "planning_s": r.planning_s,
        "wiping": {
            "start_s": w.start_s,
            "end_s": w.end_s,
            "wall_s": w.wall_s,
            "contact_s": w.contact_s,
            "in_band_s": w.in_band_s,
            "peak_pad_force_n": w.peak_pad_force_n,
            "peak_grasp_force_n": w.peak_grasp_force_n,
            "quasi_static_grasp_force_n": w.quasi_static_grasp_force_n,
            "violation": w.violation,
            "wiper_collision": w.wiper_collision,
            "reason": w.reason,
            "times_s": w.times_s.tolist(),
            "states": w.states.tolist(),
            "wiper_q": w.wiper_q.tolist(),
            "pad_force_n": w.pad_force_n.tolist(),
        },
        "next_pose": None
        if r.next_pose is None
        else {
            "method": r.next_pose.method,
            "exposes": r.next_pose.best.exposed,
            "drawn_best_exposes": r.next_pose.best_drawn_exposed,
            "evaluations": r.next_pose.evaluations,
            "choice_s": r.choice_s,
        },
        "repositioning": [
            {
                "success": e.success,
                "reason": e.reason,
                "planning_s": e.total_planning_time_s,
                "executed_s": e.executed_time_s,
                "peak_grasp_force_n": e.peak_grasp_force_n,
                "times_s": e.executed_times_s.tolist(),
                "states": e.executed_states.tolist(),
            }
            for e in r.repositioning
        ],
        "repositioned": r.repositioned,
    }
