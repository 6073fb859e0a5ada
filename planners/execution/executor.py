"""Execute a plan in the physics model with a monitor that acts, until the arm is at its goal.

`execute` plans (any registered planner), times the path and checks it between waypoints
(`planners.execution.timed_path`), and runs it in MuJoCo (`toolkit.physics`) under a named
disturbance. Two loops watch it:

- **Force limiting, at every physics step** (as a wrist force/torque loop runs): above the
  scene's ``force_slow_fraction`` of ``physics.max_grasp_force_n`` the trajectory's time runs
  slower (time scaling, down to a stop at ``force_yield_fraction``); above that the robot
  **yields**: it floats (`toolkit.physics.Simulation.step_floating`: gravity compensated, no
  stiffness, its integral action cleared), so the person moves it. Once the force has stayed
  below ``force_resume_fraction`` of the limit for ``yield_dwell_s`` it **resumes** (a repair
  from where it was pushed to); yielding longer than ``max_yield_s`` ends the task as "person
  resisting".
- **The monitor, at ``execution.monitor_rate_hz``**: it reads the simulated state and checks it
  with our own test (range of motion, limits, collisions, the smallest clearance, the grasp gap)
  and acts: an arm joint pushed to within ``rom_guard_rad`` of its limit beyond where the plan
  has it, a clearance below ``clearance_guard_m``, a robot joint ``drift_joint_rad`` off the plan
  or a grasp gap past ``drift_contact_*``: it **holds** and **repairs**. A gap along the forearm
  is a slipped cuff: a **re-grasp estimate** (`planners.execution.slip`) moves the planning
  models' grasp before the repair. A trajectory that ends away from the goal is **replanned**.

A repair starts from the physical state (`planners.execution.repair`): the robot is solved for
the arm's measured angles, an arm outside the range the plans keep is brought back along a
certified path, and the robot reconnects to the plan's remaining waypoints (a repair) or plans
anew from there (a **replan**). Meanwhile the robot holds still for as long as this really takes
(its measured wall time; ``hold_s`` fixes it instead, for records that are the same on any
machine). The replanning budget (``execution.max_replans`` new plans) and the task time limit end
it (**abort**).

Every action is an `Event` with its simulated time.

Plans keep the scene's ``execution.planning_collision_margin_m`` from collisions and
``planning_rom_margin_rad`` inside the range of motion, with the shoulder's orientation
``planning_gimbal_margin_rad`` from its range near the gimbal (`ExecutionContext.planning`). A
goal inside those margins is moved to the state inside them whose shoulder turns least, within
half the goal tolerance (`planners.execution.goal.goal_inside_margins`; an event says so, and
success is judged on the goal given); where there is none, or the start lies inside the
margins, the plan falls back to the scene's own limits.

The shoulder has a gimbal singularity at 90 degrees of abduction, so drift is judged on the
robot's joints and the grasp, not on the arm's coordinates.

Task success: the grasp point within ``goal_tolerance_m`` of the goal's and the grasp frame's
orientation within ``goal_tolerance_rad`` of the goal's, every executed state valid within the
tolerances (no arm joint more than ``rom_tolerance_rad`` past its range, no collision, grasp gap
within the contact tolerance), no force held above ``physics.max_grasp_force_n`` for
`QUASI_STATIC_S` or more, and no transient above ``physics.transient_grasp_force_n``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.checker_mode import StateChecker
from planners.execution.actions import (
    ABORT,
    HOLD,
    NOTE,
    REGRASP_ESTIMATE,
    REPAIR,
    REPLAN,
    RESUME,
    SLOW_DOWN,
    SPEED_RESTORED,
    YIELD,
    Event,
)
from planners.execution.context import ExecutionContext, execution_context
from planners.execution.goal import (
    at_goal,
    goal_inside_margins,
    goal_within_tolerance,
    grasp_distance_m,
)
from planners.execution.record import Record
from planners.execution.repair import RECONNECT_OFFSETS, RECONNECT_WINDOW, correct, reconnect
from planners.execution.result import ExecutionResult
from planners.execution.slip import estimate_slip
from planners.execution.timed_path import concatenate, still, timed_correction, timed_path
from planners.plan import plan
from planners.registry import PlannerOptions
from planners.result import PlanResult, certify_path
from planners.timing import Trajectory, joint_limits
from toolkit import (
    JOINT_NAMES,
    ArgumentError,
    CoupledSystem,
    PhysicsError,
    ProjectionError,
    StateError,
    TimingError,
)

SETTLE_S = 0.3  # after a trajectory ends, before the goal is judged [s]
# a slip repair re-solves the waypoints of the nearer reconnections first (the robot waits for
# them: most reconnections join there), the farther ones only where those do not join
NEAR_OFFSETS = RECONNECT_OFFSETS[:2]
REACH_SLACK = 4  # waypoints re-solved past the farthest a reconnection from the arm's nearest tries
SCALE_RATE_PER_S = 5.0  # how fast the time scaling may change [1/s]
CLEARANCE_PUSH_M = 5e-4  # the clearance this much below the plan's is a push toward collision
ROM_PUSH_RAD = 0.005  # an arm joint this much further out than the plan is being pushed [rad]
SLIP_RESOLUTION_M = 1e-4  # slip estimates are rounded to this (one planning model each) [m]
SLIP_FILTER_S = 0.5  # the cuff sensor's along-forearm reading, low-passed over this [s]
SLIP_REPLAN_M = 2e-3  # the plan is repaired onto the estimated grasp once it is this far [m]
GIMBAL_RAD = 0.2  # abduction this near 90 deg: flexion and rotation are guarded as one rotation
RETRY_HOLD_S = 0.2  # after a failed repair the robot holds this long before trying again [s]
MAX_REPAIR_ATTEMPTS = 40  # recoveries of one task, reconnections included
STOPPED_SCALE = 0.05  # time scaling this low: the force has stopped the trajectory
RESTORE_FRACTION = 0.9  # speed is restored below this fraction of the slow-down level
BRAKE_S = 0.05  # a moving robot is stopped over this long, not at once [s]
BEHIND_S = 0.5  # the robot may run this far behind the trajectory's schedule [s]
HOLD_LEAD_RAD = 0.01  # a hold keeps at most this much of its target's lead on the robot [rad]
LEAD_RELEASE_S = 0.5  # ... and a trajectory after it lets go of that lead over this long [s]
STILL_RAD_S = 0.01  # a robot slower than this (every joint) stops at once [rad/s]
# a probe of `_near_range` this far past the range is outside it: more than the angle readings'
# own error (`toolkit.physics.shoulder.EXACT_RAD`, 2e-5 rad) [rad]
OUTSIDE_RAD = 1e-4
FLOAT_CHECK_S = 0.004  # while floating, the margins are looked at this often, not per tick [s]


@dataclass(frozen=True)
class Push:
    """A drift injected on purpose (tests, demonstrations): from ``time_s`` for ``duration_s``
    [s], the generalised force ``torque_nm`` (10,) [N m] acts at the joints (someone bumps the
    robot, or the person jerks the arm)."""

    time_s: float
    duration_s: float
    torque_nm: tuple[float, ...]


class _AbortedError(Exception):
    def __init__(self, reason: str) -> None:
        self.reason = reason


class _Task:
    """One task's control state: the trajectory, the mode, the force loop, the monitor."""

    def __init__(
        self,
        ctx: ExecutionContext,
        sim: Any,
        goal_x: np.ndarray,
        make_plan: Any,
        plans: list[PlanResult],
        hold_s: float | None,
        continuing: bool = False,
    ) -> None:
        self.base = ctx
        self.continuing = continuing
        self.t0 = sim.time_s  # the task's start on the simulation's clock [s]
        self.ctx = ctx
        self.sim = sim
        self.goal_x = goal_x
        self.make_plan = make_plan
        self.plans = plans
        self.hold_s = hold_s
        scene = ctx.system.scene
        self.spec = scene.execution
        self.limit_n = scene.physics.max_grasp_force_n
        self.dt = sim.timestep_s
        self.steps_per_tick = max(1, round(1.0 / (self.spec.monitor_rate_hz * self.dt)))
        self.float_check_steps = max(1, round(FLOAT_CHECK_S / self.dt))
        self.float_steps = 0
        self.rec = Record(ctx.system, self.steps_per_tick)
        self.events: list[Event] = []
        self.mode = "track"
        self.traj: Trajectory | None = None
        self.path = np.empty((0, 10))
        self.t_traj = 0.0
        self.ended_at: float | None = None
        self.scale = 1.0
        self.slowed = False
        self.q_hold = np.zeros(6)
        self.q_target = np.zeros(6)  # the robot's last position target [rad]
        self.lead: np.ndarray | None = None  # a hold's lead, let go of while tracking [rad]
        self.lead_since = 0.0
        self.yield_start = 0.0
        self.float_blocked = False  # yielding at a range-of-motion or clearance margin
        self.brake: tuple[float, np.ndarray, np.ndarray] | None = None  # (t0 [s], q0, qd0)
        self.high_since: float | None = None  # the force above the yield level since [s]
        self.low_since: float | None = None
        self.slip_est = 0.0
        self.slip_filtered = 0.0  # the along-forearm reading, low-passed [m]
        self.repairs = self.slowdowns = self.holds = self.yields = self.regrasps = 0
        self.attempts = 0
        self.latencies: list[float] = []
        self.held_ref: np.ndarray | None = None
        self.plan_slip = 0.0  # the slip the followed trajectory's model assumes [m]
        self.slip_dq = np.zeros(6)  # the robot's target offset for the slip it does not [rad]
        self.force = 0.0  # the grasp force after the last step [N]
        self.last_x = np.zeros(10)  # the state the monitor read last
        self.robot_speed = joint_limits(ctx.system)[0][:6]  # the care speed limits [rad/s]
        self.goal_moved_m = 0.0  # the first plan's goal from the goal given [m]

    # ---- bookkeeping
    def event(self, action: str, detail: str) -> None:
        self.events.append(Event(self.sim.time_s, action, detail))

    def abort(self, reason: str) -> None:
        self.event(ABORT, reason)
        raise _AbortedError(reason)

    # ---- the physics step with the force loop
    def step(self) -> None:
        sim, spec, L = self.sim, self.spec, self.limit_n
        force = self.force
        # the integral action holds the arm's weight; it is frozen while the person pushes
        calm = force <= spec.force_slow_fraction * L
        if self.mode != "yield" and self._must_yield(force):
            self.mode = "yield"
            self.yields += 1
            self.yield_start = sim.time_s
            self.float_blocked = False
            self.float_steps = 0
            self.brake = None
            self.low_since = self.high_since = None
            self.event(YIELD, f"grasp force {force:.0f} N > {spec.force_yield_fraction:.0%} limit")
            if self._near_range(self.read_state(None)):
                self._block_float()
        if self.mode == "track":
            lo, hi = spec.force_slow_fraction * L, spec.force_yield_fraction * L
            target = 1.0 if force <= lo else max(0.0, (hi - force) / (hi - lo))
            rate = SCALE_RATE_PER_S * self.dt
            self.scale = float(np.clip(target, self.scale - rate, self.scale + rate))
            if self.scale < 1.0 and not self.slowed:
                self.slowed = True
                self.slowdowns += 1
                self.event(SLOW_DOWN, f"grasp force {force:.0f} N")
            elif self.scale >= 1.0 and self.slowed and force < RESTORE_FRACTION * lo:
                self.slowed = False
                self.event(SPEED_RESTORED, f"grasp force {force:.0f} N")
            q, qd = self.traj.sample(self.t_traj)
            self.t_traj += self.scale * self.dt
            self.q_target = q[:6] + self.slip_dq
            if self.lead is not None:  # a hold's load, let go of gradually
                left = 1.0 - (sim.time_s - self.lead_since) / LEAD_RELEASE_S
                self.q_target = self.q_target + max(left, 0.0) * self.lead
                self.lead = None if left <= 0.0 else self.lead
            sim.step(self.q_target, qd[:6] * self.scale, calm)
        elif self.mode == "hold" and self.brake is not None:  # stopping before it holds
            self.q_target, qd_target = self._braking()
            sim.step(self.q_target, qd_target, calm)
        elif self.mode == "hold":
            self.q_target = self.q_hold
            sim.step(self.q_hold, np.zeros(6), calm)
        elif self.float_blocked:  # yielding at a margin: it brakes to a stop and holds there
            self.q_target, qd_target = self._braking()
            sim.step(self.q_target, qd_target, calm)
        else:  # yield: the robot floats and the person moves it (`Simulation.step_floating`)
            sim.step_floating(self.robot_speed)
            self.q_target = sim.robot_position()
            # a person who held against the robot flings the arm once it floats: faster than
            # the monitor's ticks, so the margins are looked at every few milliseconds
            self.float_steps += 1
            if self.float_steps % self.float_check_steps == 0:
                ahead_s = self._ahead_s(self.float_check_steps)
                if self._at_margin(self.read_state(None), ahead_s):
                    self._block_float()
        self.force = sim.grasp_force_n()
        self.rec.force(self.force)

    def _must_yield(self, force_n: float) -> bool:
        """Whether the robot yields now: the force has stayed above the yield level (or kept
        the trajectory stopped) for ``yield_delay_s``. A shorter peak (a spasm) is a transient
        the robot carries, still: floating through it would not lower the force (the robot's
        own inertia carries the impulse) but would turn it into a motion of the arm that has
        to be stopped later."""
        spec, t = self.spec, self.sim.time_s
        # a force that keeps the time scaling at a stop (just under the yield level: a
        # person who holds still, e.g. a stretch reflex) counts as above it
        stopped = (
            self.mode == "track"
            and self.scale <= STOPPED_SCALE
            and force_n > spec.force_slow_fraction * self.limit_n
        )
        if force_n <= spec.force_yield_fraction * self.limit_n and not stopped:
            self.high_since = None
            return False
        self.high_since = t if self.high_since is None else self.high_since
        return t - self.high_since >= spec.yield_delay_s

    def _braking(self) -> tuple[np.ndarray, np.ndarray]:
        """The robot's targets while it brakes from the speed it was pushed at to a stop, at a
        constant deceleration over `BRAKE_S` (a stop at once would be a force spike)."""
        t0, q0, v0 = self.brake
        tau = min(self.sim.time_s - t0, BRAKE_S)
        if tau >= BRAKE_S and v0.any():
            # stopped: it holds where it came to rest with the load it bears there
            # (`_loaded_rest`), not where the ramp would have ended (an arm stopped by something
            # else must not be pushed on into it)
            self.brake = (t0, self._loaded_rest(), np.zeros(6))
            return self.brake[1], self.brake[2]
        return q0 + v0 * (tau - tau * tau / (2.0 * BRAKE_S)), v0 * (1.0 - tau / BRAKE_S)

    # ---- the monitor
    def run(self, first: PlanResult) -> str:
        """Execute from ``first``; returns the failure reason or ``""``."""
        traj = timed_path(self.ctx.system, first.path)
        if self.continuing:  # from where the simulation is, holding as it held
            self.q_target = self.sim.robot_target()
            x = self.read_state(traj.positions[0])
        else:
            self.sim.reset(traj.positions[0])
            self.q_target = self.sim.robot_position()
            x = self.sim.state()
        self.t0 = self.sim.time_s
        self.rec.tick(self.t0, x, self.sim.grasp_residual(), self.ctx.system)
        self._follow(traj, first.path)
        while True:
            for _ in range(self.steps_per_tick):
                self.step()
            why = self.tick()
            if why == "at goal":
                return ""
            if why:
                self.recover(why)

    def _follow(self, traj: Trajectory, path: np.ndarray, slip_m: float = 0.0) -> None:
        self.traj, self.path, self.t_traj, self.ended_at = traj, path, 0.0, None
        self.plan_slip, self.slip_dq = slip_m, np.zeros(6)
        # the trajectory starts at the robot's measured position: the load the robot bore (its
        # target's lead) is let go of over `LEAD_RELEASE_S`, not at once
        q = self.sim.robot_position()
        self.lead = np.clip(self.q_target - q, -HOLD_LEAD_RAD, HOLD_LEAD_RAD)
        self.lead_since = self.sim.time_s
        self.mode, self.scale, self.slowed = "track", 1.0, False

    def tick(self) -> str:
        """One monitor tick; returns why to recover ("" for nothing, "at goal" to end)."""
        sim, spec = self.sim, self.spec
        t = sim.time_s
        ref = self.traj.sample(self.t_traj)[0] if self.traj is not None else None
        x = self.read_state(ref)
        self.last_x = x
        gap = self._track_slip()
        self.rec.speed = max(self.rec.speed, float(np.abs(sim.velocity()[6:]).max()))
        gives_way = self.mode != "track"
        self.rec.tick(t, x, gap, self.ctx.system, sim.shoulder_range_error_rad, gives_way)
        if t - self.t0 >= spec.task_time_limit_s:
            if self.mode == "yield" or (self.yields and t - self.yield_start < spec.max_yield_s):
                self.abort(f"person resisting: task time limit {spec.task_time_limit_s:g} s")
            self.abort(f"task time limit {spec.task_time_limit_s:g} s reached")
        if self.mode == "yield":
            force = sim.grasp_force_n()
            if not self.float_blocked and self._at_margin(x, self._ahead_s(self.steps_per_tick)):
                self._block_float()
            low = spec.force_yield_fraction if self.float_blocked else spec.force_resume_fraction
            if force < low * self.limit_n:
                self.low_since = t if self.low_since is None else self.low_since
                if t - self.low_since >= spec.yield_dwell_s:
                    self.event(RESUME, f"grasp force {force:.0f} N for {spec.yield_dwell_s:g} s")
                    return "resume after yielding"
            else:
                self.low_since = None
            if t - self.yield_start > spec.max_yield_s:
                self.abort(f"person resisting: yielded for {spec.max_yield_s:g} s")
            return ""
        if abs(self.slip_est - self.plan_slip) > SLIP_REPLAN_M:
            return f"cuff {self.slip_est * 1e3:.1f} mm from where the plan holds it"
        if gap[0] > spec.drift_contact_pos_m or gap[1] > spec.drift_contact_rot_rad:
            return f"grasp drift {gap[0] * 1e3:.2f} mm, {gap[1]:.3f} rad"
        why = self._guard(x, ref)
        if why:
            return why
        dev = self._off_path_rad(x, ref)
        if dev > spec.drift_joint_rad:
            return f"robot {dev:.3f} rad off the plan"
        if self.t_traj >= self.traj.duration_s:
            self.ended_at = t if self.ended_at is None else self.ended_at
            if t - self.ended_at >= SETTLE_S:
                if at_goal(self.base.system, x, self.goal_x):
                    return "at goal"
                return "trajectory ended away from the goal"
        return ""

    def _off_path_rad(self, x: np.ndarray, ref: np.ndarray) -> float:
        """How far the robot is from the trajectory's path where it has been over the last
        `BEHIND_S` (the largest joint's distance to the nearest sample there, or to ``ref``,
        where the schedule is now) [rad]: a robot that tracks the path behind its schedule (a
        controller's lag) is on the plan."""
        traj = self.traj
        lo = np.searchsorted(traj.times_s, self.t_traj - BEHIND_S)
        hi = max(np.searchsorted(traj.times_s, self.t_traj, side="right"), lo + 1)
        window = np.vstack([traj.positions[lo:hi, :6], ref[:6]])
        return float(np.abs(window - x[:6]).max(axis=1).min())

    def _shoulder_pushed_out(self, ref: np.ndarray) -> bool:
        """Whether the shoulder is more than half the tolerance past its range and further out
        than the trajectory has it by a quarter of it (a recovery that brings it back in starts
        out there)."""
        tol, err = self.spec.rom_tolerance_rad, self.sim.shoulder_range_error_rad
        if err <= 0.5 * tol:
            return False
        m = self.ctx.system.model
        planned = self.sim.physics.shoulder.nearest_inside(ref[6:9], m.x_lower[6:9], m.x_upper[6:9])
        return err > planned[1] + 0.25 * tol

    def _block_float(self) -> None:
        """Floating further would let the arm past its range or into a collision (a push on
        the robot itself moves it too): brake to a stop and hold there (it resumes below the
        yield level)."""
        sim = self.sim
        self.float_blocked = True
        v0 = np.clip(sim.robot_velocity(), -self.robot_speed, self.robot_speed)
        self.brake = (sim.time_s, self._loaded_rest(), v0)

    def _near_range(self, x: np.ndarray) -> bool:
        """Whether floating from ``x`` could fling the arm out of its range: an arm joint within
        ``rom_guard_rad`` of its range, or the shoulder's orientation within it (turned that
        far, it can be past its range). A person who held against the robot flings the arm the
        moment it floats (supine 111 kg, resisting 20 N m: 0.9 rad/s within 25 ms, too fast
        to stop in the range from 20 mrad inside it), so a yield that starts there holds."""
        spec, m = self.spec, self.ctx.system.model
        room = np.minimum(x[6:] - m.x_lower[6:], m.x_upper[6:] - x[6:])
        if room[3] < spec.rom_guard_rad:  # the elbow: its angle is its orientation
            return True
        shoulder = self.sim.physics.shoulder
        r = shoulder.range_error_within(x[6:9], m.x_lower[6:9], m.x_upper[6:9], spec.rom_guard_rad)
        return r > OUTSIDE_RAD

    def _ahead_s(self, steps: int) -> float:
        """How far ahead a margin is looked for when it is looked at every ``steps`` physics
        steps: the next two looks and the braking distance [s]."""
        return 2.0 * steps * self.dt + 0.5 * BRAKE_S

    def _at_margin(self, x: np.ndarray, ahead_s: float) -> bool:
        """Whether, at the speed it moves, an arm joint will be within ``rom_guard_rad`` of its
        range (or the shoulder, its orientation extrapolated, past it) or the clearance below
        ``clearance_guard_m`` within ``ahead_s`` [s]."""
        spec, m, sim = self.spec, self.ctx.system.model, self.sim
        arm = x[6:]
        room = np.minimum(arm - m.x_lower[6:], m.x_upper[6:] - arm)
        arm_speed = float(np.abs(sim.velocity()[6:]).max())
        grasp_speed = float(np.linalg.norm(sim.robot_jacobian()[:3] @ sim.robot_velocity()))
        tol = 0.5 * spec.rom_tolerance_rad
        return bool(
            room.min() < spec.rom_guard_rad + arm_speed * ahead_s
            or sim.shoulder_range_error_rad > tol
            or self.rec.last_clearance < spec.clearance_guard_m + grasp_speed * ahead_s
            or sim.shoulder_range_error_ahead_rad(ahead_s, m.x_lower, m.x_upper) > tol
        )

    def _guard(self, x: np.ndarray, ref: np.ndarray) -> str:
        """A range-of-motion or clearance margin being crossed, in words, or ""."""
        spec, m = self.spec, self.ctx.system.model
        lo, hi = m.x_lower[6:], m.x_upper[6:]
        arm, plan_arm = x[6:], ref[6:]
        if self._shoulder_pushed_out(ref):
            return f"shoulder {self.sim.shoulder_range_error_rad:.4f} rad past its range"
        near_gimbal = abs(abs(arm[1]) - math.pi / 2) < GIMBAL_RAD
        for j in range(4):
            if near_gimbal and j in (0, 2):
                continue  # flexion and rotation are ill-defined there: the rotation excess is not
            low = arm[j] - lo[j] < spec.rom_guard_rad and arm[j] < plan_arm[j] - ROM_PUSH_RAD
            high = hi[j] - arm[j] < spec.rom_guard_rad and arm[j] > plan_arm[j] + ROM_PUSH_RAD
            if low or high:
                return (
                    f"{JOINT_NAMES[6 + j]} pushed to within {spec.rom_guard_rad:g} rad of its range"
                )
        if self.rec.last_clearance < spec.clearance_guard_m:
            # where the plan itself runs this close (its goal inside the margins), only a
            # clearance smaller than the plan's is a push toward a collision
            planned = self.rec.clearance_of(ref, self.ctx.system)
            if self.rec.last_clearance < planned - CLEARANCE_PUSH_M:
                return f"clearance {self.rec.last_clearance * 1e3:.1f} mm"
        return ""

    def recover(self, why: str) -> None:
        """Hold, repair from the physical state and follow the result (or try again)."""
        sim, spec = self.sim, self.spec
        if why not in ("trajectory ended away from the goal",):
            self.repairs += 1
        while True:
            self.attempts += 1
            if self.attempts > MAX_REPAIR_ATTEMPTS:
                self.abort(
                    f"{MAX_REPAIR_ATTEMPTS} recoveries without reaching the goal; last: {why}"
                )
            if sim.time_s - self.t0 >= spec.task_time_limit_s:
                self.abort(f"task time limit {spec.task_time_limit_s:g} s reached; last: {why}")
            self.mode = "hold"
            self.holds += 1
            self.event(HOLD, why)
            self._stop()
            if self.mode == "yield":
                return  # the force rose while stopping: yield first, recover when it falls
            self.q_hold = self._loaded_rest()
            self.held_ref = self.read_state(self.held_ref if self.traj is None else None)
            wall = time.perf_counter()
            outcome = self._repair(self.held_ref, why)
            latency = time.perf_counter() - wall if outcome is None else outcome[-1]
            self.latencies.append(latency)
            self._hold(latency if self.hold_s is None else self.hold_s)
            if self.mode == "yield":
                return  # the force rose while holding: yield first, recover when it falls
            if outcome is not None:
                action, traj, path, detail, slip, _ = outcome
                self.event(action, detail)
                self._follow(traj, path, slip)
                return
            self._hold(RETRY_HOLD_S)
            if self.mode == "yield":
                return

    def _loaded_rest(self) -> np.ndarray:
        """The position target that holds the robot where it is with the load it bears: its
        position plus its last target's lead on it, at most `HOLD_LEAD_RAD` per joint. A target
        at the bare position lets go of that lead, and a person pushing moves the robot on by
        it (about 7 mrad at 120 N: near the gimbal, most of a shoulder's overshoot)."""
        q = self.sim.robot_position()
        return q + np.clip(self.q_target - q, -HOLD_LEAD_RAD, HOLD_LEAD_RAD)

    def _stop(self) -> None:
        """A robot still moving brakes to a stop over `BRAKE_S` (at constant deceleration: a
        stop at once turns its speed into a force spike at the grasp, 360 N from 0.7 rad/s);
        the repair starts from where it stopped."""
        v0 = np.clip(self.sim.robot_velocity(), -self.robot_speed, self.robot_speed)
        if np.abs(v0).max() < STILL_RAD_S:
            return
        self.brake = (self.sim.time_s, self._loaded_rest(), v0)
        self._hold(BRAKE_S)
        if self.mode == "hold":  # (yielding meanwhile, a brake may be the float's own)
            self.brake = None

    def _hold(self, seconds: float) -> None:
        ticks = max(1, math.ceil(seconds / (self.steps_per_tick * self.dt)))
        for _ in range(ticks):
            for _ in range(self.steps_per_tick):
                self.step()
            self.tick_while_held()
            if self.mode == "yield":
                return

    def read_state(self, ref: np.ndarray | None) -> np.ndarray:
        """The physical state, the shoulder's angles inside the range where they can be."""
        m = self.ctx.system.model
        return self.sim.state(ref, m.x_lower, m.x_upper)

    def _track_slip(self) -> tuple[float, float]:
        """Read the cuff sensor; move the estimated grasp when the cuff slid along the forearm
        (a re-grasp estimate); return the gap at the estimated grasp (m, rad)."""
        sim = self.sim
        offset = sim.grasp_offset_in_robot_frame_m()
        est = estimate_slip(offset, self.base.grasp_distance_m)
        along = abs(est.slip_m - self.slip_est)
        tick_s = self.steps_per_tick * self.dt
        self.slip_filtered += (est.slip_m - self.slip_filtered) * min(1.0, tick_s / SLIP_FILTER_S)
        moved = along > self.spec.regrasp_step_m and est.across_m < 0.5 * along
        # a cuff that has come to rest: the estimate is refined to the steady reading (the weld
        # is stiff, so a few tenths of a millimetre left over are tens of newtons)
        settled = (
            abs(self.slip_filtered - self.slip_est) > 1.5 * SLIP_RESOLUTION_M
            and abs(est.slip_m - self.slip_filtered) < SLIP_RESOLUTION_M
            and est.across_m < 0.5 * abs(self.slip_filtered - self.slip_est)
        )
        if moved or settled:
            value = est.slip_m if moved else self.slip_filtered
            self.slip_est = round(value / SLIP_RESOLUTION_M) * SLIP_RESOLUTION_M
            self.regrasps += 1
            self.ctx = self.base.with_grasp_distance(self.base.grasp_distance_m - self.slip_est)
            self.event(
                REGRASP_ESTIMATE,
                f"cuff slid {self.slip_est * 1e3:.2f} mm toward the elbow: grasp at "
                f"{self.ctx.grasp_distance_m * 1e3:.1f} mm from the elbow",
            )
        if self.slip_est != self.plan_slip:
            self._compensate_slip()  # at every tick: the Jacobian changes along the trajectory
        gap_vec = offset - np.array([self.slip_est, 0.0, 0.0])
        return float(np.linalg.norm(gap_vec)), sim.grasp_residual()[1]

    def _compensate_slip(self) -> None:
        """Until the plan is repaired onto the estimated grasp, the robot's targets are offset so
        that the cuff sits nearer the elbow by the slip the plan does not know of (the arm stays
        where the plan has it)."""
        sim = self.sim
        axis = sim.data.xmat[sim.physics.grasp_bodies[0]].reshape(3, 3)[:, 0]  # along the forearm
        twist = np.concatenate([-(self.slip_est - self.plan_slip) * axis, np.zeros(3)])
        self.slip_dq = np.linalg.lstsq(sim.robot_jacobian(), twist, rcond=1e-3)[0]

    def tick_while_held(self) -> None:
        sim, ctx = self.sim, self.ctx
        x = self.read_state(self.held_ref)
        gap = self._track_slip()
        ctx = self.ctx
        self.rec.tick(sim.time_s, x, gap, ctx.system, sim.shoulder_range_error_rad, True)

    def _repair(
        self, x: np.ndarray, why: str
    ) -> tuple[str, Trajectory, np.ndarray, str, float, float] | None:
        """A trajectory from the physical state ``x`` back onto a plan, the slip its model
        assumes and how long the robot waits before it starts moving [s] (measured), or None
        (an event says why).

        The robot starts on the first part (the correction and the segment onto the plan) as
        soon as that part is timed; the rest of the plan is timed while it moves, and where that
        takes longer than the first part, the robot waits at their junction (the trajectory
        holds still there for the difference)."""
        wall = time.perf_counter()
        ctx, spec, slip = self.ctx, self.spec, self.slip_est
        ref = self.traj.sample(self.t_traj)[0] if self.traj is not None else None
        corr = correct(ctx.system, ctx.planning, x, 2.0 * spec.drift_joint_rad, ref)
        if not corr.success:
            self.event(NOTE, f"no correction from the measured state: {corr.reason}")
            return None
        remaining, later = self._remaining(corr.end, NEAR_OFFSETS)
        action, joined, deferred_s = REPAIR, None, 0.0
        if why != "trajectory ended away from the goal" and len(remaining):
            joined = reconnect(ctx.system, corr.end, remaining)
            if joined is None and len(later):
                # the nearer waypoints re-solved for a moved grasp did not join: the farther
                # ones too, and the reconnection tried again
                remaining, later = self._remaining(corr.end)
                joined = None if not len(remaining) else reconnect(ctx.system, corr.end, remaining)
        if joined is not None and len(later):
            # the plan's waypoints past the reconnection's reach, re-solved for the moved grasp:
            # work the robot does while it moves on the first part (not waited for)
            t_later = time.perf_counter()
            tail = self._resolved(later, remaining[-1])
            deferred_s = time.perf_counter() - t_later
            joined = None if tail is None else (joined[0], np.vstack([joined[1], tail]))
        detail = f"{why}: reconnected to the plan"
        if joined is None:
            if len(self.plans) - 1 >= spec.max_replans:
                self.abort(f"replanning budget ({spec.max_replans}) used up; last: {why}")
            p = self.make_plan(ctx, corr.end, len(self.plans))
            self.plans.append(p)
            if not p.success:
                self.event(NOTE, f"replan failed: {p.reason}")
                return None
            action, segment, rest = REPLAN, corr.end[None], p.path
            detail = f"{why}: new plan of {len(p.path)} waypoints"
            if "goal_moved_m" in p.stats:
                detail += f" to {_moved_goal_words(p)}"
        else:
            segment, rest = joined
        if corr.recovered_rom:
            detail += "; the arm brought back into its range"
        try:
            first = timed_correction(ctx.system, corr.path)
            if len(segment) > 1:
                first = concatenate(first, timed_path(ctx.system, segment, short=True))
            ready = time.perf_counter() - wall - deferred_s
            tail = timed_path(ctx.system, rest)
        except TimingError as exc:
            self.event(NOTE, f"{why}: {exc}")
            return None
        wait = time.perf_counter() - wall - ready - first.duration_s
        if self.hold_s is None and wait > 0.0:
            first = concatenate(first, still(first.positions[-1], wait))
        path = np.vstack([corr.path, segment[1:], rest[1:]])
        return action, concatenate(first, tail), path, detail, slip, ready

    def _remaining(
        self, start: np.ndarray, offsets: tuple[int, ...] = RECONNECT_OFFSETS
    ) -> tuple[np.ndarray, np.ndarray]:
        """The current path's waypoints from where the trajectory is, on the current grasp
        model: all of them, or where the grasp moved, the first ones a reconnection from
        ``start`` may reach (its arm's nearest waypoint and ``offsets`` past it) re-solved for
        the robot and certified, and the others as they are (`_resolved` takes them on); empty
        where there are none."""
        none = np.empty((0, 10))
        if self.traj is None or not len(self.path):
            return none, none
        q = self.traj.sample(self.t_traj)[0]
        k = int(np.argmin(np.abs(self.path - q).max(axis=1)))
        rest = self.path[k:]
        system = self.ctx.system
        if np.abs(rest[0] - q).max() > 0.5 or not len(rest):
            return none, none
        if system.constraint.error(rest[-1]).pos_m <= system.scene.tolerances.contact_pos_m:
            return rest, none
        # the re-solve moves the robot's joints only: the arm's nearest waypoint is the one
        # the reconnection will find nearest, give or take a few
        arm_gap = np.abs(rest[:RECONNECT_WINDOW, 6:] - start[6:]).max(axis=1)
        reach = int(np.argmin(arm_gap)) + max(offsets) + 1 + REACH_SLACK
        head = self._resolved(rest[:reach], rest[0], joins=False)
        if head is None:
            return none, none
        return head, rest[reach:]

    def _resolved(
        self, waypoints: np.ndarray, before: np.ndarray, joins: bool = True
    ) -> np.ndarray | None:
        """``waypoints`` with the robot re-solved for the current grasp, each from the one
        before (the first from ``before``), certified with the execution's margins (as plans
        are: on the scene's own test alone the new postures may run the robot at the clearance
        guard), from ``before`` on where it ``joins`` them (a waypoint on the current grasp),
        or None."""
        proj = self.ctx.system.projector("analytic")
        out = [before]
        for w in waypoints:
            q_R, _ = proj.robot_for_arm(w[6:], out[-1][:6])
            if q_R is None:
                return None
            out.append(np.concatenate([q_R, w[6:]]))
        if not certify_path(self.ctx.planning, np.array(out if joins else out[1:])).ok:
            return None
        return np.array(out[1:])


