"""Learned-checker planning benchmark: initial-plan success and time per checker mode/threshold.

    python -m eval.bench.checker --checkpoint supine.pt --scene supine --trials 5 50

Each trial plans from the rest pose to goal ``planners.sample_goal(rng(goal_seed + i))`` with
the checker in the given modes and thresholds; also measures the checker's batched inference
throughput.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from tqdm import tqdm

from eval.arguments import learned_checker
from learn.checker import LearnedChecker
from planners import CRRTConnectOptions, plan, sample_goal
from toolkit import CoupledSystem


def throughput(
    checker: LearnedChecker, system: CoupledSystem, n: int = 20000, singles: int = 300
) -> tuple[float, float]:
    """States per second of batched probability inference on ``n`` random states, and the
    time [s] of one call with a single state (mean over ``singles``)."""
    x = np.random.default_rng(0).uniform(system.model.x_lower, system.model.x_upper, (n, 10))
    checker.probability(x[:100])
    t = time.perf_counter()
    checker.probability(x)
    batched = n / (time.perf_counter() - t)
    t = time.perf_counter()
    for state in x[:singles]:
        checker.probability(state)
    return batched, (time.perf_counter() - t) / singles


def analytic_time_s(system: CoupledSystem, states: np.ndarray) -> float:
    """Mean time [s] of the analytical validity test on ``states``."""
    t = time.perf_counter()
    for x in states:
        system.validity.is_valid(x)
    return (time.perf_counter() - t) / len(states)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--scene", default="supine")
    ap.add_argument("--trials", type=int, nargs="+", default=[5, 50])
    ap.add_argument("--modes", nargs="+", default=["filter"])
    ap.add_argument("--thresholds", nargs="+", default=["f1", "recall"])
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument("--goal-seed", type=int, default=1000)
    ap.add_argument(
        "--no-direct",
        action="store_true",
        help="skip the planner's first direct start-goal connection, so that every "
        "plan samples and the checker is consulted",
    )
    ap.add_argument(
        "--throughput-only", action="store_true", help="only measure the inference speed"
    )
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    system = CoupledSystem(args.scene)
    start = system.rest_state()
    rows = []
    for thr in [] if args.throughput_only else args.thresholds:
        checker = learned_checker(args.checkpoint, thr, system.scene.name)
        for mode in args.modes:
            for n in args.trials:
                ok, times, accepted, offered = 0, [], 0, 0
                for i in tqdm(range(n), desc=f"{mode}/{thr}/{n}", file=sys.stderr, leave=False):
                    goal = sample_goal(system, np.random.default_rng(args.goal_seed + i))
                    r = plan(
                        system,
                        start,
                        goal,
                        seed=i,
                        time_limit_s=args.time_limit,
                        options=CRRTConnectOptions(
                            checker_mode=mode, try_direct=not args.no_direct
                        ),
                        checker=None if mode == "off" else checker,
                    )
                    ok += r.success
                    times.append(r.planning_time_s)
                    accepted += r.stats.get("checker_accepted", 0)
                    offered += r.stats.get("offered", 0)
                rows.append(
                    {
                        "scene": system.scene.name,
                        "mode": mode,
                        "threshold": thr,
                        "threshold_value": checker.threshold,
                        "trials": n,
                        "success": ok,
                        "median_time_s": float(np.median(times)),
                        "mean_time_s": float(np.mean(times)),
                        "acceptance_rate": accepted / offered if offered else None,
                    }
                )
    tput, single_s = throughput(learned_checker(args.checkpoint, "f1", system.scene.name), system)
    # the analytical test on valid states (the full collision check), for comparison
    valid = [sample_goal(system, np.random.default_rng(args.goal_seed + i)) for i in range(100)]
    analytic_s = analytic_time_s(system, np.array(valid))
    print(
        f"{'scene':7} {'mode':8} {'threshold':>14} {'success':>9} {'median s':>9} "
        f"{'mean s':>8} {'accept':>7}"
    )
    for r in rows:
        acc = "-" if r["acceptance_rate"] is None else f"{r['acceptance_rate']:.3f}"
        print(
            f"{r['scene']:7} {r['mode']:8} {r['threshold']:>6} ({r['threshold_value']:.3f}) "
            f"{r['success']:>4}/{r['trials']:<4} {r['median_time_s']:9.3f} "
            f"{r['mean_time_s']:8.3f} {acc:>7}"
        )
    print(
        f"batched inference: {tput:,.0f} states/s; one state per call: {single_s * 1e6:,.0f} us; "
        f"analytical test on valid states: {analytic_s * 1e6:,.0f} us"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(
                {
                    "rows": rows,
                    "states_per_s": tput,
                    "single_state_s": single_s,
                    "analytic_valid_state_s": analytic_s,
                },
                f,
                indent=2,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
