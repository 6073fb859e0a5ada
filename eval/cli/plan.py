"""``m4c plan``: plan a motion of the arm on a scene; the result in words or as JSON."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from eval import arguments as arg
from eval.command import EXIT_UNSOLVED
from eval.output import write_atomic
from toolkit import ArgumentError, load_scene


def add_arguments(p: argparse.ArgumentParser) -> None:
    from planners.plan import GOAL_MODES
    from planners.registry import PLANNERS, all_of, planner_names

    groups: dict[tuple[str, ...], list[str]] = {}
    for spec in PLANNERS.values():
        groups.setdefault(spec.spaces, []).append(spec.name)
    spaces = "; ".join(
        f"{n[0]}{' etc.' * (len(n) > 1)}: {'|'.join(sp)}" for sp, n in groups.items()
    )
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("--seed", type=int, default=0, help="the planner's random seed")
    p.add_argument("--start", help="start state: 10 comma-separated angles [rad] (default: rest)")
    p.add_argument(
        "--project-start",
        action="store_true",
        help="project a start off the contact manifold (default: refuse it; the JSON's "
        "stats.start_change_rad records the change)",
    )
    p.add_argument(
        "--project-goal",
        action="store_true",
        help="project a --goal-mode state goal off the contact manifold (default: refuse it)",
    )
    p.add_argument("--goal", help="goal state: 10 comma-separated angles [rad] (default: sampled)")
    p.add_argument("--goal-seed", type=int, help="seed of the goal sampler (default: --seed)")
    p.add_argument(
        "--goal-mode",
        default="arm",
        choices=GOAL_MODES,
        help="arm: reach the goal's arm angles, the robot in any posture that holds them; "
        "state: reach the goal state exactly, robot joints included",
    )
    p.add_argument(
        "--planner",
        default="crrtc",
        choices=planner_names(),
        help="crrtc (the paper's constrained RRT-Connect), mppi, or an OMPL planner",
    )
    p.add_argument(
        "--space",
        choices=all_of("spaces"),
        help=f"where the planner searches (default: the planner's first): {spaces}",
    )
    p.add_argument(
        "--projector",
        default="analytic",
        choices=all_of("projectors"),
        help="how states are brought onto the contact manifold (the states where the gripper "
        "holds the arm): analytic solves the robot in closed form for the arm's angles; "
        "dls and handshake iterate on every joint (crrtc's joint space needs one of these)",
    )
    p.add_argument(
        "--time-limit",
        type=arg.positive,
        default=None,
        help="search time limit [s] (default: the planner's, 30 for mppi, else 10)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")
    p.add_argument("-o", "--output", metavar="FILE.json", help="also write the JSON result here")
    p.add_argument(
        "--view", metavar="FILE.html", help="also write an offline HTML animation of the path"
    )
    p.add_argument(
        "--timed",
        action="store_true",
        help="time the path with toppra under the scene's [timing] limits (JSON: trajectory)",
    )
    p.add_argument(
        "--checker",
        metavar="CHECKPOINT",
        help="learned checker: a checkpoint of m4c train, or builtin (shipped: supine, seated)",
    )
    p.add_argument(
        "--checker-mode",
        choices=all_of("checker_modes"),
        help="how the learned checker takes part (default: filter with --checker, else off; "
        "OMPL planners: no bias)",
    )
    arg.add_threshold(p)


def _checker_summary(
    args: argparse.Namespace, checker: Any, mode: str, stats: dict, scene: str
) -> dict | None:
    """What the learned checker did, for the text and the JSON (None without a checker)."""
    if checker is None:
        return None
    counts = {
        k: int(stats.get(k, 0))
        for k in (
            "checker_states",
            "offered",
            "checker_accepted",
            "checker_rejected",
            "analytic_rejected",
        )
    }
    return {
        "checkpoint": arg.checkpoint_path(args.checker, scene),
        "mode": mode,
        "threshold": args.threshold if args.threshold is not None else "f1",
        "threshold_value": float(checker.threshold),
        **counts,
    }


def _nodes(n: int) -> str:
    return f"{n} node" + "s" * (n != 1)


def _summary(out: dict) -> str:
    """The plan's result in words: what planned, the outcome, the search, the checker."""
    lines = [
        f"scene {out['scene']}, seed {out['seed']}: planner {out['planner']}, space "
        f"{out['space']}, projector {out['projector']}"
    ]
    ms = out["planning_time_s"] * 1e3
    if out["success"]:
        lines.append(
            f"solved in {ms:.1f} ms: {out['waypoints']} waypoints; contact error at most "
            f"{out['max_contact_pos_error_m']:.2e} m, {out['max_contact_rot_error_rad']:.2e} rad"
        )
    else:
        lines.append(f"not solved ({ms:.1f} ms): {out['reason']}")
    if out.get("trajectory"):
        lines.append(f"timed (toppra): {out['trajectory']['duration_s']:.2f} s of motion")
    trees = out["tree_sizes"]
    if len(trees) == 2:
        lines.append(f"search trees: {_nodes(trees[0])} from the start, {trees[1]} from the goal")
    elif trees:
        lines.append(f"search trees: {', '.join(map(_nodes, trees))}")
    if out["projection_calls"]:
        lines.append(
            f"projections onto the contact manifold: {out['projection_successes']} of "
            f"{out['projection_calls']} succeeded"
        )
    c = out["checker"]
    if c is None:
        lines.append("learned checker: none (the analytical validity test judged every state)")
    else:
        lines.append(
            f"learned checker {c['checkpoint']}: mode {c['mode']}, threshold {c['threshold']} = "
            f"{c['threshold_value']:.3f}; {c['checker_states']} states scored, "
            f"{c['checker_accepted']} accepted and {c['checker_rejected']} rejected by it, "
            f"{c['analytic_rejected']} rejected before it by the analytical test"
        )
    return "\n".join(lines)


