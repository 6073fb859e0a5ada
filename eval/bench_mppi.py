"""MPPI baseline against Constraint-RRTConnect on the paper's Table II protocol.

    python -m eval.bench_mppi --trials 5
    python -m eval.bench_mppi --trials 5 --scene seated --json mppi.json --per-trial

For each scene, trial ``i`` starts at the rest pose and plans to the goal drawn by
`planners.sample_goal` with ``numpy.random.default_rng(goal_seed + i)`` (goal seed 1000 by
default), with both planners on the same queries: MPPI (``plan(..., planner="mppi")``, time limit
30 s by default, as in the original) and Constraint-RRTConnect (``plan(...)``'s default planner,
its default 10 s). Both return certified paths; a trial counts as solved only then. Times are the
planners' ``planning_time_s`` (search, densification and certification).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from planners import plan, sample_goal
from toolkit import CoupledSystem

PAPER_MPPI_TIME_S = {"supine": 6.06, "seated": 8.57}  # the paper's Table II medians


def run_trials(
    system: CoupledSystem,
    trials: int,
    goal_seed: int,
    mppi_time_limit_s: float,
    crrtc_time_limit_s: float,
    progress: bool = True,
) -> list[dict]:
    """Plan every trial with both planners; one record per (trial, planner)."""
    start = system.rest_state()
    records = []
    for i in range(trials):
        goal = sample_goal(system, np.random.default_rng(goal_seed + i))
        for name, kwargs in (
            ("mppi", {"planner": "mppi", "time_limit_s": mppi_time_limit_s}),
            ("crrtc", {"time_limit_s": crrtc_time_limit_s}),
        ):
            r = plan(system, start, goal, seed=i, **kwargs)
            records.append(
                {
                    "scene": system.scene.name,
                    "trial": i,
                    "goal_seed": goal_seed + i,
                    "planner": name,
                    "success": r.success,
                    "planning_time_s": r.planning_time_s,
                    "waypoints": len(r.path),
                    "iterations": r.stats.get("iterations"),
                    "reason": r.reason,
                }
            )
            if progress:
                status = "ok" if r.success else f"failed: {r.reason}"
                where = f"{system.scene.name} trial {i} {name:5s}"
                print(f"  {where} {r.planning_time_s:7.2f} s  {status}", file=sys.stderr)
    return records


def summarize(records: list[dict]) -> list[dict]:
    """Success count and median times per scene and planner."""
    rows = []
    keys = list(dict.fromkeys((r["scene"], r["planner"]) for r in records))  # run order
    for scene, planner in keys:
        rs = [r for r in records if r["scene"] == scene and r["planner"] == planner]
        solved = [r["planning_time_s"] for r in rs if r["success"]]
        rows.append(
            {
                "scene": scene,
                "planner": planner,
                "trials": len(rs),
                "success": len(solved),
                "median_time_solved_s": float(np.median(solved)) if solved else float("nan"),
                "median_time_all_s": float(np.median([r["planning_time_s"] for r in rs])),
                "max_time_solved_s": float(max(solved)) if solved else float("nan"),
            }
        )
    return rows


def format_table(rows: list[dict]) -> str:
    """The summary as a plain-text table, the paper's MPPI medians beside ours."""
    head = (
        f"{'scene':7} {'planner':8} {'success':>8} {'median s (solved)':>18} "
        f"{'median s (all)':>15} {'max s (solved)':>15} {'paper MPPI s':>13}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        paper = PAPER_MPPI_TIME_S.get(r["scene"]) if r["planner"] == "mppi" else None
        lines.append(
            f"{r['scene']:7} {r['planner']:8} {r['success']:>4}/{r['trials']:<3} "
            f"{r['median_time_solved_s']:18.3f} {r['median_time_all_s']:15.3f} "
            f"{r['max_time_solved_s']:15.3f} {'' if paper is None else f'{paper:.2f}':>13}"
        )
    return "\n".join(lines)


def format_trials(records: list[dict]) -> str:
    """One line per trial and planner."""
    lines = [f"{'scene':7} {'trial':>5} {'planner':8} {'ok':>3} {'time s':>8}  reason"]
    for r in records:
        lines.append(
            f"{r['scene']:7} {r['trial']:>5} {r['planner']:8} {'yes' if r['success'] else 'no':>3} "
            f"{r['planning_time_s']:8.2f}  {r['reason']}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="all", help="supine, seated, a TOML path, or all")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--goal-seed", type=int, default=1000, help="goal i uses seed goal_seed + i")
    ap.add_argument("--time-limit", type=float, default=30.0, help="MPPI time limit [s]")
    ap.add_argument(
        "--crrtc-time-limit", type=float, default=10.0, help="Constraint-RRTConnect time limit [s]"
    )
    ap.add_argument("--json", help="also write the trials and the summary to this JSON file")
    ap.add_argument("--per-trial", action="store_true", help="also print every trial")
    ap.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error("--trials must be at least 1")
    if not (args.time_limit > 0 and args.crrtc_time_limit > 0):
        ap.error("time limits must be positive")
    scenes = ["supine", "seated"] if args.scene == "all" else [args.scene]
    records: list[dict] = []
    for name in scenes:
        system = CoupledSystem(name)
        records += run_trials(
            system,
            args.trials,
            args.goal_seed,
            args.time_limit,
            args.crrtc_time_limit,
            progress=not args.quiet,
        )
    rows = summarize(records)
    print(format_table(rows))
    if args.per_trial:
        print()
        print(format_trials(records))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"summary": rows, "trials": records, "args": vars(args)}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
