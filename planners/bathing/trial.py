"""A whole bed-bathing trial in one simulation: rounds of wiping, the holder repositioning the arm
between them, until the coverage goal or the last round.

`bathe` builds the task's three views of the scene: the holder's own system (what is valid
while the wiper moves, the wiper's collisions its own), the holder's system with the wiper at
its rest among the obstacles (`toolkit.bathing.scene_with_wiper`: what the repositioning plans
keep clear of), and the MuJoCo model with both robots (`toolkit.bathing.bathing_physics`). One
`toolkit.physics.Simulation` carries the trial from its start to its end, under the named
disturbance. Round ``k``:

1. the holder-and-arm state is read from the simulation (brought onto its range of motion and
   joint limits where the reading lies within the execution's tolerance past them; farther, the
   trial ends);
2. the wiper's reach over the targets still to wipe there (`toolkit.bathing.reach_targets`)
   and its strokes (`planners.bathing.plan_wiping`);
3. the strokes executed with the pad's force regulated while the holder holds
   (`planners.bathing.execute_wiping`); the targets wiped with the force in the band are done;
4. unless the coverage goal is met or this was the last round: the next arm pose
   (`planners.bathing.choose_next_pose`), and the holder's move there planned and executed by
   the safe executor in the same simulation (`planners.execution.execute` with
   ``simulation``); if it fails, the next-ranked pose that exposes anything, up to
   ``BathingOptions.tries`` of them, from wherever the failed attempt left the arm.

Every round keeps its plan, its execution record and its times; the result carries the
coverage per region over simulated time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.bathing.next_pose import METHODS, NextPose, NextPoseOptions, choose_next_pose
from planners.bathing.wiping import WipingPlan, plan_wiping
from planners.bathing.wiping_execution import WipingControl, WipingExecution, execute_wiping
from planners.execution import ExecutionContext, ExecutionResult, execute
from planners.registry import planner_spec
from toolkit import CoupledSystem, StateError, ToolkitError
from toolkit.bathing import (
    REGIONS,
    BathingTask,
    WiperModel,
    bathing_physics,
    reach_targets,
    scene_with_wiper,
    skin_targets,
)
from toolkit.errors import ArgumentError
from toolkit.physics import DEFAULT_DISTURBANCE, Disturbance, Simulation

# a repositioning that failed in one of these ways ends the trial (the others, no plan or no
# way to the goal, leave the arm where it was held and the next-ranked pose is tried)
UNSAFE = (
    "an executed state was invalid",
    "grasp force",
    "transient grasp force",
    "the simulation became unstable",
)
SETTLE_S = 0.5  # the holder holds this long after the start, before the first round [s]


@dataclass(frozen=True)
class BathingOptions:
    """How a trial runs.

    Attributes:
        coverage: Stop once this share of the targets is wiped.
        rounds: Rounds of wiping at most (repositionings: one fewer).
        next_pose: ``optimised`` or ``random`` (`planners.bathing.choose_next_pose`).
        next_pose_options: Its candidates, weights and steps.
        tries: Ranked poses the holder tries to reach per repositioning, best first.
        planner: The holder's planner (a `planners.plan` name).
        plan_time_limit_s: Each of its plans' time limit [s] (None: the planner's default).
        disturbance: A `toolkit.physics.DISTURBANCES` name (or several joined by ``+``) acting
            through the whole trial; None: the default.
        control: The wiper's timing and force loop (None: the defaults of `WipingControl` at
            the task's speeds, ``[wiper] joint_speed_rad_s`` and ``pad_speed_m_s``).
        hold_s: The holder's hold per recovery in simulated time [s] (None: as long as the
            recovery took; `planners.execution.execute`).
    """

    coverage: float = 0.95
    rounds: int = 10
    next_pose: str = "optimised"
    next_pose_options: NextPoseOptions = field(default_factory=NextPoseOptions)
    tries: int = 3
    planner: str = "crrtc"
    plan_time_limit_s: float | None = None
    disturbance: str | None = None
    control: WipingControl | None = None
    hold_s: float | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.coverage, int | float) and 0.0 < self.coverage <= 1.0):
            raise ArgumentError("coverage", f"must be a share in (0, 1], got {self.coverage!r}")
        if not (isinstance(self.rounds, int) and self.rounds >= 1):
            raise ArgumentError("rounds", f"must be an integer >= 1, got {self.rounds!r}")
        if self.next_pose not in METHODS:
            raise ArgumentError("next_pose", f"one of {', '.join(METHODS)}, got {self.next_pose!r}")
        if not (isinstance(self.tries, int) and self.tries >= 1):
            raise ArgumentError("tries", f"must be an integer >= 1, got {self.tries!r}")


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


def _read(sim, m, ref: np.ndarray, tolerance_rad: float) -> tuple[np.ndarray, str]:
    """The simulated holder-and-arm state, a reading within ``tolerance_rad`` past a limit
    brought onto it; farther past one, the state as read and why it cannot be planned from."""
    x = sim.state(ref, m.x_lower, m.x_upper)
    past = float(np.max(np.maximum(m.x_lower - x, x - m.x_upper)))
    if past > tolerance_rad:
        return x, f"the state read is {past:.3f} rad past a joint's range"
    return np.clip(x, m.x_lower, m.x_upper), ""


def _coverage(targets, remaining: np.ndarray) -> tuple[float, dict[str, float]]:
    done = ~remaining
    regions = np.array(targets.regions)
    by = {g: float(done[regions == g].mean()) for g in REGIONS if (regions == g).any()}
    return float(done.mean()), by


def bathe(
    task: BathingTask,
    start: object | None = None,
    options: BathingOptions | None = None,
    seed: int = 0,
    progress: Any = None,
) -> BathingResult:
    """Run a bathing trial of ``task`` from ``start`` (10; default the scene's rest); see the
    module. ``progress`` (if given) is called with a line of text after each step.

    Raises:
        StateError: ``start`` is not a valid state of the holder's scene with the wiper at rest.
        UnknownNameError, ArgumentError: an unknown disturbance or planner, bad options.
        SceneError: the scene lacks a table the execution needs.
    """
    options = options or BathingOptions()
    planner_spec(options.planner)  # an unknown planner is refused before the trial
    wall0 = time.perf_counter()
    say = progress or (lambda text: None)
    system = CoupledSystem(task.scene)
    scene = system.scene
    scene.require("timing", "physics", "disturbances", "execution")
    wiper = WiperModel(scene, task)
    holder = CoupledSystem(scene_with_wiper(scene, wiper))
    x0 = holder.rest_state() if start is None else holder.model.check_state(start, "start")
    verdict = holder.validity.is_valid(x0)
    if not verdict:
        raise StateError(f"invalid ({verdict.reason}: {verdict.detail})", "start")
    physics = bathing_physics(scene, system.model.tree, task, wiper)
    ctx = ExecutionContext.of(holder, physics)
    name = options.disturbance or DEFAULT_DISTURBANCE
    dist = Disturbance(name, scene.disturbances, 1.0, np.random.default_rng([seed, 1]))
    sim = Simulation(physics, dist)
    sim.reset(x0)
    for _ in range(round(SETTLE_S / sim.timestep_s)):
        sim.step(x0[:6], np.zeros(6))
    rng = np.random.default_rng(seed)
    targets = skin_targets(scene, task.targets)
    remaining = np.ones(len(targets), dtype=bool)
    m = system.model
    rounds: list[BathingRound] = []
    planning_s = 0.0
    reason = ""
    x_read = x0
    band = (float(task.force.band_n[0]), float(task.force.band_n[1]))
    control = options.control or WipingControl(
        pad_speed_m_s=task.wiper.pad_speed_m_s, joint_speed_rad_s=task.wiper.joint_speed_rad_s
    )
    repositionings = 0
    for k in range(options.rounds):
        x_read, past = _read(sim, m, x_read, scene.execution.rom_tolerance_rad)
        if past:
            reason = f"round {k}: {past}"
            break
        t0 = time.perf_counter()
        reach = reach_targets(wiper, m, x_read, targets, only=remaining)
        plan = plan_wiping(
            wiper, m, x_read, targets, reach, remaining, task.targets.wiped_within_m, rng
        )
        plan_s = time.perf_counter() - t0
        planning_s += plan_s
        wiping = execute_wiping(
            sim, system, wiper, plan, targets, band, task.targets.wiped_within_m, control
        )
        new = int((wiping.wiped & remaining).sum())
        remaining &= ~wiping.wiped
        coverage, by_region = _coverage(targets, remaining)
        say(
            f"round {k}: {reach.count} reachable, {len(plan.strokes)} strokes, {new} wiped, "
            f"coverage {coverage:.2f} (t = {sim.time_s:.1f} s)"
        )
        this = BathingRound(k, x_read, reach.count, plan, wiping, new, coverage, by_region, plan_s)
        why = wiping.reason or wiping.violation or wiping.wiper_collision
        if why:
            rounds.append(this)
            reason = f"round {k}'s wiping: {why}"
            break
        if coverage >= options.coverage or k + 1 == options.rounds:
            rounds.append(this)
            break
        t0 = time.perf_counter()
        try:
            nxt = choose_next_pose(
                holder, wiper, targets, x_read, remaining, rng, options.next_pose,
                options.next_pose_options,
            )  # fmt: skip
        except ToolkitError as exc:  # no valid pose to draw from here
            rounds.append(this)
            reason = f"round {k}: no next pose: {exc}"
            break
        choice_s = time.perf_counter() - t0
        planning_s += choice_s
        moves: list[ExecutionResult] = []
        refused = ""
        for i, cand in enumerate(nxt.ranked[: options.tries]):
            if cand.exposed == 0:
                break
            here, past = _read(sim, m, x_read, scene.execution.rom_tolerance_rad)
            if past:
                refused = past
                break
            plan_seed = int(np.random.SeedSequence([seed, k, i]).generate_state(1)[0])
            try:
                res = execute(
                    ctx, here, cand.state, planner=options.planner, seed=plan_seed,
                    time_limit_s=options.plan_time_limit_s, project_start=True,
                    hold_s=options.hold_s, simulation=sim,
                )  # fmt: skip
            except ToolkitError as exc:
                refused = f"cannot start: {exc}"
                say(f"  reposition {i}: {refused}")
                continue
            moves.append(res)
            planning_s += res.total_planning_time_s
            say(f"  reposition {i}: {'reached' if res.success else res.reason}")
            if res.success or res.reason.startswith(UNSAFE):
                break
        moved = bool(moves) and moves[-1].success
        repositionings += moved
        rounds.append(
            BathingRound(
                k,
                x_read,
                reach.count,
                plan,
                wiping,
                new,
                coverage,
                by_region,
                plan_s,
                nxt,
                choice_s,
                tuple(moves),
                moved,
            )
        )
        if moves and moves[-1].reason.startswith(UNSAFE):
            reason = f"round {k}'s repositioning: {moves[-1].reason}"
            break
        if not moved:
            reason = (
                f"round {k}: no chosen pose exposes anything left"
                if not nxt.ranked or nxt.best.exposed == 0
                else f"round {k}: the holder reached none of {len(moves)} chosen poses"
            )
            last = moves[-1].reason if moves else refused
            if last:
                reason += f" (last: {last})"
            break
    coverage, by_region = _coverage(targets, remaining)
    wiped_at = np.full(len(targets), np.nan)
    for r in rounds:
        first = np.isnan(wiped_at) & ~np.isnan(r.wiping.wiped_at_s)
        wiped_at[first] = r.wiping.wiped_at_s[first]
    peak_grasp = max(
        [r.wiping.peak_grasp_force_n for r in rounds]
        + [e.peak_grasp_force_n for r in rounds for e in r.repositioning],
        default=0.0,
    )
    if not reason and coverage < options.coverage:
        reason = f"coverage {coverage:.2f} < {options.coverage:.2f} after {len(rounds)} rounds"
    return BathingResult(
        task=task.name,
        scene=scene.name,
        options=options,
        seed=seed,
        start=x0,
        success=not reason,
        reason=reason,
        coverage=coverage,
        coverage_by_region=by_region,
        targets=len(targets),
        wiped_at_s=wiped_at,
        rounds=tuple(rounds),
        repositionings=repositionings,
        simulated_s=sim.time_s,
        wall_s=time.perf_counter() - wall0,
        planning_s=planning_s,
        peak_pad_force_n=max((r.wiping.peak_pad_force_n for r in rounds), default=0.0),
        peak_grasp_force_n=peak_grasp,
        contact_s=sum(r.wiping.contact_s for r in rounds),
        in_band_s=sum(r.wiping.in_band_s for r in rounds),
        band_n=band,
        grasp_force_limit_n=scene.physics.max_grasp_force_n,
    )