def execute(
    system: CoupledSystem | ExecutionContext,
    start: object,
    goal: object,
    *,
    planner: str = "crrtc",
    seed: int = 0,
    disturbance: str | None = None,
    disturbance_scale: float = 1.0,
    space: str | None = None,
    projector: str = "analytic",
    time_limit_s: float | None = None,
    options: PlannerOptions | None = None,
    checker: StateChecker | None = None,
    push: Push | None = None,
    project_start: bool = False,
    hold_s: float | None = None,
    simulation: Any = None,
) -> ExecutionResult:
    """Plan, time, execute under ``disturbance`` with the acting monitor, until at the goal.

    Args:
        system: The scene's coupled system (its scene needs the ``[timing]``, ``[physics]``,
            ``[disturbances]`` and ``[execution]`` tables), or its `ExecutionContext`.
        start, goal: States (10,) [rad] as `planners.plan` takes them (arm goal mode). A start
            off the manifold by more than the contact tolerance is refused
            (`toolkit.OffManifoldError`) unless ``project_start``.
        planner, space, projector, time_limit_s, options, checker: Passed to every `plan` call
            (the time limit per plan).
        seed: Seeds the first plan (replan k uses ``seed + k``) and the disturbance.
        disturbance: A `toolkit.physics.DISTURBANCES` name or several joined by ``+`` (default:
            `toolkit.physics.DEFAULT_DISTURBANCE`); ``disturbance_scale`` multiplies its
            magnitudes.
        push: A drift injected on purpose.
        project_start: Project an off-manifold start (the result records the change).
        hold_s: How long the robot holds per recovery in simulated time [s]; None (default):
            as long as the recovery really took (measured).
        simulation: Continue in this `toolkit.physics.Simulation` (of the context's physics
            model, with its own disturbance) from where it is, instead of a new one reset at
            the start: the start is then its measured state (bed bathing's rounds). Times in
            the result are on its clock; ``executed_time_s`` is this task's share.

    Raises:
        SceneError: a table the execution needs is missing.
        UnknownNameError, ArgumentError: unknown disturbance or planner, negative scale, bad
            arguments of `plan`.
        StateError, OffManifoldError, ProjectionError: an invalid start or goal.
    """
    from toolkit.physics import DEFAULT_DISTURBANCE, Disturbance, Simulation

    ctx = execution_context(system)
    scene = ctx.system.scene
    if simulation is not None:
        if simulation.physics is not ctx.physics:
            raise ArgumentError("simulation", "must simulate the context's physics model")
        if disturbance is not None or push is not None:
            raise ArgumentError("simulation", "carries its own disturbance; no other is applied")
        dist = simulation.disturbance
        name, disturbance_scale = dist.name, dist.scale
    else:
        name = DEFAULT_DISTURBANCE if disturbance is None else disturbance
        dist = Disturbance(
            name, scene.disturbances, disturbance_scale, np.random.default_rng([seed, 1])
        )
    if push is not None and len(push.torque_nm) != len(JOINT_NAMES):
        raise ArgumentError("push", f"torque_nm needs {len(JOINT_NAMES)} values")
    if hold_s is not None and not (math.isfinite(hold_s) and hold_s >= 0):
        raise ArgumentError("hold_s", f"must be a number >= 0 or None, got {hold_s}")
    wall0 = time.perf_counter()

    def make_plan(c: ExecutionContext, x: object, k: int, first: bool = False) -> PlanResult:
        t = time.perf_counter()

        def query(sys_: CoupledSystem, g: object, project: bool) -> PlanResult:
            return plan(
                sys_,
                x,
                g,
                planner=planner,
                space=space,
                projector=projector,
                time_limit_s=time_limit_s,
                seed=seed + k,
                options=options,
                checker=checker,
                project_start=project,
            )

        systems = c.planning_systems
        for i, sys_ in enumerate(systems):
            try:
                return query(sys_, goal, project_start and first)
            except (StateError, ProjectionError) as exc:
                if i == 0 and len(systems) > 1 and getattr(exc, "name", "") == "goal":
                    # the goal inside the margins: a goal within half the tolerance that keeps
                    # them (the nearest shoulder orientation inside the range's margins, else
                    # any valid state there, e.g. one clear of a collision margin), rather than
                    # a whole plan without them
                    for way in ("nearest", "any"):
                        if way == "nearest":
                            near = goal_inside_margins(c.system, sys_, goal)
                        else:
                            near = goal_within_tolerance(c.system, sys_, goal, seed + k)
                        if near is None:
                            continue
                        try:
                            r = query(sys_, near, project_start and first)
                        except (StateError, ProjectionError):
                            continue
                        moved = {"goal_moved_m": grasp_distance_m(c.system, near, goal)}
                        moved["goal_moved_into_margins"] = True
                        return dataclasses.replace(r, stats={**r.stats, **moved})
                if i + 1 < len(systems):
                    continue  # inside the execution's margins: keep what the query allows
                if first:
                    raise  # the caller's own start or goal is invalid
                if isinstance(exc, StateError) and exc.name != "goal":
                    return _failed_plan(f"cannot plan from here: {exc}", time.perf_counter() - t)
                # the goal cannot be held with the grasp where it is now (a slipped cuff puts
                # the robot elsewhere): a goal within the task's own tolerance of it
                near = goal_within_tolerance(ctx.system, sys_, goal, seed + k)
                if near is None:
                    reason = f"cannot plan from here: {exc}; no goal within the tolerance"
                    return _failed_plan(reason, time.perf_counter() - t)
                try:
                    r = query(sys_, near, False)
                except (StateError, ProjectionError) as again:
                    return _failed_plan(f"cannot plan from here: {again}", time.perf_counter() - t)
                moved_m = grasp_distance_m(ctx.system, near, goal)
                return dataclasses.replace(r, stats={**r.stats, "goal_moved_m": moved_m})
        raise AssertionError("unreachable")  # pragma: no cover

    first = make_plan(ctx, start, 0, first=True)
    plans = [first]
    while not plans[-1].success and len(plans) <= scene.execution.max_replans:
        plans.append(make_plan(ctx, start, len(plans), True))
    sim = Simulation(ctx.physics, dist) if simulation is None else simulation
    goal_x = ctx.system.model.check_state(goal, "goal")
    goal_point = ctx.system.model.transform_grasp_human_to_world(goal_x).translation
    task = _Task(ctx, sim, goal_x, make_plan, plans, hold_s, simulation is not None)
    if plans[-1].success and "goal_moved_m" in plans[-1].stats:
        task.goal_moved_m = float(plans[-1].stats["goal_moved_m"])
        task.events.append(Event(task.t0, NOTE, f"planned to {_moved_goal_words(plans[-1])}"))
    if push is not None:
        sim.push = (push.time_s, push.time_s + push.duration_s, np.asarray(push.torque_nm))
        task.events.append(Event(push.time_s, NOTE, "push injected"))
    reason = ""
    if not plans[-1].success:
        reason = f"no plan in {len(plans)} attempts: {plans[-1].reason}"
    else:
        try:
            reason = task.run(plans[-1])
        except _AbortedError as exc:
            reason = exc.reason
        except TimingError as exc:
            reason = f"the first plan cannot be timed: {exc}"
        except PhysicsError as exc:
            task.events.append(Event(exc.time_s, ABORT, str(exc)))
            reason = str(exc)
    return _result(
        ctx, task, plans, first, reason, name, disturbance_scale, seed, planner, goal_point, wall0
    )


