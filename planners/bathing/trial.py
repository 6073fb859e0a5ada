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

import time
from typing import Any

import numpy as np

from planners.bathing.next_pose import choose_next_pose
from planners.bathing.trial_options import BathingOptions
from planners.bathing.trial_result import BathingResult, BathingRound
from planners.bathing.wiping import plan_wiping
from planners.bathing.wiping_execution import WipingControl, execute_wiping
from planners.execution import ExecutionContext, ExecutionResult, execute
from planners.goals import sample_goal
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


def random_start(task: BathingTask, rng: np.random.Generator) -> np.ndarray:
    """A valid holder-and-arm state (10) drawn for ``task`` (`planners.goals.sample_goal` on the
    holder's scene with the wiper at rest): a trial's random initial arm pose."""
    system = CoupledSystem(task.scene)
    holder = CoupledSystem(scene_with_wiper(system.scene, WiperModel(system.scene, task)))
    return sample_goal(holder, rng)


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
