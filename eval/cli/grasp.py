"""``m4c grasp``: choose the grasp that leaves the most of the range of motion valid, keep plan
success, and write the scene with it.

    m4c grasp --scene supine -o supine_grasp.toml [--seed 0] [--trials 50] [--json]

`toolkit.grasp.search_grasp` ranks grasps by yield; the finalists then run the planning benchmark
(``eval.bench.plan``'s default variant, the same queries as ``python -m eval.bench.plan --scene S
--trials N``) in rank order, and the first that solves at least as many queries as the scene's
own grasp is written; a finalist's benchmark stops at the first query too many it fails
(``plans_solved`` -1 in the JSON, "stopped" in the table). Exit code 1 when no finalist keeps plan
success (nothing is written).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from eval.output import check_output_path, write_atomic
from toolkit import ArgumentError, CoupledSystem, Scene, load_scene, parse_scene
from toolkit.grasp import (
    BRANCHES,
    GraspSearchConfig,
    GraspYield,
    scene_text_with_grasp,
    scene_with_grasp,
    search_grasp,
)

EXIT_NOT_KEPT = 1


def _floats(text: str, name: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError as exc:
        raise ArgumentError(name, f"expected comma-separated numbers, got {text!r}") from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = GraspSearchConfig()
    parser.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    parser.add_argument("-o", "--output", required=True, help="scene TOML file to write")
    parser.add_argument("--seed", type=int, default=0, help="seed of the arm-state samples")
    parser.add_argument("--samples", type=int, default=d.samples, help="arm states per grasp")
    parser.add_argument("--holdout-samples", type=int, default=d.holdout_samples)
    parser.add_argument("--finalists", type=int, default=d.finalists)
    parser.add_argument(
        "--rolls-deg",
        default=",".join(f"{r:g}" for r in d.rolls_deg),
        help="rolls of the grid [deg], comma-separated (default: every 15 deg)",
    )
    parser.add_argument(
        "--distances-m",
        help="distances from the elbow of the grid [m], comma-separated "
        "(default: every 0.02 m from 0.05 m to the end of the forearm)",
    )
    parser.add_argument("--branch", default=d.branch, choices=BRANCHES, help="ranking yield")
    parser.add_argument("--trials", type=int, default=50, help="planning queries per finalist")
    parser.add_argument("--time-limit", type=float, default=10.0, help="per query [s]")
    parser.add_argument("--goal-seed", type=int, default=1000, help="goal i uses goal_seed + i")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")


def _row(y: GraspYield, plans: int | None) -> dict:
    return {
        "distance_from_elbow_m": y.distance_from_elbow_m,
        "roll_about_forearm_deg": y.roll_about_forearm_deg,
        "yield_rest_branch": y.yield_rest_branch,
        "yield_nearest_branch": y.yield_nearest_branch,
        "samples": y.samples,
        "unreachable": y.unreachable / y.samples,
        "arm_blocked": y.arm_blocked / y.samples,
        "rest_valid": y.rest_valid,
        "plans_solved": plans,
    }


def run(args: argparse.Namespace) -> int:
    from eval.bench.plan import DEFAULT_VARIANTS, run_variant

    out_path = check_output_path(args.output, "-o")
    if args.trials < 1:
        raise ArgumentError("--trials", f"must be at least 1, got {args.trials}")
    if not (math.isfinite(args.time_limit) and args.time_limit > 0):
        raise ArgumentError("--time-limit", f"must be a positive number, not {args.time_limit}")
    scene = load_scene(args.scene)
    config = GraspSearchConfig(
        rolls_deg=_floats(args.rolls_deg, "--rolls-deg"),
        distances_m=_floats(args.distances_m, "--distances-m") if args.distances_m else None,
        samples=args.samples,
        finalists=args.finalists,
        holdout_samples=args.holdout_samples,
        branch=args.branch,
    )
    result = search_grasp(scene, np.random.default_rng(args.seed), config, progress=True)

    def solved(grasp_scene: Scene, max_failures: int | None) -> int:
        system = CoupledSystem(grasp_scene)
        variant = DEFAULT_VARIANTS[0]
        row = run_variant(
            system, variant, args.trials, args.time_limit, args.goal_seed, True, max_failures
        )
        return int(row["success"]) if row["trials"] == args.trials else -1

    baseline = solved(scene, None)
    tried: list[dict] = []
    chosen = None
    for y in result.finalists:  # the first that solves as many queries as the scene's grasp
        plans = solved(scene_with_grasp(scene, y.grasp), args.trials - baseline)
        tried.append(_row(y, plans))
        if plans >= baseline:
            chosen = (y, plans)
            break
    summary = {
        "scene": scene.name,
        "seed": args.seed,
        "branch": args.branch,
        "trials": args.trials,
        "current": _row(result.current, baseline),
        "finalists": [_row(y, None) for y in result.finalists],
        "tried": tried,
        "candidates_searched": len(result.searched),
        "output": None,
    }
    if chosen is not None:
        y, plans = chosen
        yield_ = y.score(args.branch)
        comment = (
            f"m4c grasp --seed {args.seed}: {args.branch}-branch yield {yield_:.3f} "
            f"({y.samples} states), {plans}/{args.trials} plans"
        )
        text = scene_text_with_grasp(
            Path(scene.source).read_text(encoding="utf-8"),
            y.distance_from_elbow_m,
            y.roll_about_forearm_deg,
            comment,
            source=scene.source,
        )
        parse_scene(text, source=str(out_path))  # the written file loads (its values checked)
        write_atomic(out_path, text, "-o")
        summary["output"] = str(out_path)
        summary["chosen"] = _row(y, plans)
    if args.json:
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        print(_format(summary))
    return 0 if chosen is not None else EXIT_NOT_KEPT


def _format(s: dict) -> str:
    head = (
        f"{'grasp':16} {'dist m':>7} {'roll deg':>9} {'yield rest':>10} {'yield near':>10} "
        f"{'unreach':>8} {'plans':>7}"
    )
    lines = [
        f"scene {s['scene']}: {s['candidates_searched']} grasps searched (seed {s['seed']}); "
        f"yields on {s['current']['samples']} fresh states",
        head,
        "-" * len(head),
    ]
    rows = [("current", s["current"])] + [
        (f"finalist {i + 1}", r) for i, r in enumerate(s["tried"])
    ]
    for label, r in rows:
        n = r["plans_solved"]
        plans = "-" if n is None else ("stopped" if n < 0 else f"{n}/{s['trials']}")
        lines.append(
            f"{label:16} {r['distance_from_elbow_m']:7.4f} {r['roll_about_forearm_deg']:9.2f} "
            f"{r['yield_rest_branch']:10.3f} {r['yield_nearest_branch']:10.3f} "
            f"{r['unreachable']:8.3f} {plans:>7}"
        )
    if s["output"]:
        lines.append(f"wrote {s['output']} with finalist {len(s['tried'])}")
    else:
        lines.append("no finalist kept plan success; nothing written")
    return "\n".join(lines)
