"""The ``m4c`` command line: ``plan`` and ``export-urdf``.

Errors a user can fix (bad scene, bad state, unknown name) print one line and exit with code 2;
a query that is well-formed but not solved prints its result and exits with code 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from toolkit import (
    PROJECTOR_NAMES,
    CoupledSystem,
    StateError,
    ToolkitError,
    export_urdf,
    load_scene,
)

EXIT_UNSOLVED = 1
EXIT_USAGE = 2


def _vector(text: str, name: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError as exc:
        raise StateError(f"expected comma-separated numbers, got {text!r}", name) from exc
    return np.array(values)


def _add_plan(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan a motion of the arm on a scene")
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("--seed", type=int, default=0, help="planner random seed")
    p.add_argument("--start", help="start state: 10 comma-separated angles [rad] (default: rest)")
    p.add_argument("--goal", help="goal state: 10 comma-separated angles [rad] (default: sampled)")
    p.add_argument("--goal-seed", type=int, help="seed of the goal sampler (default: --seed)")
    p.add_argument("--goal-mode", default="arm", help="arm (any robot branch) or state (exact)")
    p.add_argument("--planner", default="crrtc", help="crrtc or an OMPL planner (RRTConnect, ...)")
    p.add_argument("--space", help="crrtc: chart|joint; OMPL: atlas|projected|tangent_bundle")
    p.add_argument("--projector", default="analytic", help="|".join(PROJECTOR_NAMES))
    p.add_argument("--time-limit", type=float, default=10.0, help="search time limit [s]")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")
    p.add_argument("-o", "--output", help="also write the JSON result to this file")


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-urdf", help="write the whole system (robot, arm, scene) as one URDF")
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("-o", "--output", required=True, help="URDF file to write")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="m4c", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_plan(sub)
    _add_export(sub)
    return parser


def _summary(out: dict) -> str:
    lines = [
        f"scene {out['scene']}  seed {out['seed']}  planner {out['planner']}/{out['space']}  "
        f"projector {out['projector']}",
        f"success: {out['success']}" + (f"  ({out['reason']})" if out["reason"] else ""),
        f"planning time: {out['planning_time_s'] * 1e3:.1f} ms   waypoints: {out['waypoints']}   "
        f"trees: {out['tree_sizes']}",
        f"projections: {out['projection_successes']}/{out['projection_calls']} succeeded",
    ]
    if out["success"]:
        lines.append(
            f"max contact error: {out['max_contact_pos_error_m']:.2e} m, "
            f"{out['max_contact_rot_error_rad']:.2e} rad"
        )
    return "\n".join(lines)


def run_plan(args: argparse.Namespace) -> int:
    from planners.goals import sample_goal
    from planners.plan import plan

    system = CoupledSystem(load_scene(args.scene))
    start = _vector(args.start, "start") if args.start else system.rest_state()
    if args.goal:
        goal = _vector(args.goal, "goal")
    else:
        goal_seed = args.seed if args.goal_seed is None else args.goal_seed
        ref = system.model.check_state(start, "start")
        goal = sample_goal(system, np.random.default_rng(goal_seed), reference=ref)
    if not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise StateError(
            f"must be a positive number of seconds, got {args.time_limit}", "--time-limit"
        )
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
    )
    out = result.to_json()
    if args.output:
        Path(args.output).write_text(json.dumps(out), encoding="utf-8")
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print(_summary(out))
        if args.output:
            print(f"result written to {args.output}")
    return 0 if result.success else EXIT_UNSOLVED


def run_export(args: argparse.Namespace) -> int:
    path = export_urdf(load_scene(args.scene), args.output)
    print(f"wrote {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "plan":
            return run_plan(args)
        return run_export(args)
    except (ToolkitError, ValueError) as exc:
        print(f"m4c: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
