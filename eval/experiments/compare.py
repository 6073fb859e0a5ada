"""Table II: the planners on the same starts and goals, executed, beside the paper's numbers.

    python -m eval.experiments.compare --out results/compare
    m4c eval compare --trials 5 --checkpoint checker.pt --out results/compare

Rows: analytical Constraint-RRTConnect, the learned-filter C-RRTConnect (``--checkpoint``, by
default the checker shipped for the built-in scene, `learn.pretrained`; at the F1 threshold as in
the paper), MPPI, and OMPL's Atlas RRTConnect (not in the paper: the strongest
peer we measured), and the two C-RRTConnect rows again in the paper's configuration on our code
(``crrtc-paper``, ``learned-filter-paper``: steering in the robot's joints with the handshake IK),
and MPPI again on the trials whose goals the original's goal filter admits (``mppi-paper``,
summarised from the MPPI row's trials), so that a difference from the paper splits into the
configuration's share and everything else. Trial ``i`` of every planner goes from the rest pose to
the goal of seed ``SEED + i`` with seed ``SEED + i`` and is executed (`planners.execution.execute`,
default disturbance ``tremor``): task success, initial-plan success and time, execution time, grasp
move distance, contact error, joint-limit violations, projection calls, the checker's acceptance
rate, replans and the peak grasp force. ``--plan-only`` plans without executing.
"""

from __future__ import annotations

import argparse

from eval.experiments.frame import Context, Experiment, Outcome, main_of

PLANNERS = (
    "crrtc",
    "learned-filter",
    "mppi",
    "atlas-rrtc",
    "crrtc-paper",
    "learned-filter-paper",
)
KEYS = ("planner", "scene")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from eval.experiments.comparison import add_planner_arguments

    add_planner_arguments(p, PLANNERS)


def columns(executed: bool) -> list:
    """Table II's columns (the paper's beside ours), then the metrics it does not report."""
    from eval.experiments.comparison import Column

    cols = [
        Column("task success", "task_success", paper_key="task_success"),
        Column("initial plan success", "initial_plan_success", paper_key="initial_plan_success"),
        Column("initial plan (s)", "initial_planning_time_s", paper_key="initial_planning_time_s"),
        Column("move dist. (m)", "ee_move_distance_m", paper_key="ee_move_distance_m"),
        Column(
            "contact pos. error (m)", "max_contact_pos_error_m", 5, paper_key="contact_pos_error_m"
        ),
    ]
    if executed:
        cols += [
            Column("execution (s)", "executed_time_s", 2),
            Column("joint-limit violation", "joint_limit_violation_fraction", 3, stat="mean"),
            Column("replans", "replans", 2, stat="mean"),
            Column("peak grasp force (N)", "peak_grasp_force_n", 1, stat="max"),
        ]
    cols += [
        Column("projection calls", "projection_calls", 0, stat="mean"),
        Column("learned acceptance", "checker_acceptance_rate", 3, stat="mean"),
    ]
    return cols


def trials_of(args: argparse.Namespace, goals: dict | None = None) -> list:
    """Every planner on the same queries: trial ``i`` of a scene uses seed ``SEED + i`` (and the
    goal ``goals[(scene, i)]`` when given)."""
    from eval.experiments.comparison import check_disturbances, checkpoints_by_scene, time_limit
    from eval.experiments.trials import Trial, uses_checker

    if not args.plan_only:
        check_disturbances([args.disturbance] if args.disturbance else [])
    ckpt = checkpoints_by_scene(args.checkpoint, args.scenes, any(map(uses_checker, args.planners)))
    out = []
    for scene in args.scenes:
        for planner in args.planners:
            for i in range(args.trials):
                goal = None if goals is None else goals[(scene, i)]
                out.append(
                    Trial(
                        i,
                        scene,
                        args.seed + i if goal is None else goal[0],
                        planner,
                        execute=not args.plan_only,
                        disturbance=args.disturbance,
                        checker=ckpt.get(scene) if uses_checker(planner) else None,
                        threshold=args.threshold,
                        time_limit_s=time_limit(args, planner),
                        goal=None if goal is None else goal[1],
                    )
                )
    return out


def run(ctx: Context) -> Outcome:
    from eval.experiments import paper
    from eval.experiments.comparison import (
        comparison_plots,
        comparison_table,
        summarize,
        with_derived_rows,
    )
    from eval.experiments.trials import paper_row, preload, run_trial, uses_checker

    a = ctx.args
    trials = trials_of(a)
    preload(execute=not a.plan_only, checker=any(map(uses_checker, a.planners)))
    records = ctx.map(run_trial, trials, desc="compare")
    run_rows = summarize(records, KEYS)
    rows = with_derived_rows(run_rows, records, KEYS)

    def ref(row: dict) -> dict | None:
        return paper.TABLE_II.get((paper_row(row["planner"]), row["scene"]))

    for row in rows:
        row["paper"] = ref(row)
    table = comparison_table(rows, KEYS, columns(not a.plan_only), ref)
    if a.plan_only:
        table += "\n\nPlanned only (`--plan-only`): no task success, no execution metrics."
    success = "initial_plan_success" if a.plan_only else "task_success"
    plot_fns = comparison_plots(records, run_rows, KEYS, ref, success, "Table II")
    return Outcome(records, rows, table, plot_fns)


EXPERIMENT = Experiment(
    "compare",
    "Table II: planner comparison, executed",
    5,
    add_arguments,
    run,
)
main = main_of(EXPERIMENT)

if __name__ == "__main__":
    raise SystemExit(main())
