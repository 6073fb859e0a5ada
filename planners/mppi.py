"""Constrained MPPI with vector-field tracking: the original Manip4Care planner, as a baseline.

The "clamp by human" variant of the original system on our model, validity rules and result type,
in pieces: the dynamics (`planners.mppi_dynamics`: the robot moves, the arm follows the grasp), the
rollout costs (`planners.mppi_costs`), one MPPI iteration (`planners.mppi_update`), the nominal
controls each iteration starts from (`planners.mppi_guide`), the execution of a step
(`planners.mppi_execution`), and here the loop that drives them.

**The loop.** From the start, toward the goal alternative nearest it (robot angles): every
``replan_every_steps`` executed steps (the original replanned every 5 s of wall time; a step
count keeps runs deterministic for a seed), the nominal controls follow the guide to the goal at
the original's waypoint spacing (`planners.mppi_guide`) and ``iterations_per_replan`` MPPI
iterations update them. The vector-field follower (`planners.vector_field`, the original's
parameters) tracks MPPI's nominal rollout with the goal appended, as in the original. Each
executed step commands the follower's robot increment as it is (at most its maximum speed, as the
original executed it) through the executor; a step it rejects forces a fresh MPPI iteration.
Success, as in the original: ``grasp_robot`` within ``goal_tolerance_m`` of the goal's grasp point
and every waypoint valid; the original then commanded the goal configuration, as
``final_approach`` does here (its densified segment must be valid too, else the path ends where the
tolerance was met). Failure when the time limit is reached.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planners.mppi_costs import RolloutCost
from planners.mppi_dynamics import ArmFollowingDynamics, RolloutDeadlineError
from planners.mppi_execution import StepExecutor
from planners.mppi_guide import NominalGuide
from planners.mppi_options import MPPIOptions
from planners.mppi_update import Iteration, MPPIUpdate
from planners.result import SearchResult
from planners.vector_field import VectorFieldFollower
from toolkit import CoupledModel, CoupledSystem
from toolkit.geometry import NumpyDistances, NumpyKinematics
from toolkit.projectors import Projector
from toolkit.robot_ik import branch_flags
from toolkit.validity import MemoizedValidity, ValidityChecker

DEFAULT_TIME_LIMIT_S = 30.0


def batched_geometry(model: CoupledModel) -> tuple[NumpyKinematics, NumpyDistances]:
    """The NumPy kinematics and conservative distances of a model (from its cached tree and
    collision set; cheap to build)."""
    distances = NumpyDistances.from_model(model)
    return distances.kinematics, distances


@dataclass(frozen=True)
class IterationRecord:
    """One MPPI iteration: where, how long a horizon, and the nominal rollout's costs."""

    step: int  # executed steps so far
    horizon: int  # [steps]
    distance: float  # goal distance of the state the iteration started from [rad]
    nominal_cost: float
    goal_cost: float
    best_sample_cost: float


