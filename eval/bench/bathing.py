"""Bed bathing planned round by round, without execution: what the wiper's strokes cover at each
arm pose and where the next-pose choice moves the arm.

    python -m eval.bench.bathing --task supine --rounds 6 --candidates 20 --method optimised

Round ``k``: the wiper's reach over the targets still to wipe at the arm's pose
(`toolkit.bathing.reach_targets`), its strokes there (`planners.bathing.plan_wiping`; a target
counts as wiped where a stroke's pad passes within the wiping radius: the plan's count, not an
executed one), then the next pose (`planners.bathing.choose_next_pose`, from a generator of
``--seed``). It stops at ``--rounds`` rounds or at ``--coverage``. The arm moves there as if the
holder's plan and execution succeeded: they are not run here.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import numpy as np

from eval.bench.validity import machine_line
from eval.output import check_output_path, write_atomic
from planners.bathing import METHODS, NextPoseOptions, choose_next_pose, plan_wiping
from toolkit import CoupledSystem
from toolkit.bathing import WiperModel, load_bathing_task, reach_targets, skin_targets
from toolkit.errors import ToolkitError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="supine", help="a built-in bathing task or a TOML path")
    ap.add_argument("--rounds", type=int, default=6, help="rounds of wiping at most")
    ap.add_argument("--coverage", type=float, default=0.95, help="stop at this share wiped")
    ap.add_argument("--candidates", type=int, default=50, help="arm poses drawn per choice")
    ap.add_argument("--method", choices=METHODS, default="optimised")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the rounds to this JSON file")
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.candidates < 1 or not 0.0 < args.coverage <= 1.0:
        ap.error("--rounds and --candidates need >= 1, --coverage a share in (0, 1]")
    try:
        if args.json:
            check_output_path(args.json, "--json")
        task = load_bathing_task(args.task)
        system = CoupledSystem(task.scene)
        wiper = WiperModel(system.scene, task)
    except ToolkitError as exc:
        ap.error(str(exc))
    targets = skin_targets(system.scene, task.targets)
    rng = np.random.default_rng(args.seed)
    options = NextPoseOptions(candidates=args.candidates)
    x, remaining = system.rest_state(), np.ones(len(targets), dtype=bool)
    print(machine_line())
    print(f"{len(targets)} targets ({targets.under_cuff} under the cuff left out)")
    print(f"{'round':>5} {'reach':>5} {'strokes':>7} {'wiped':>5} {'coverage':>8} {'plan s':>6} "
          f"{'next exposes':>12} {'drawn best':>10} {'choice s':>8}")  # fmt: skip
    rows = []
    for k in range(args.rounds):
        t0 = time.perf_counter()
        reach = reach_targets(wiper, system.model, x, targets, only=remaining)
        plan = plan_wiping(
            wiper, system.model, x, targets, reach, remaining, task.targets.wiped_within_m, rng
        )
        plan_s = time.perf_counter() - t0
        remaining &= ~plan.wiped
        row = {
            "round": k,
            "arm_rad": x[6:].tolist(),
            "reachable": reach.count,
            "strokes": len(plan.strokes),
            "wiped": int(plan.wiped.sum()),
            "coverage": float(1.0 - remaining.mean()),
            "plan_s": plan_s,
            "left_out": dict(Counter(reason for _, reason in plan.left_out)),
        }
        line = (
            f"{k:>5} {reach.count:>5} {len(plan.strokes):>7} {row['wiped']:>5} "
            f"{row['coverage']:>8.2f} {plan_s:>6.2f}"
        )
        if row["coverage"] < args.coverage and k + 1 < args.rounds:
            t0 = time.perf_counter()
            nxt = choose_next_pose(system, wiper, targets, x, remaining, rng, args.method, options)
            row |= {
                "next_exposes": nxt.best.exposed,
                "drawn_best_exposes": nxt.best_drawn_exposed,
                "choice_s": time.perf_counter() - t0,
            }
            line += f" {nxt.best.exposed:>12} {nxt.best_drawn_exposed:>10} {row['choice_s']:>8.1f}"
            x = nxt.best.state
        rows.append(row)
        print(line, flush=True)
        if row["left_out"]:
            print(f"{'':>5} left out: " + "; ".join(f"{n} {r}" for r, n in row["left_out"].items()))
        if row["coverage"] >= args.coverage:
            break
    if args.json:
        write_atomic(args.json, json.dumps({"args": vars(args), "rounds": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
