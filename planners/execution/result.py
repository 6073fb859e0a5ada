"""`ExecutionResult`: one executed task, with what the monitor measured and did."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.execution.actions import Event
from toolkit import JOINT_NAMES

OUTCOMES: tuple[str, ...] = ("success", "person resisting", "failed")


@dataclass(frozen=True)
class ExecutionResult:
    """One executed task.

    Attributes:
        success: True when the task met every condition of `planners.execution.execute`.
        outcome: One of `OUTCOMES`: ``person resisting`` when the robot yielded to the person
            until the task ended (the force limit kept), else ``success`` or ``failed``.
        reason: ``""`` on success, else the first reason it failed.
        scene, seed, planner, disturbance: What ran.
        disturbance_scale: The factor its magnitudes were multiplied by.
        executed_states: Simulated states at the monitor's rate (n, 10) [rad], read from the
            physics (the shoulder's ball joint as the three angles that reproduce it).
        executed_times_s: Their simulated times (n,) [s].
        executed_model_residuals: Each state's grasp residual in the planning model in use at
            its time (the grasp the monitor estimated), by plain forward kinematics (n, 2)
            [m, rad]: what a replay of the record through Pinocchio finds.
        executed_weld_gaps: The simulated gap between cuff and forearm at the same estimated
            grasp (n, 2) [m, rad]: what the physics has.
        executed_grasp_force_n: The largest interaction force at the grasp over the physics
            steps up to each state (n,) [N] (NaN at the first, before any step).
        replans: Plans made after the first (retries of the first included).
        repairs: Recoveries from a drifted, yielded or held physical state (each either
            reconnects to the plan or is followed by a replan).
        slowdowns, holds, yields, regrasps: How often the monitor slowed the trajectory, held
            still (for a margin, or while it repaired or replanned), yielded to the arm, and
            re-estimated the grasp.
        initial_plan_success: Whether the first plan succeeded.
        initial_planning_time_s, total_planning_time_s: Wall time of the first / all plans [s].
        replan_latencies_s: Wall time of each recovery (correction, reconnection or plan,
            timing and checks): the robot held that long in the simulation [s].
        start_change_rad: Largest joint change from the given start to the planned one (0
            unless the start was projected on request) [rad].
        executed_time_s: Simulated time of the task [s]; wall_time_s: its wall time [s].
        max_contact_pos_error_m, max_contact_rot_error_rad: Largest simulated grasp gap.
        min_clearance_m: Smallest signed distance over the checked pairs [m].
        max_rom_overshoot_rad: Largest excess of an arm joint past its range [rad].
        arm_contact_s: How long the person's arm pressed against the body or the furniture while
            the robot gave way or held still [s] (the person's doing, e.g. a spasm; any other
            collision fails the task).
        peak_grasp_force_n: Largest interaction force at the grasp, transients included [N].
        quasi_static_force_n: Largest force held for at least `QUASI_STATIC_S` [N] (what the
            quasi-static limit bounds).
        force_limit_n, transient_force_limit_n: The scene's quasi-static and transient grasp
            force limits (`physics.max_grasp_force_n`, ``transient_grasp_force_n``) [N].
        rom_tolerance_rad: How far past its range an arm joint may be before it is a
            violation (``execution.rom_tolerance_rad``) [rad].
        peak_arm_speed_rad_s: Largest arm joint speed [rad/s].
        goal_error_m: Grasp point to the goal's, at the end [m].
        ee_move_distance_m: Path length of the grasp point [m].
        joint_limit_violation_fraction: Share of executed states outside a limit or range.
        projection_calls: Projector calls over all plans.
        checker_acceptance_rate: Share of states the learned checker accepted, or None.
        slip_simulated_m: How far the simulated cuff slid along the forearm [m].
        slip_estimated_m: The monitor's last estimate of it [m].
        goal_moved_m: How far the first plan's goal holds the grasp from the goal given [m]:
            0, or a goal inside the execution's margins moved into them (an event says so;
            success and ``goal_error_m`` are judged on the goal given).
        events: What the monitor did when (`planners.execution.Event`).
    """

    success: bool
    outcome: str
    reason: str
    scene: str
    seed: int
    planner: str
    disturbance: str
    disturbance_scale: float
    executed_states: np.ndarray
    executed_times_s: np.ndarray
    executed_model_residuals: np.ndarray
    executed_weld_gaps: np.ndarray
    executed_grasp_force_n: np.ndarray
    replans: int
    repairs: int
    slowdowns: int
    holds: int
    yields: int
    regrasps: int
    initial_plan_success: bool
    initial_planning_time_s: float
    total_planning_time_s: float
    replan_latencies_s: tuple[float, ...]
    start_change_rad: float
    executed_time_s: float
    wall_time_s: float
    max_contact_pos_error_m: float
    max_contact_rot_error_rad: float
    min_clearance_m: float
    max_rom_overshoot_rad: float
    arm_contact_s: float
    peak_grasp_force_n: float
    quasi_static_force_n: float
    force_limit_n: float
    transient_force_limit_n: float
    rom_tolerance_rad: float
    peak_arm_speed_rad_s: float
    goal_error_m: float
    ee_move_distance_m: float
    joint_limit_violation_fraction: float
    projection_calls: int
    checker_acceptance_rate: float | None
    slip_simulated_m: float
    slip_estimated_m: float
    goal_moved_m: float = 0.0
    events: tuple[Event, ...] = field(default_factory=tuple)

    @property
    def real_time_factor(self) -> float:
        """Simulated over wall time, planning included."""
        return self.executed_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def to_json(self) -> dict[str, Any]:
        """Every field, arrays as lists, non-finite numbers as null."""
        out: dict[str, Any] = {"joint_names": list(JOINT_NAMES)}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            if isinstance(v, np.ndarray):
                v = (
                    np.where(np.isfinite(v), v, None).tolist()
                    if v.dtype.kind == "f"
                    else v.tolist()
                )
            elif isinstance(v, float) and not math.isfinite(v):
                v = None
            elif k == "events":
                v = [[e.time_s, e.action, e.detail] for e in v]
            elif isinstance(v, tuple):
                v = list(v)
            out[k] = v
        out["real_time_factor"] = self.real_time_factor
        return out