class MPPIPlanner:
    """Constrained MPPI ("clamp by human") with a vector-field follower (see the module docstring).

    Args:
        system: The scene's coupled system.
        projector: Projector of executed steps (default: analytic).
        options: Settings.
        validity: The query's validity checker (a `MemoizedValidity` lets certification reuse it).

    Attributes:
        dynamics, cost, update, guide, executor, follower: The pieces (see the module docstring).
        history: One record per MPPI iteration.
        rejected_steps: Steps the executor refused.
    """

    def __init__(
        self,
        system: CoupledSystem,
        projector: Projector | None = None,
        options: MPPIOptions | None = None,
        validity: ValidityChecker | MemoizedValidity | None = None,
    ) -> None:
        self.options = o = options or MPPIOptions()
        self.kinematics, self.distances = batched_geometry(system.model)
        # the robot self-pairs only the audit checks (the wrist folded onto the forearm) are left
        # to the executed states' mesh check: their bounding capsules overlap near every contact
        pairs = self.distances.pairs_without("mount") if o.collision_skip_mount else None
        if pairs is None:
            pairs = np.arange(len(system.model.pairs))
        self.cost_pairs = np.setdiff1d(pairs, system.model.audited_pairs)
        lo, hi = system.model.x_lower, system.model.x_upper
        self.dynamics = ArmFollowingDynamics(self.kinematics, lo, hi, o)
        self.cost = RolloutCost(self.distances, self.cost_pairs, lo, hi, o)
        self.update = MPPIUpdate(self.dynamics, self.cost, o)
        self.guide = NominalGuide(system, o)
        self.executor = StepExecutor(
            system,
            self.dynamics,
            projector or system.projector("analytic"),
            validity or MemoizedValidity(system.validity),
            o,
        )
        self.follower = VectorFieldFollower(
            self.distances, self.dynamics.follow, o.follower, self.cost_pairs
        )
        self.history: list[IterationRecord] = []
        self.rejected_steps = 0

    def _grasp_point(self, x: np.ndarray) -> np.ndarray:
        return self.kinematics.grasp_robot_pose(x[None])[1][0]

    def _result(
        self, ok: bool, path: list[np.ndarray], reason: str, it: int, steps: int
    ) -> SearchResult:
        e = self.executor
        arr = np.array(path) if ok else np.empty((0, 10))
        stats = {"executed_steps": steps, "rejected_steps": self.rejected_steps}
        return SearchResult(
            ok, arr, reason, (), e.projection_calls, e.projection_successes, it, stats
        )

    def solve(
        self,
        start: np.ndarray,
        goals: list[np.ndarray],
        rng: np.random.Generator,
        time_limit_s: float = DEFAULT_TIME_LIMIT_S,
    ) -> SearchResult:
        """Drive from ``start`` toward the goal alternative nearest it (robot angles).

        ``goals`` are valid goal states that share the start's inverse-kinematics branch (see
        `planners.goal_alternatives`); they hold the same arm pose, so any of them is reached when
        the grasp is within the tolerance of its grasp point.
        """
        o = self.options
        t_end = time.perf_counter() + time_limit_s
        x = np.array(start, dtype=float)
        if not goals:
            return SearchResult(False, np.empty((0, 10)), "no goal", (), 0, 0, 0)
        goal = min(goals, key=lambda g: float(np.linalg.norm(g[:6] - x[:6])))
        guide = self.guide.reference_path(x, goal)
        branch = branch_flags(x[:6])
        p_goal = self._grasp_point(goal)
        path = [x.copy()]
        it: Iteration | None = None
        steps, iterations, since_replan = 0, 0, o.replan_every_steps
        last_reason = ""
        while True:
            gap = float(np.linalg.norm(self._grasp_point(x) - p_goal))
            if gap <= o.goal_tolerance_m:
                if o.final_approach and np.abs(goal - x).max() > 0.0:
                    tail, _ = self.executor.segment(x, goal)
                    path.extend(tail or [])
                return self._result(True, path, "", iterations, steps)
            if time.perf_counter() > t_end:
                reason = (
                    f"time limit ({time_limit_s:g} s) reached with the grasp {gap:.3f} m from "
                    f"the goal after {steps} executed steps"
                )
                if last_reason:
                    reason += f" (last rejected step: {last_reason})"
                return self._result(False, [], reason, iterations, steps)
            if since_replan >= o.replan_every_steps:
                d = float(self.cost.goal_distance(x[None], goal)[0])
                U = self.guide.controls(x, guide, goal)
                for _ in range(o.iterations_per_replan):
                    self.dynamics.deadline = t_end  # an update can take seconds: its rollouts
                    try:  # stop at the deadline
                        it = self.update(x, U, goal, rng)
                    except RolloutDeadlineError:
                        reason = (
                            f"time limit ({time_limit_s:g} s) reached with the grasp {gap:.3f} m "
                            f"from the goal after {steps} executed steps"
                        )
                        return self._result(False, [], reason, iterations, steps)
                    finally:
                        self.dynamics.deadline = math.inf
                    U = it.controls
                    iterations += 1
                    self.history.append(
                        IterationRecord(
                            steps, len(U), d, it.nominal_cost, it.goal_cost, it.best_sample_cost
                        )
                    )
                assert it is not None
                guide = it.nominal  # the original's next guide (`NominalGuide.controls`)
                self.follower.set_trajectory(np.concatenate([it.nominal, goal[None]]))
                since_replan = 0
            new, why = self.executor.step(x, self.follower.command(x).dq_R, branch)
            since_replan += 1
            if new is None:
                self.rejected_steps += 1
                last_reason = why
                since_replan = o.replan_every_steps  # fresh samples next time
                continue
            path.extend(new)
            x = new[-1]
            steps += 1
