"""`plan`: one entry point for every planner, returning a certified `PlanResult`."""

from __future__ import annotations

import time

import numpy as np

from planners.checker_mode import StateChecker
from planners.registry import PlannerOptions, SearchQuery, planner_spec
from planners.result import PlanResult, SearchResult, certify_path, densify_path
from toolkit import (
    ArgumentError,
    CoupledSystem,
    OffManifoldError,
    ProjectionError,
    StateError,
    UnknownNameError,
)
from toolkit.robot_ik import branch_flags
from toolkit.validity import MemoizedValidity

GOAL_MODES: tuple[str, ...] = ("arm", "state")
# validity and projection failure reasons in words, for messages
INVALID_WORDS: dict[str, str] = {
    "robot_limits": "a robot joint is outside its limits",
    "human_rom": "an arm joint is outside the person's range of motion",
    "contact_residual": "the gripper does not hold the arm at the grasp",
    "collision": "two bodies collide",
}
PROJECTION_WORDS: dict[str, str] = {
    "unreachable": "the robot cannot reach the grasp",
    "robot_limits": "the robot reaches the grasp only outside its joint limits",
    "not_converged": "its iterations did not converge",
}
POSTURE_PARTS: tuple[str, ...] = ("shoulder", "elbow", "wrist")  # `branch_flags` order
SINGULAR = (
    "a path that bends one of them the other way passes through a singular posture (the arm "
    "stretched straight, the wrist centre above the base axis, or two wrist axes lined up), where "
    "the robot cannot follow the arm"
)


def prepare_state(
    system: CoupledSystem, x: object, name: str, projector_name: str, project: bool = True
) -> np.ndarray:
    """Check a start or goal at the boundary; project it if it is off the manifold and
    ``project`` allows it.

    Raises:
        StateError: wrong shape, NaN, outside the limits, or invalid after projection.
        OffManifoldError: off the manifold by more than the contact tolerance, and not
            ``project``: with its residual and how far the nearest valid state is.
        ProjectionError: off the manifold and the projector cannot bring it back.
    """
    arr = system.model.check_state(x, name)
    v = system.validity.is_valid(arr)
    if v.reason == "contact_residual" and not project:
        err = system.constraint.error(arr)
        r = system.projector("analytic").project(arr)
        change = float(np.abs(r.x - arr).max()) if r.success else float("nan")
        nearest = (
            f"the nearest valid state the analytic projector finds is {change:.3f} rad away "
            f"(largest joint change)"
            if r.success
            else "the analytic projector finds no state on the manifold near it"
        )
        flag = f"project_{name}=True (--project-{name})"
        raise OffManifoldError(
            f"off the contact manifold: grasp residual {err.pos_m * 1e3:.2f} mm, "
            f"{err.rot_rad:.4f} rad (tolerance {system.scene.tolerances.contact_pos_m * 1e3:g} mm, "
            f"{system.scene.tolerances.contact_rot_rad:g} rad); {nearest}. A robot would jump "
            f"there: give a state on the manifold, or ask for projection with {flag}",
            name,
            err.pos_m,
            err.rot_rad,
            change,
        )
    if v.reason == "contact_residual":
        r = system.projector(projector_name).project(arr)
        if not r.success:
            raise ProjectionError(
                f"{name}: the gripper does not hold the arm at the grasp (contact error "
                f"{v.detail}) and the {projector_name} projector cannot correct it: "
                f"{PROJECTION_WORDS.get(r.reason, r.reason)} ({r.reason})",
                r.reason,
            )
        arr = r.x
        v = system.validity.is_valid(arr)
    if not v.valid:
        raise StateError(f"invalid: {INVALID_WORDS.get(v.reason, v.reason)} ({v.detail})", name)
    return arr


def _bent_otherwise(a: np.ndarray, b: np.ndarray) -> str:
    """The robot's joints bent the other way at state ``b`` than at ``a``, in words."""
    parts = [
        n
        for n, fa, fb in zip(POSTURE_PARTS, branch_flags(a[:6]), branch_flags(b[:6]), strict=True)
        if fa != fb
    ]
    return " and ".join(parts) + (" is" if len(parts) == 1 else " are")


