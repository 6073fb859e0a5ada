"""``m4c bathe``: a bed-bathing trial in the simulation: a second robot wipes the arm, the holder
repositions it between rounds (`planners.bathing.bathe`)."""

from __future__ import annotations

import argparse
import json
import sys

from eval import arguments as arg
from toolkit.execution_spec import DEFAULT_DISTURBANCE, DISTURBANCES, disturbance_components


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scene",
        default="supine",
        help="a bathing task: supine, seated (urdf/bathing), or a bathing task TOML path",
    )
    p.add_argument("--coverage", type=_share, default=0.95, help="stop at this share wiped")
    p.add_argument("--rounds", type=arg.positive_int, default=10, help="rounds of wiping at most")
    p.add_argument(
        "--next-pose",
        choices=("optimised", "random"),
        default="optimised",
        help="how the next arm pose is chosen: the most exposed skin (optimised) or the "
        "original's random draw (random)",
    )
    p.add_argument(
        "--candidates",
        type=arg.positive_int,
        default=50,
        help="arm poses drawn per choice (the original: 50)",
    )
    p.add_argument(
        "--disturbance",
        default=DEFAULT_DISTURBANCE,
        help=f"what disturbs the whole trial: {', '.join(DISTURBANCES)}, or several joined by +",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="the trial's seed (poses, moves, disturbance)"
    )
    p.add_argument(
        "--start-seed",
        type=int,
        help="start from a random valid arm pose drawn with this seed (default: the rest pose)",
    )
    p.add_argument("--planner", default="crrtc", help="the holder's planner (any of m4c plan)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")
    p.add_argument("-o", "--output", help="also write the JSON result to this file")
    p.add_argument("--view", help="also write an HTML animation of the trial to this file")


def _share(text: str) -> float:
    return arg.number(text, float, lambda v: 0 < v <= 1, "a share in (0, 1], such as 0.95")


def summary(r) -> str:
    """The trial in a few lines."""
    o = r.options
    regions = ", ".join(f"{k} {v:.2f}" for k, v in r.coverage_by_region.items())
    lines = [
        f"task {r.task}  seed {r.seed}  next pose {o.next_pose}  disturbance "
        f"{o.disturbance or DEFAULT_DISTURBANCE}",
        f"success: {r.success}" + (f"  ({r.reason})" if r.reason else ""),
        f"coverage {r.coverage:.2f} of {r.targets} targets ({regions}) in {len(r.rounds)} rounds, "
        f"{r.repositionings} repositionings",
        f"simulated {r.simulated_s:.1f} s in {r.wall_s:.1f} s wall ({r.real_time_factor:.1f}x real "
        f"time); planning {r.planning_s:.1f} s",
        f"pad force: peak {r.peak_pad_force_n:.1f} N (band {r.band_n[0]:g}-{r.band_n[1]:g} N), "
        f"in contact {r.contact_s:.1f} s, {r.in_band_s:.1f} s in the band; grasp force peak "
        f"{r.peak_grasp_force_n:.0f} N (limit {r.grasp_force_limit_n:.0f} N)",
    ]
    for k in r.rounds:
        moved = (
            ""
            if k.next_pose is None
            else "; repositioned"
            if k.repositioned
            else "; not repositioned"
        )
        lines.append(
            f"  round {k.index}: {k.reachable} reachable, {len(k.plan.strokes)} strokes, "
            f"{k.wiped} wiped, coverage {k.coverage:.2f}, t = {k.wiping.end_s:.1f} s{moved}"
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from eval.output import check_output_path, write_atomic
    from planners.bathing import BathingOptions, NextPoseOptions, bathe, random_start
    from planners.registry import planner_spec
    from toolkit.bathing import load_bathing_task

    disturbance_components(args.disturbance)
    planner_spec(args.planner)
    for flag, path in (("-o", args.output), ("--view", args.view)):
        if path:
            check_output_path(path, flag)
    task = load_bathing_task(args.scene)
    start = None
    if args.start_seed is not None:
        start = random_start(task, np.random.default_rng(args.start_seed))
    options = BathingOptions(
        coverage=args.coverage,
        rounds=args.rounds,
        next_pose=args.next_pose,
        next_pose_options=NextPoseOptions(candidates=args.candidates),
        planner=args.planner,
        disturbance=args.disturbance,
    )
    result = bathe(task, start, options, seed=args.seed, progress=_progress)
    out = result.to_json()
    if args.output:
        write_atomic(args.output, json.dumps(out), "-o")
    if args.view:
        from eval.viewer.bathing import trial_motion, write_bathing_view

        if len(trial_motion(result, np.zeros(6))[0]):
            write_bathing_view(task, result, args.view, flag="--view")
        else:
            print("bathe: no motion recorded, no page written", file=sys.stderr)
            args.view = None
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print(summary(result))
        for flag, path in (("result", args.output), ("animation", args.view)):
            if path:
                print(f"{flag} written to {path}")
    return 0 if result.success else 1


def _progress(text: str) -> None:
    print(f"bathe: {text}", file=sys.stderr, flush=True)
