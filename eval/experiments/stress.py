"""§V-C stress test: far goals. 20 valid candidate goals per scene, ranked by the straight-line
displacement of the grasp point from the rest pose; the top 2 run by every planner, executed.

    python -m eval.experiments.stress --checkpoint checker.pt --out results/stress
    m4c eval stress --trials 2 --candidates 20 --checkpoint checker.pt --out results/stress

Candidate ``k`` is the goal of seed ``SEED + k`` (``planners.sample_goal``, as ``m4c plan
--seed``); a chosen candidate runs with planner seed ``SEED + k`` too. ``--trials`` is how many of
the farthest candidates run. The paper: 0.385 ± 0.006 m supine; C-RRTConnect 1/2 supine and 2/2
seated.
"""

from __future__ import annotations

import argparse
from typing import Any

from eval.experiments.frame import Context, Experiment, Outcome, main_of

KEYS = ("planner", "scene")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from eval.experiments.compare import PLANNERS
    from eval.experiments.comparison import add_planner_arguments

    add_planner_arguments(p, PLANNERS)
    p.add_argument("--candidates", type=int, default=20, help="candidate goals per scene")


def candidates(scene: str, n: int, seed: int) -> list[dict[str, Any]]:
    """Candidate goals ``seed + k`` (k < n) of a scene, farthest grasp displacement first."""
    import numpy as np

    from eval.experiments.trials import Trial, goal_of, grasp_positions_m, system_of

    system = system_of(scene)
    rest = grasp_positions_m(system, system.rest_state()[None])[0]
    out = []
    for k in range(n):
        goal = goal_of(Trial(k, scene, seed + k))
        d = float(np.linalg.norm(grasp_positions_m(system, goal[None])[0] - rest))
        out.append(
            {"scene": system.scene.name, "seed": seed + k, "displacement_m": d, "goal": goal}
        )
    out.sort(key=lambda c: (-c["displacement_m"], c["seed"]))
    for rank, c in enumerate(out):
        c["rank"] = rank
    return out


def run(ctx: Context) -> Outcome:
    from eval.experiments import paper
    from eval.experiments.compare import trials_of
    from eval.experiments.comparison import (
        Column,
        comparison_plots,
        comparison_table,
        summarize,
        with_derived_rows,
    )
    from eval.experiments.tables import describe
    from eval.experiments.trials import paper_row, preload, run_trial, uses_checker
    from toolkit import ArgumentError

    a = ctx.args
    if a.candidates < a.trials:
        raise ArgumentError("--candidates", f"must be at least --trials ({a.trials})")
    ranked = {s: candidates(s, a.candidates, a.seed) for s in a.scenes}
    goals = {
        (s, i): (c["seed"], tuple(float(v) for v in c["goal"]))
        for s, cs in ranked.items()
        for i, c in enumerate(cs[: a.trials])
    }
    trials = trials_of(a, goals)
    preload(execute=not a.plan_only, checker=any(map(uses_checker, a.planners)))
    records = ctx.map(run_trial, trials, desc="stress")
    run_rows = summarize(records, KEYS)
    rows = with_derived_rows(run_rows, records, KEYS)  # mppi-paper: the original's goal filter

    def ref(row: dict) -> dict | None:
        entry = paper.STRESS.get((paper_row(row["planner"]), row["scene"]))
        disp = paper.STRESS_DISPLACEMENT_M.get(row["scene"])
        return (
            None if entry is None and disp is None else {**(entry or {}), "ee_displacement_m": disp}
        )

    for row in rows:
        row["paper"] = ref(row)
    cols = [
        Column("task success", "task_success", paper_key="task_success"),
        Column("initial plan success", "initial_plan_success"),
        Column("initial plan (s)", "initial_planning_time_s", paper_key="initial_planning_time_s"),
        Column("displacement (m)", "ee_displacement_m", paper_key="ee_displacement_m"),
        Column("move dist. (m)", "ee_move_distance_m"),
        Column("contact pos. error (m)", "max_contact_pos_error_m", 5),
    ]
    if not a.plan_only:
        cols += [
            Column("replans", "replans", 2, stat="mean"),
            Column("peak grasp force (N)", "peak_grasp_force_n", 1, stat="max"),
        ]
    table = comparison_table(rows, KEYS, cols, ref)
    lines = []
    for cs in ranked.values():
        top = cs[: a.trials]
        d = describe([c["displacement_m"] for c in top])
        lines.append(
            f"- {cs[0]['scene']}: candidates {len(cs)}, chosen seeds "
            f"{', '.join(str(c['seed']) for c in top)}, displacement {d['mean']:.3f} ± "
            f"{d['std']:.3f} m (all candidates {cs[-1]['displacement_m']:.3f}-"
            f"{cs[0]['displacement_m']:.3f} m)"
        )
    table += "\n\nFar goals:\n\n" + "\n".join(lines)
    success = "initial_plan_success" if a.plan_only else "task_success"
    plot_fns = comparison_plots(records, run_rows, KEYS, ref, success, "stress (far goals)")
    extra = {
        "candidates": [
            {k: c[k] for k in ("scene", "seed", "rank", "displacement_m")}
            | {"chosen": c["rank"] < a.trials}
            for cs in ranked.values()
            for c in cs
        ]
    }
    return Outcome(records, rows, table, plot_fns, extra)


EXPERIMENT = Experiment(
    "stress",
    "§V-C stress test: the farthest goals per scene, every planner, executed",
    2,
    add_arguments,
    run,
    trials_are="farthest goals per scene",
)
main = main_of(EXPERIMENT)

if __name__ == "__main__":
    raise SystemExit(main())
