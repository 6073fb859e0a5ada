"""The planner's lattice stage alone, on chosen queries, for several lattice spacings.

    python -m eval.bench.lattice --scene SCENE.toml --trials 20,31 --steps-deg 10,12,15,18

Trial ``i`` is `eval.bench.plan`'s: the goal drawn with seed ``--goal-seed + i``, planner seed
``i``. Each plan starts the lattice at once (``lattice_after_iterations=0``, no direct try). The
lattice's own figures (solved by it or not, its time [s] and search states) are kept apart from
the plan's: where the lattice runs out of states the trees grow again, and what they then find
(or the time they spend) is the plan's, not the lattice's.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from eval.output import check_output_path, write_atomic
from planners import CRRTConnectOptions, plan, sample_goal
from toolkit import CoupledSystem
from toolkit.errors import ToolkitError


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="supine", help="supine, seated or a TOML path")
    ap.add_argument("--trials", type=_ints, required=True, help="trial indices, e.g. 20,31")
    ap.add_argument("--steps-deg", type=_floats, default=[15.0], help="lattice spacings [deg]")
    ap.add_argument("--time-limit", type=float, default=20.0, help="per plan [s]")
    ap.add_argument("--goal-seed", type=int, default=1000)
    ap.add_argument("--json", help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    if not args.trials or not args.steps_deg or min(args.steps_deg) <= 0:
        ap.error("--trials and --steps-deg need at least one value (spacings > 0)")
    if not args.time_limit > 0:
        ap.error("--time-limit must be positive")
    try:
        if args.json:
            check_output_path(args.json, "--json")
        system = CoupledSystem(args.scene)
    except ToolkitError as exc:
        ap.error(str(exc))
    start = system.rest_state()
    rows = []
    print(
        f"{'step deg':>8} {'trial':>5} {'lattice':>7} {'time s':>7} {'states':>7} "
        f"{'plan':>5} {'time s':>7}"
    )
    for step in args.steps_deg:
        opts = CRRTConnectOptions(
            lattice_after_iterations=0, try_direct=False, lattice_step_rad=math.radians(step)
        )
        for i in args.trials:
            goal = sample_goal(system, np.random.default_rng(args.goal_seed + i))
            r = plan(system, start, goal, seed=i, options=opts, time_limit_s=args.time_limit)
            row = {
                "step_deg": step,
                "trial": i,
                "lattice_success": bool(r.stats.get("lattice_solved", 0.0)),
                "lattice_time_s": float(r.stats.get("lattice_time_s", math.nan)),
                "states": int(r.stats.get("lattice_states", 0)),
                "exhausted": bool(r.stats.get("lattice_exhausted", 0.0)),
                "plan_success": r.success,
                "plan_time_s": r.planning_time_s,
            }
            rows.append(row)
            print(
                f"{step:8g} {i:5d} {'yes' if row['lattice_success'] else 'no':>7} "
                f"{row['lattice_time_s']:7.2f} {row['states']:7d} "
                f"{'yes' if r.success else 'no':>5} {r.planning_time_s:7.2f}"
                + ("  (the lattice ran out of states)" if row["exhausted"] else ""),
                flush=True,
            )
    if args.json:
        write_atomic(args.json, json.dumps({"rows": rows, "args": vars(args)}, indent=2), "--json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