def _where(out: dict, args: argparse.Namespace) -> list[str]:
    """Where the path went, or how to get it."""
    lines = []
    if args.output:
        lines.append(f"result and path written to {args.output} (JSON)")
    if args.view:
        lines.append(
            f"animation written to {args.view}: open it in a browser"
            if out["outputs"]["view"]
            else f"no path, so no animation written to {args.view}"
        )
    if out["success"] and not args.output:
        hints = ["--json prints it", "-o FILE.json saves it"]
        if not args.view:
            hints.append("--view FILE.html animates it")
        lines.append(f"the path's {out['waypoints']} waypoints: {', '.join(hints)}")
    return lines


def _viewer() -> Callable[..., Path]:
    try:
        from eval.viewer.page import write_view
    except ImportError as exc:
        raise ArgumentError("--view", f"the viewer is not available ({exc})") from exc
    return write_view


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from eval.record_file import scene_reference
    from planners.goals import sample_goal
    from planners.plan import plan, prepare_state
    from planners.registry import planner_spec
    from toolkit import CoupledSystem

    spec = planner_spec(args.planner)
    if args.goal and args.goal_seed is not None:
        raise ArgumentError("--goal-seed", "has no effect with --goal")
    if not args.checker and args.checker_mode not in (None, "off"):
        raise ArgumentError("--checker-mode", f"{args.checker_mode!r} needs --checker CHECKPOINT")
    arg.check_checker_options(args.checker, args.threshold, spec)
    options = spec.options(args.checker_mode or ("filter" if args.checker else "off"))
    arg.check_outputs(("-o", args.output), ("--view", args.view))
    write_view = _viewer() if args.view else None
    system = CoupledSystem(load_scene(args.scene))
    start = arg.state_vector(args.start, "start") if args.start else system.rest_state()
    if args.goal:
        goal = arg.state_vector(args.goal, "goal")
    else:
        goal_seed = args.seed if args.goal_seed is None else args.goal_seed
        # the start's faults first (the goal is drawn on its branch); plan() gets it as given
        ref = prepare_state(system, start, "start", args.projector, args.project_start)
        goal = sample_goal(system, np.random.default_rng(goal_seed), reference=ref)
    checker = arg.learned_checker(args.checker, args.threshold, system.scene.name)
    result = plan(
        system,
        start,
        goal,
        planner=args.planner,
        space=args.space,
        projector=args.projector,
        time_limit_s=args.time_limit,
        seed=args.seed,
        goal_mode=args.goal_mode,
        options=options,
        checker=checker,
        project_start=args.project_start,
        project_goal=args.project_goal,
    )
    if args.timed and result.success:
        import dataclasses

        from planners.timing import time_parameterize

        result = dataclasses.replace(result, trajectory=time_parameterize(system, result.path))
    out = {**result.to_json(), **scene_reference(system.scene)}
    mode = str(getattr(options, "checker_mode", "off"))
    out["checker"] = _checker_summary(args, checker, mode, out["stats"], system.scene.name)
    view = args.view if args.view and result.success else None
    out["outputs"] = {"json": args.output, "view": view}
    if view:
        title = f"{system.scene.name}: {args.planner}, seed {args.seed}"
        traj = result.trajectory
        states, times = (result.path, None) if traj is None else (traj.positions, traj.times_s)
        write_view(system, states, view, times_s=times, title=title, flag="--view")
    if args.output:
        write_atomic(args.output, json.dumps(out), "-o")
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print("\n".join([_summary(out), *_where(out, args)]))
    return 0 if result.success else EXIT_UNSOLVED
