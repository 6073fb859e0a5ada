"""`plan`: one entry point for every planner, returning a certified `PlanResult`."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from planners.crrtc import CRRTConnect, CRRTConnectOptions, SearchResult, StateChecker
from planners.mppi import MPPIOptions
from planners.result import PlanResult, certify_path, densify_path
from toolkit import CoupledSystem, ProjectionError, StateError, UnknownNameError
from toolkit.robot_ik import branch_flags
from toolkit.validity import MemoizedValidity

OWN_PLANNERS: tuple[str, ...] = ("crrtc", "mppi")
OWN_SPACES: tuple[str, ...] = ("chart", "joint")
GOAL_MODES: tuple[str, ...] = ("arm", "state")


def planner_names() -> tuple[str, ...]:
    """Every planner `plan` accepts: ours, then the bound OMPL geometric planners."""
    from planners.ompl_adapter import OMPL_PLANNERS

    return OWN_PLANNERS + OMPL_PLANNERS


def prepare_state(system: CoupledSystem, x: object, name: str, projector_name: str) -> np.ndarray:
    """Check a start or goal at the boundary; project it if it is off the manifold.

    Raises:
        StateError: wrong shape, NaN, outside the limits, or invalid after projection.
        ProjectionError: off the manifold and the projector cannot bring it back.
    """
    arr = system.model.check_state(x, name)
    v = system.validity.is_valid(arr)
    if v.reason == "contact_residual":
        r = system.projector(projector_name).project(arr)
        if not r.success:
            raise ProjectionError(
                f"{name} is off the contact manifold ({v.detail}) and the {projector_name} "
                f"projector cannot bring it back ({r.reason})",
                r.reason,
            )
        arr = r.x
        v = system.validity.is_valid(arr)
    if not v.valid:
        raise StateError(f"invalid: {v.reason} ({v.detail})", name)
    return arr


def goal_alternatives(
    system: CoupledSystem, start: np.ndarray, goal: np.ndarray, goal_mode: str = "arm"
) -> list[np.ndarray]:
    """Goal states the search may end at, on the start's inverse-kinematics branch.

    A continuous path keeps the robot's configuration flags (shoulder, elbow, wrist) unless it
    passes a singularity, so only goals with the start's flags are reachable. ``state`` mode: the
    goal itself, if it has them. ``arm`` mode: the goal's arm pose held on the start's branch, at
    the robot angles nearest the goal's and nearest the start's (whole turns apart). Invalid
    states are dropped; the list may be empty.
    """
    same = bool(np.all(branch_flags(goal[:6]) == branch_flags(start[:6])))
    if goal_mode == "state":
        return [goal] if same else []
    out = [goal] if same else []
    T = system.model.transform_grasp_human_to_world(goal).homogeneous
    for ref in (goal[:6], start[:6]):
        q_R = system.ik.same_branch(T, start[:6])
        if q_R is None:
            continue
        q_R = system.ik.unwrap_to_seed(q_R[None], ref)[0]
        if np.any(q_R < system.ik.lower) or np.any(q_R > system.ik.upper):
            continue
        x = np.concatenate([q_R, goal[6:]])
        if any(np.abs(x - y).max() < 1e-6 for y in out):
            continue
        if system.validity.is_valid(x):
            out.append(x)
    return out


def plan(
    system: CoupledSystem,
    start: object,
    goal: object,
    *,
    planner: str = "crrtc",
    space: str | None = None,
    projector: str = "analytic",
    time_limit_s: float = 10.0,
    seed: int = 0,
    goal_mode: str = "arm",
    options: CRRTConnectOptions | MPPIOptions | None = None,
    checker: StateChecker | None = None,
) -> PlanResult:
    """Plan from ``start`` to ``goal`` and certify every waypoint of the returned path.

    Args:
        system: The scene's coupled system.
        start, goal: States (10,) [rad]; off-manifold ones are projected first.
        planner: ``crrtc`` (ours) or an OMPL geometric planner name (``RRTConnect``, ...).
        space: For ``crrtc``: ``chart`` (default) or ``joint`` steering; for OMPL planners:
            ``atlas`` (default), ``projected`` or ``tangent_bundle``.
        projector: ``analytic``, ``dls`` or ``handshake``: used for start/goal, the ``joint``
            steering, the paper's sampler, and OMPL's ``project``.
        time_limit_s: Search time limit [s].
        seed: Seed of the planner's random generator (same seed, same result).
        goal_mode: ``arm`` (default): reach the goal's arm configuration ``q_H``, the robot on
            any valid branch (the goal's own first); ``state``: reach the goal state exactly.
        options: Further `CRRTConnectOptions` for ``crrtc`` (``checker_mode`` among them).
        checker: A learned validity model for the checker modes (``learn.LearnedChecker``).
    """
    if planner not in OWN_PLANNERS and planner not in planner_names():
        raise UnknownNameError("planner", planner, planner_names())
    if not time_limit_s > 0:
        raise ValueError(f"time limit must be positive, got {time_limit_s}")
    system.projector(projector)  # unknown names fail here, before any work
    x0 = prepare_state(system, start, "start", projector)
    x1 = prepare_state(system, goal, "goal", projector)
    if goal_mode not in GOAL_MODES:
        raise UnknownNameError("goal mode", goal_mode, GOAL_MODES)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    goals = goal_alternatives(system, x0, x1, goal_mode)
    memo = MemoizedValidity(system.validity)
    if not goals:
        reason = (
            "the goal is on another inverse-kinematics branch than the start: reaching it "
            "needs a path through a robot singularity"
        )
        if goal_mode == "arm":
            reason = (
                "the robot cannot hold the goal's arm pose on the start's inverse-kinematics "
                "branch without collision or leaving its limits"
            )
        search = SearchResult(False, np.empty((0, 10)), reason, (), 0, 0, 0)
        return finish(system, search, time.perf_counter(), planner, space or "", projector, seed)
    if planner == "crrtc":
        space = space or "chart"
        if space not in OWN_SPACES:
            raise UnknownNameError("space for crrtc", space, OWN_SPACES)
        opts = replace(options or CRRTConnectOptions(), steer=space)
        crrtc = CRRTConnect(
            system, system.projector(projector), opts, validity=memo, checker=checker
        )
        crrtc.allow_wrap = goal_mode == "arm"
        search = crrtc.solve(x0, goals, rng, time_limit_s)
    elif planner == "mppi":
        from planners.mppi import MPPIPlanner

        space = space or "joint"
        if space != "joint":
            raise UnknownNameError("space for mppi", space, ("joint",))
        mppi_options = options if isinstance(options, MPPIOptions) else None
        mppi = MPPIPlanner(system, system.projector(projector), mppi_options, validity=memo)
        search = mppi.solve(x0, goals, rng, time_limit_s)
    else:
        from planners.ompl_adapter import solve_ompl

        space = space or "atlas"
        search = solve_ompl(
            system,
            x0,
            goals,
            planner=planner,
            space=space,
            projector=system.projector(projector),
            rng=rng,
            time_limit_s=time_limit_s,
        )
    return finish(system, search, t0, planner, space, projector, seed, memo)


def finish(
    system: CoupledSystem,
    search: SearchResult,
    t0: float,
    planner: str,
    space: str,
    projector: str,
    seed: int,
    validity: MemoizedValidity | None = None,
) -> PlanResult:
    """Densify and certify a search's path into a `PlanResult`; uncertified is never success."""
    step = system.scene.tolerances.max_step_rad
    path = search.path
    reason = search.reason
    stats: dict[str, object] = {"iterations": search.iterations, **search.stats}
    ok = search.success
    worst_p = worst_r = float("nan")
    if ok:
        dense = densify_path(path, system.projector("analytic"), step)
        if dense is None:
            ok, reason = False, "path could not be densified within the step bound"
        else:
            cert = certify_path(system, dense, step, validity)
            worst_p, worst_r = cert.max_contact_pos_error_m, cert.max_contact_rot_error_rad
            stats["max_step_rad"] = cert.max_step_rad
            if cert.ok:
                path = dense
            else:
                ok, reason = False, f"certification failed: {cert.reason}"
    elapsed = time.perf_counter() - t0
    return PlanResult(
        success=ok,
        reason=reason,
        path=path if ok else np.empty((0, 10)),
        planning_time_s=elapsed,
        projection_calls=search.projection_calls,
        projection_successes=search.projection_successes,
        tree_sizes=search.tree_sizes,
        max_contact_pos_error_m=worst_p,
        max_contact_rot_error_rad=worst_r,
        planner=planner,
        space=space,
        projector=projector,
        scene=system.scene.name,
        seed=seed,
        stats=stats,
    )
