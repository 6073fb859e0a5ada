"""Table III: the on-policy recall checkpoint in filter mode, 50 trials per scene, executed.

    python -m eval.experiments.onpolicy_50 --checkpoint supine=supine_onpolicy.pt \\
        --checkpoint seated=seated_onpolicy.pt --out results/onpolicy_50

The checkpoint is the one ``python -m eval.experiments.onpolicy`` retrains on harvested planner
states (``--checkpoint PATH`` for every scene, ``SCENE=PATH`` for one), used at its
recall-calibrated threshold. Trial ``i``: the goal and seed ``SEED + i``, executed under
``--disturbance`` (default ``tremor``): task success, initial-plan success and time, grasp move
distance. The same trials run again in the paper's configuration with the same checkpoint
(``learned-filter-paper``: steering in the robot's joints, each step projected by the handshake
IK), so that a difference from the paper splits into the configuration's share and the rest;
``--no-paper-configuration`` leaves that row out.
"""

from __future__ import annotations

import argparse

from eval import arguments as arg
from eval.experiments.frame import Context, Experiment, Outcome, main_of

KEYS = ("planner", "scene")


def add_arguments(p: argparse.ArgumentParser) -> None:
    arg.add_checkpoints(
        p, required=True, what="on-policy checkpoint for every scene, or for one (repeat)"
    )
    arg.add_threshold(p, default="recall")
    arg.add_time_limits(p, mppi=False)
    p.add_argument(
        "--paper-configuration",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also run the same trials in the paper's configuration (learned-filter-paper)",
    )
    p.add_argument("--disturbance", help="execution disturbance (default: tremor)")
    p.add_argument("--plan-only", action="store_true", help="plan without executing")


def run(ctx: Context) -> Outcome:
    from eval.experiments import paper
    from eval.experiments.comparison import (
        Column,
        check_disturbances,
        checkpoints_by_scene,
        comparison_plots,
        comparison_table,
        summarize,
    )
    from eval.experiments.trials import Trial, preload, run_trial

    a = ctx.args
    if not a.plan_only:
        check_disturbances([a.disturbance] if a.disturbance else [])
    ckpt = checkpoints_by_scene(a.checkpoint, a.scenes, True)
    labels = (
        ("learned-filter", "learned-filter-paper") if a.paper_configuration else ("learned-filter",)
    )
    trials = [
        Trial(
            i,
            scene,
            a.seed + i,
            label,
            execute=not a.plan_only,
            disturbance=a.disturbance,
            checker=ckpt[scene],
            threshold=a.threshold,
            time_limit_s=a.time_limit,
        )
        for label in labels
        for scene in a.scenes
        for i in range(a.trials)
    ]
    preload(execute=not a.plan_only, checker=True)
    records = ctx.map(run_trial, trials, desc="onpolicy_50")
    rows = summarize(records, KEYS)

    def ref(row: dict) -> dict | None:
        return paper.TABLE_III.get(row["scene"])

    for row in rows:
        row["paper"] = ref(row)
    cols = [
        Column("task success", "task_success", paper_key="task_success"),
        Column("initial plan success", "initial_plan_success", paper_key="initial_plan_success"),
        Column("initial plan (s)", "initial_planning_time_s", paper_key="initial_planning_time_s"),
        Column("move dist. (m)", "ee_move_distance_m", paper_key="ee_move_distance_m"),
        Column("learned acceptance", "checker_acceptance_rate", 3, stat="mean"),
    ]
    if not a.plan_only:
        cols += [
            Column("replans", "replans", 2, stat="mean"),
            Column("repairs", "repairs", 2, stat="mean"),
            Column("peak grasp force (N)", "peak_grasp_force_n", 1, stat="max"),
        ]
    table = comparison_table(rows, KEYS, cols, ref)
    table += f"\n\nChecker threshold: {a.threshold}; disturbance: {a.disturbance or 'tremor'}."
    success = "initial_plan_success" if a.plan_only else "task_success"
    plot_fns = comparison_plots(records, rows, KEYS, ref, success, "Table III")
    return Outcome(records, rows, table, plot_fns)


EXPERIMENT = Experiment(
    "onpolicy_50",
    "Table III: the on-policy recall checkpoint, executed",
    50,
    add_arguments,
    run,
)
main = main_of(EXPERIMENT)

if __name__ == "__main__":
    raise SystemExit(main())