def _result(ctx, task, plans, first, reason, name, scale, seed, planner, goal_point, wall0):
    rec, sim, scene = task.rec, task.sim, ctx.system.scene
    states = np.array(rec.states) if rec.states else np.empty((0, 10))
    points = np.array(
        [ctx.system.model.transform_grasp_human_to_world(x).translation for x in states]
    )
    goal_error = float(np.linalg.norm(points[-1] - goal_point)) if len(points) else math.nan
    quasi = rec.quasi_static_force(task.steps_per_tick * task.dt)
    peak = max(rec.force_max, default=0.0)
    phys = scene.physics
    if rec.violation:  # the first failure: before any abort it caused
        reason = f"an executed state was invalid at {rec.violation}"
    if not reason and quasi > phys.max_grasp_force_n:
        reason = f"grasp force {quasi:.0f} N held above {phys.max_grasp_force_n:.0f} N"
    if not reason and peak > phys.transient_grasp_force_n:
        reason = f"transient grasp force {peak:.0f} N above {phys.transient_grasp_force_n:.0f} N"
    outcome = (
        "success"
        if not reason
        else ("person resisting" if reason.startswith("person resisting") else "failed")
    )
    accepted = sum(p.stats.get("checker_accepted", 0) for p in plans)
    judged = accepted + sum(p.stats.get("checker_rejected", 0) for p in plans)
    return ExecutionResult(
        success=not reason,
        outcome=outcome,
        reason=reason,
        scene=scene.name,
        seed=seed,
        planner=planner,
        disturbance=name,
        disturbance_scale=float(scale),
        executed_states=states,
        executed_times_s=np.array(rec.times),
        executed_model_residuals=np.array(rec.model_residuals).reshape(-1, 2),
        executed_weld_gaps=np.array(rec.gaps).reshape(-1, 2),
        executed_grasp_force_n=np.array(rec.tick_forces, dtype=float),
        replans=len(plans) - 1,
        repairs=task.repairs,
        slowdowns=task.slowdowns,
        holds=task.holds,
        yields=task.yields,
        regrasps=task.regrasps,
        initial_plan_success=first.success,
        initial_planning_time_s=first.planning_time_s,
        total_planning_time_s=sum(p.planning_time_s for p in plans),
        replan_latencies_s=tuple(task.latencies),
        start_change_rad=float(first.stats.get("start_change_rad", 0.0)),
        executed_time_s=sim.time_s - task.t0,
        wall_time_s=time.perf_counter() - wall0,
        max_contact_pos_error_m=max((g[0] for g in rec.gaps), default=0.0),
        max_contact_rot_error_rad=max((g[1] for g in rec.gaps), default=0.0),
        min_clearance_m=rec.clearance,
        max_rom_overshoot_rad=max(rec.rom, 0.0),
        arm_contact_s=rec.person_contacts * task.steps_per_tick * task.dt,
        peak_grasp_force_n=peak,
        quasi_static_force_n=quasi,
        force_limit_n=phys.max_grasp_force_n,
        transient_force_limit_n=phys.transient_grasp_force_n,
        rom_tolerance_rad=scene.execution.rom_tolerance_rad,
        peak_arm_speed_rad_s=rec.speed,
        goal_error_m=goal_error,
        ee_move_distance_m=float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
        if len(points) > 1
        else 0.0,
        joint_limit_violation_fraction=rec.outside / len(states) if len(states) else 0.0,
        projection_calls=sum(p.projection_calls for p in plans),
        checker_acceptance_rate=accepted / judged if judged else None,
        slip_simulated_m=sim.slip_m,
        slip_estimated_m=task.slip_est,
        goal_moved_m=task.goal_moved_m,
        events=tuple(sorted(task.events, key=lambda e: e.time_s)),
    )


def _failed_plan(reason: str, seconds: float) -> PlanResult:
    nan = math.nan
    e = np.empty((0, 10))
    return PlanResult(False, reason, e, seconds, 0, 0, (), nan, nan, "", "", "", "", 0)


def _moved_goal_words(p: PlanResult) -> str:
    """Where a plan's goal was moved to, and why, in words."""
    why = (
        "the given one lies inside the execution's margins"
        if p.stats.get("goal_moved_into_margins")
        else "the given one cannot be held with the grasp where it is"
    )
    return (
        f"a goal {p.stats['goal_moved_m'] * 1e3:.1f} mm from the given one ({why}; within half"
        " the goal tolerance)"
    )