def unreachable_goal_reason(
    system: CoupledSystem, start: np.ndarray, goal: np.ndarray, given: np.ndarray, goal_mode: str
) -> str:
    """Why `goal_alternatives` found no goal the search can reach, in plain words.

    ``given`` is the goal as asked for, ``goal`` the valid state it became (projected onto the
    manifold if it was off it).
    """
    if goal_mode == "state":
        moved = given.shape == goal.shape and np.abs(given - goal).max() > 1e-9
        solved = (
            "the goal's robot joints did not hold the arm at the grasp, so the robot was solved "
            "for the goal's arm angles, nearest the given joints; "
            if moved
            else ""
        )
        return (
            f"{solved}at that goal the robot's {_bent_otherwise(start, goal)} bent the other way "
            f"than at the start, and {SINGULAR}. Give a goal whose robot posture matches the "
            "start's, or use goal mode 'arm' (the default) to reach the goal's arm angles in the "
            "start's posture"
        )
    T = system.model.transform_grasp_human_to_world(goal).homogeneous
    q_R = system.ik.same_branch(T, start[:6])
    if q_R is None:
        why = "in that posture it cannot reach the grasp within its joint limits"
    else:
        v = system.validity.is_valid(np.concatenate([q_R, goal[6:]]))
        why = f"in that posture {INVALID_WORDS.get(v.reason, v.reason)} ({v.detail})"
    return (
        "the robot cannot hold the goal's arm angles with its shoulder, elbow and wrist bent as "
        f"at the start: {why}; {SINGULAR}"
    )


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
    time_limit_s: float | None = None,
    seed: int = 0,
    goal_mode: str = "arm",
    options: PlannerOptions | None = None,
    checker: StateChecker | None = None,
    project_start: bool = False,
    project_goal: bool = False,
) -> PlanResult:
    """Plan from ``start`` to ``goal`` and certify every waypoint of the returned path.

    The start is the start: one off the contact manifold by more than the contact tolerance is
    refused (`toolkit.OffManifoldError`, with its residual and the nearest valid state's
    distance) unless ``project_start``; then the path starts at its projection and
    ``stats["start_change_rad"]`` records the largest joint change. The same holds for a goal in
    ``state`` mode (``project_goal``); in ``arm`` mode only the goal's arm angles count, and its
    robot joints are solved.

    What each planner accepts is in `planners.registry`; an argument that does not apply to the
    chosen planner raises, it is never ignored.

    Args:
        system: The scene's coupled system.
        start, goal: States (10,) [rad]; off-manifold ones are projected first.
        planner: ``crrtc`` (ours, default), ``mppi``, or an OMPL geometric planner name
            (``RRTConnect``, ...): `planners.planner_names`.
        space: For ``crrtc``: ``chart`` (default) or ``joint`` steering; for ``mppi``: ``joint``;
            for OMPL planners: ``atlas`` (default), ``projected`` or ``tangent_bundle``.
        projector: ``analytic``, ``dls`` or ``handshake``: used for start/goal, the ``joint``
            steering, the paper's sampler, MPPI's executed steps and OMPL's ``project``.
        time_limit_s: Search time limit [s] (default: the planner's, 30 for ``mppi``, else 10).
        seed: Seed of the planner's random generator (same seed, same result).
        goal_mode: ``arm`` (default): reach the goal's arm configuration ``q_H``, the robot on
            any valid branch (the goal's own first); ``state``: reach the goal state exactly.
        options: The planner's own options: `CRRTConnectOptions`, `MPPIOptions` or
            `OMPLOptions` (``checker_mode`` among the first and the last).
        checker: A learned validity model for the options' checker mode
            (``learn.LearnedChecker``); only for planners that can use one.
        project_start, project_goal: Project an off-manifold start / state-mode goal instead
            of refusing it.

    Raises:
        UnknownNameError: unknown planner, space, projector, goal mode or checker mode.
        ArgumentError: an argument that does not apply to the planner, or a bad time limit.
        StateError, ProjectionError: an invalid start or goal.
        OffManifoldError: a start (or state-mode goal) off the manifold, not to be projected.
    """
    spec = planner_spec(planner)
    space, opts = spec.resolve(space, projector, options, checker)
    if goal_mode not in GOAL_MODES:
        raise UnknownNameError("goal mode", goal_mode, GOAL_MODES)
    time_limit_s = spec.default_time_limit_s if time_limit_s is None else time_limit_s
    if not time_limit_s > 0:
        raise ArgumentError("time_limit_s", f"must be positive, got {time_limit_s}")
    x0 = prepare_state(system, start, "start", projector, project_start)
    x1 = prepare_state(system, goal, "goal", projector, project_goal or goal_mode == "arm")
    given = system.model.check_state(start, "start")
    start_change = float(np.abs(x0 - given).max())
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    goals = goal_alternatives(system, x0, x1, goal_mode)
    memo = MemoizedValidity(system.validity)
    if not goals:
        given = np.asarray(goal, dtype=float)
        reason = unreachable_goal_reason(system, x0, x1, given, goal_mode)
        search = SearchResult(False, np.empty((0, 10)), reason, (), 0, 0, 0)
        return finish(
            system, search, t0, planner, space, projector, seed, start_change=start_change
        )
    query = SearchQuery(
        system,
        x0,
        goals,
        space,
        system.projector(projector),
        opts,
        checker,
        memo,
        rng,
        time_limit_s,
        allow_wrap=goal_mode == "arm",
    )
    return finish(
        system, spec.search(query), t0, planner, space, projector, seed, memo, start_change
    )


def finish(
    system: CoupledSystem,
    search: SearchResult,
    t0: float,
    planner: str,
    space: str,
    projector: str,
    seed: int,
    validity: MemoizedValidity | None = None,
    start_change: float = 0.0,
) -> PlanResult:
    """Densify and certify a search's path into a `PlanResult`; uncertified is never success.
    ``start_change`` [rad]: how far the start was projected (``stats["start_change_rad"]``)."""
    step = system.scene.tolerances.max_step_rad
    path = search.path
    reason = search.reason
    stats: dict[str, object] = {"iterations": search.iterations, **search.stats}
    if start_change > 0.0:
        stats["start_change_rad"] = start_change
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
