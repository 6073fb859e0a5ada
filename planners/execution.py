"""Execute a plan in the physics model: monitor, repair, replan, until the arm is at its goal.

`execute` plans (any registered planner), times the path (`planners.timing`), and runs it in
MuJoCo (`toolkit.physics`) under a named disturbance. At every monitor tick (the scene's
``execution.monitor_rate_hz``) it reads the simulated state and checks it with our own test:
contact residual, range of motion, limits, collisions, the smallest clearance, and the grasp's
interaction force (the weld's constraint force). When the state drifts past the scene's
thresholds (grasp residual, or a robot joint that far from the timed plan) it repairs the start
(a ``repairer``'s gradient step first, e.g. ``learn.LearnedChecker``, then the analytic
projector) and replans from there to the goal, the robot holding its position meanwhile for the
scene's ``execution.replan_hold_s`` of simulated time (fixed, so that the same seed gives the
same record on any machine; planning here takes well under that). When a trajectory ends away
from the goal it replans as well. A replanning budget and a task time limit end it.

The arm's shoulder has a gimbal singularity at 90 degrees of abduction, where flexion and
external rotation turn about the same axis: there the arm's coordinates can drift along that axis
without the grasp noticing, so drift is judged on the robot's joints and the grasp, not on the
arm's coordinates (which are checked for their range of motion at every tick).

Plans keep the scene's wider ``execution.planning_collision_margin_m`` from collisions (the
robot tracks its plan within millimetres, not exactly); where a start is inside that margin, they
fall back to the scene's own margin. If the first plan fails, planning is tried again with the
next seeds (nothing has moved yet), on the same replanning budget.

The grasp residual is the simulated one: the pose of ``grasp_human`` in ``grasp_robot``, as
MuJoCo has the two bodies (the physical gap, not the planning model's reading of the state).

Task success: the grasp point within ``goal_tolerance_m`` of the goal's and the grasp frame's
orientation within ``goal_tolerance_rad`` of the goal's (with the elbow bent, the forearm's pose
fixes the whole arm), every executed state valid within the tolerances (no arm joint more than
``rom_tolerance_rad`` past its range, no collision, grasp residual within the contact tolerance),
and the peak grasp force below ``physics.max_grasp_force_n``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from planners.checker_mode import StateChecker
from planners.plan import plan
from planners.registry import PlannerOptions
from planners.result import PlanResult
from planners.timing import Trajectory, time_parameterize
from toolkit import JOINT_NAMES, ArgumentError, CoupledSystem, ProjectionError, StateError
from toolkit.execution_spec import require

SETTLE_S = 0.3  # after a trajectory ends, before the goal is judged [s]
CLEARANCE_PERIOD_S = 0.5  # all pairs' exact distances this often; near pairs at every tick [s]
NEAR_M = 0.05  # a pair this close at the last full pass is measured at every tick [m]


class Repairer(Protocol):
    """Pushes drifted states toward the manifold before the analytic projection."""

    def repair(self, x: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Push:
    """A drift injected on purpose (tests, demonstrations): from ``time_s`` for ``duration_s``
    [s], the generalised force ``torque_nm`` (10,) [N m] acts at the joints (someone bumps the
    robot, or the person jerks the arm)."""

    time_s: float
    duration_s: float
    torque_nm: tuple[float, ...]


@dataclass(frozen=True)
class ExecutionResult:
    """One executed task.

    Attributes:
        success: True when the task met every condition of the module docstring.
        reason: ``""`` on success, else the first reason it failed.
        scene, seed, planner, disturbance: What ran.
        executed_states: Simulated states at the monitor's rate (n, 10) [rad].
        executed_times_s: Their simulated times (n,) [s].
        replans: Plans made after the first (retries of the first included); repairs: drift
            repairs (each followed by a replan).
        initial_plan_success: Whether the first plan succeeded.
        initial_planning_time_s, total_planning_time_s: Wall time of the first / all plans [s].
        executed_time_s: Simulated time of the task [s]; wall_time_s: its wall time [s].
        max_contact_pos_error_m, max_contact_rot_error_rad: Largest grasp residual executed.
        min_clearance_m: Smallest signed distance over the checked pairs [m].
        max_rom_overshoot_rad: Largest excess of an arm joint past its range [rad].
        peak_grasp_force_n: Largest interaction force at the grasp [N].
        peak_arm_speed_rad_s: Largest arm joint speed [rad/s].
        goal_error_m: Grasp point to the goal's, at the end [m].
        ee_move_distance_m: Path length of the grasp point [m].
        joint_limit_violation_fraction: Share of executed states outside a limit or range.
        projection_calls: Projector calls over all plans.
        checker_acceptance_rate: Share of states the learned checker accepted, or None.
        events: What happened when: ``(time_s, text)``.
    """

    success: bool
    reason: str
    scene: str
    seed: int
    planner: str
    disturbance: str
    executed_states: np.ndarray
    executed_times_s: np.ndarray
    replans: int
    repairs: int
    initial_plan_success: bool
    initial_planning_time_s: float
    total_planning_time_s: float
    executed_time_s: float
    wall_time_s: float
    max_contact_pos_error_m: float
    max_contact_rot_error_rad: float
    min_clearance_m: float
    max_rom_overshoot_rad: float
    peak_grasp_force_n: float
    peak_arm_speed_rad_s: float
    goal_error_m: float
    ee_move_distance_m: float
    joint_limit_violation_fraction: float
    projection_calls: int
    checker_acceptance_rate: float | None
    events: tuple[tuple[float, str], ...] = field(default_factory=tuple)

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
                v = v.tolist()
            elif isinstance(v, float) and not math.isfinite(v):
                v = None
            elif k == "events":
                v = [[t, text] for t, text in v]
            out[k] = v
        out["real_time_factor"] = self.real_time_factor
        return out


class _Record:
    """Running extremes of the monitored quantities."""

    def __init__(self, system: CoupledSystem) -> None:
        self.system = system
        self.states: list[np.ndarray] = []
        self.times: list[float] = []
        self.pos = self.rot = self.rom = self.force = self.speed = 0.0
        self.clearance = math.inf
        self.outside = 0
        self.violation = ""
        self.events: list[tuple[float, str]] = []
        self._next_full = -math.inf
        self._near = np.empty(0, dtype=int)

    def tick(self, t: float, x: np.ndarray, residual: tuple[float, float]) -> tuple[float, float]:
        """Check ``x`` at time ``t`` with the simulated grasp ``residual`` (m, rad); returns it."""
        m, tol = self.system.model, self.system.scene.tolerances
        self.states.append(x)
        self.times.append(t)
        pos, rot = residual
        self.pos, self.rot = max(self.pos, pos), max(self.rot, rot)
        over = np.maximum(m.x_lower - x, x - m.x_upper)
        self.rom = max(self.rom, float(over[6:].max()))
        over[6:] -= self.system.scene.execution.rom_tolerance_rad
        if over.max() > 0:
            self.outside += 1
            self._violate(t, f"{JOINT_NAMES[int(np.argmax(over))]} outside its range")
        pair = m.first_collision(x)  # exact, every tick
        if pair is not None:
            self._violate(t, f"collision {pair}")
        # The smallest clearance: exact mesh distances cost ~30 ms for all pairs, so all of them
        # every `CLEARANCE_PERIOD_S` and, in between, the pairs that were near at the last pass.
        if t >= self._next_full:
            d = m.distances(x)
            self._near = np.flatnonzero(d < NEAR_M)
            self._next_full = t + CLEARANCE_PERIOD_S
        else:
            d = m.distances(x, self._near) if self._near.size else np.array([math.inf])
        self.clearance = min(self.clearance, float(d.min()))
        if pos > tol.contact_pos_m or rot > tol.contact_rot_rad:
            self._violate(t, f"grasp residual {pos:.2e} m, {rot:.2e} rad")
        return pos, rot

    def _violate(self, t: float, text: str) -> None:
        if not self.violation:
            self.violation = f"t = {t:.2f} s: {text}"
            self.events.append((t, text))


def execute(
    system: CoupledSystem,
    start: object,
    goal: object,
    *,
    planner: str = "crrtc",
    seed: int = 0,
    disturbance: str | None = None,
    disturbance_scale: float = 1.0,
    projector: str = "analytic",
    time_limit_s: float | None = None,
    options: PlannerOptions | None = None,
    checker: StateChecker | None = None,
    repairer: Repairer | None = None,
    push: Push | None = None,
) -> ExecutionResult:
    """Plan, time, execute under ``disturbance``, repair and replan until at the goal.

    Args:
        system: The scene's coupled system; its scene needs the ``[timing]``, ``[physics]``,
            ``[disturbances]`` and ``[execution]`` tables.
        start, goal: States (10,) [rad] as `planners.plan` takes them (arm goal mode).
        planner, projector, time_limit_s, options, checker: Passed to every `plan` call (the
            time limit per plan).
        seed: Seeds the first plan (replan k uses ``seed + k``) and the disturbance.
        disturbance: One of `toolkit.physics.DISTURBANCES` (default: the scene-independent
            `toolkit.physics.DEFAULT_DISTURBANCE`); ``disturbance_scale`` multiplies its
            magnitudes.
        repairer: Tried before the analytic projector on a drifted state (default: the
            checker's ``repair`` if it has one).
        push: A drift injected on purpose.

    Raises:
        SceneError: a table the execution needs is missing.
        UnknownNameError, ArgumentError: unknown disturbance or planner, negative scale, bad
            arguments of `plan`.
        StateError, ProjectionError: an invalid start or goal.
    """
    from toolkit.physics import DEFAULT_DISTURBANCE, Disturbance, Simulation

    scene = system.scene
    require(scene, "timing", "physics", "disturbances", "execution")
    name = DEFAULT_DISTURBANCE if disturbance is None else disturbance
    dist = Disturbance(
        name, scene.disturbances, disturbance_scale, np.random.default_rng([seed, 1])
    )
    if push is not None and len(push.torque_nm) != len(JOINT_NAMES):
        raise ArgumentError("push", f"torque_nm needs {len(JOINT_NAMES)} values")
    if repairer is None and hasattr(checker, "repair"):
        repairer = checker
    wall0 = time.perf_counter()

    planning = _planning_system(system)

    def make_plan(x: np.ndarray | object, k: int) -> PlanResult:
        t = time.perf_counter()
        for i, sys_ in enumerate((planning, system)):
            try:
                return plan(
                    sys_,
                    x,
                    goal,
                    planner=planner,
                    projector=projector,
                    time_limit_s=time_limit_s,
                    seed=seed + k,
                    options=options,
                    checker=checker,
                )
            except (StateError, ProjectionError) as exc:
                if i == 0 and sys_ is not system:
                    continue  # inside the wider margin: plan with the scene's own
                if k == 0:
                    raise  # the caller's own start or goal is invalid
                reason = f"cannot plan from here: {exc}"
                return _failed_plan(system, reason, time.perf_counter() - t)
        raise AssertionError("unreachable")  # pragma: no cover

    first = make_plan(start, 0)
    plans = [first]
    while not plans[-1].success and len(plans) <= scene.execution.max_replans:
        plans.append(make_plan(start, len(plans)))  # nothing has moved yet: another seed
    rec = _Record(system)
    sim = Simulation(_physics(system), dist)
    goal_x = system.model.check_state(goal, "goal")
    goal_point = system.model.transform_grasp_human_to_world(goal_x).translation
    reason = ""
    repairs = 0
    try:
        if not plans[-1].success:
            reason = f"no plan in {len(plans)} attempts: {plans[-1].reason}"
        else:
            reason, repairs = _run(
                system, sim, rec, plans[-1], make_plan, plans, repairer, push, goal_x
            )
    finally:
        sim.close()
    states = np.array(rec.states) if rec.states else np.empty((0, 10))
    points = np.array([system.model.transform_grasp_human_to_world(x).translation for x in states])
    goal_error = float(np.linalg.norm(points[-1] - goal_point)) if len(points) else math.nan
    if not reason and rec.violation:
        reason = f"an executed state was invalid at {rec.violation}"
    if not reason and rec.force > scene.physics.max_grasp_force_n:
        reason = f"peak grasp force {rec.force:.0f} N above {scene.physics.max_grasp_force_n:.0f} N"
    accepted = sum(p.stats.get("checker_accepted", 0) for p in plans)
    judged = accepted + sum(p.stats.get("checker_rejected", 0) for p in plans)
    return ExecutionResult(
        success=not reason,
        reason=reason,
        scene=scene.name,
        seed=seed,
        planner=planner,
        disturbance=name,
        executed_states=states,
        executed_times_s=np.array(rec.times),
        replans=len(plans) - 1,
        repairs=repairs,
        initial_plan_success=first.success,
        initial_planning_time_s=first.planning_time_s,
        total_planning_time_s=sum(p.planning_time_s for p in plans),
        executed_time_s=sim.time_s,
        wall_time_s=time.perf_counter() - wall0,
        max_contact_pos_error_m=rec.pos,
        max_contact_rot_error_rad=rec.rot,
        min_clearance_m=rec.clearance,
        max_rom_overshoot_rad=max(rec.rom, 0.0),
        peak_grasp_force_n=rec.force,
        peak_arm_speed_rad_s=rec.speed,
        goal_error_m=goal_error,
        ee_move_distance_m=float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
        if len(points) > 1
        else 0.0,
        joint_limit_violation_fraction=rec.outside / len(states) if len(states) else 0.0,
        projection_calls=sum(p.projection_calls for p in plans),
        checker_acceptance_rate=accepted / judged if judged else None,
        events=tuple(rec.events),
    )


def _failed_plan(system: CoupledSystem, reason: str, seconds: float) -> PlanResult:
    nan = math.nan
    e = np.empty((0, 10))
    return PlanResult(False, reason, e, seconds, 0, 0, (), nan, nan, "", "", "", "", 0)


def _planning_system(system: CoupledSystem) -> CoupledSystem:
    """The scene with the execution's wider collision margin, for planning (built once)."""
    cached = getattr(system, "_planning_system", None)
    if cached is None:
        tol = system.scene.tolerances
        margin = max(tol.collision_margin_m, system.scene.execution.planning_collision_margin_m)
        if margin == tol.collision_margin_m:
            cached = system
        else:
            wider = dataclasses.replace(tol, collision_margin_m=margin)
            cached = CoupledSystem(dataclasses.replace(system.scene, tolerances=wider))
        system._planning_system = cached
    return cached


def _physics(system: CoupledSystem):
    """The scene's compiled MuJoCo model, built once per system."""
    from toolkit.physics import build_physics_model

    cached = getattr(system, "_physics_model", None)
    if cached is None:
        cached = build_physics_model(system.scene, system.model.tree)
        system._physics_model = cached
    return cached


def _run(system, sim, rec, first, make_plan, plans, repairer, push, goal_x):
    """The monitor loop; returns (failure reason or "", repairs)."""
    spec = system.scene.execution
    steps_per_tick = max(1, round(1.0 / (spec.monitor_rate_hz * sim.timestep_s)))
    traj: Trajectory = time_parameterize(system, first.path)
    sim.reset(traj.positions[0])
    rec.tick(0.0, sim.state(), sim.grasp_residual())
    t0 = 0.0
    repairs = 0
    if push is not None:
        sim.push = (push.time_s, push.time_s + push.duration_s, np.asarray(push.torque_nm))
        rec.events.append((push.time_s, "push injected"))
    while True:
        drifted = ""
        while not drifted:
            for _ in range(steps_per_tick):
                q, qd = traj.sample(sim.time_s - t0)
                sim.step(q[:6], qd[:6])
                rec.force = max(rec.force, sim.grasp_force_n())
            q_plan, _ = traj.sample(sim.time_s - t0)
            x = sim.state(q_plan)  # the shoulder's angles nearest the plan's
            rec.speed = max(rec.speed, float(np.abs(sim.velocity()[6:]).max()))
            pos, rot = rec.tick(sim.time_s, x, sim.grasp_residual())
            dev = float(np.abs(x[:6] - q_plan[:6]).max())
            if pos > spec.drift_contact_pos_m or rot > spec.drift_contact_rot_rad:
                drifted = f"grasp drift {pos * 1e3:.2f} mm, {rot:.3f} rad"
            elif dev > spec.drift_joint_rad:
                drifted = f"robot {dev:.3f} rad off the plan"
            elif sim.time_s - t0 >= traj.duration_s + SETTLE_S:
                drifted = "end"
            if sim.time_s >= spec.task_time_limit_s:
                return f"task time limit {spec.task_time_limit_s:g} s reached", repairs
        if drifted == "end":
            if _at_goal(system, x, goal_x):
                return "", repairs
            drifted = "trajectory ended away from the goal"
        rec.events.append((sim.time_s, drifted))
        while True:
            if len(plans) - 1 >= spec.max_replans:
                return f"replanning budget ({spec.max_replans}) used up; last: {drifted}", repairs
            if sim.time_s >= spec.task_time_limit_s:
                return f"task time limit {spec.task_time_limit_s:g} s reached", repairs
            x = sim.state()
            p = make_plan(_repair(system, x, repairer), len(plans))
            repairs += drifted != "trajectory ended away from the goal"
            plans.append(p)
            _hold(sim, rec, x[:6], spec.replan_hold_s, steps_per_tick)
            if p.success:
                break
            rec.events.append((sim.time_s, f"replan failed: {p.reason}"))
        # from where the robot is (it held x) onto the new path: a short, timed correction
        traj = time_parameterize(system, np.vstack([x, p.path]))
        t0 = sim.time_s


def _repair(system: CoupledSystem, x: np.ndarray, repairer: Repairer | None) -> np.ndarray:
    """The drifted state moved onto the manifold: the learned repair, then the analytic
    projection; if that is not valid or moves the robot more than twice the drift threshold,
    the analytic projection alone; else as it is."""
    y = np.clip(x, system.model.x_lower, system.model.x_upper)
    seeds = [y] if repairer is None else [np.asarray(repairer.repair(y), float).reshape(-1), y]
    project = system.projector("analytic").project
    near = 2.0 * system.scene.execution.drift_joint_rad  # a repair must not throw the robot
    for seed in seeds:
        r = project(seed)
        if r.success and np.abs(r.x[:6] - y[:6]).max() <= near and system.validity.is_valid(r.x):
            return r.x
    return y


def _hold(sim, rec: _Record, q_robot: np.ndarray, seconds: float, steps_per_tick: int) -> None:
    """The robot holds ``q_robot`` for ``seconds`` of simulated time while it replans."""
    ticks = max(1, math.ceil(seconds / (steps_per_tick * sim.timestep_s)))
    zero = np.zeros(6)
    for _ in range(ticks):
        for _ in range(steps_per_tick):
            sim.step(q_robot, zero)
            rec.force = max(rec.force, sim.grasp_force_n())
        rec.tick(sim.time_s, sim.state(), sim.grasp_residual())


def _at_goal(system: CoupledSystem, x: np.ndarray, goal_x: np.ndarray) -> bool:
    spec = system.scene.execution
    a = system.model.transform_grasp_human_to_world(x)
    b = system.model.transform_grasp_human_to_world(goal_x)
    d = np.linalg.norm(a.translation - b.translation)
    angle = np.linalg.norm(pin.log3(a.rotation.T @ b.rotation))
    return bool(d <= spec.goal_tolerance_m and angle <= spec.goal_tolerance_rad)
