"""Task success per disturbance: both scenes, ours and MPPI, 50 executed tasks each.

    python -m eval.experiments.execute_50 --out results/execute_50
    m4c eval execute_50 --trials 50 --disturbances none tremor --out results/execute_50
    python -m eval.experiments.execute_50 --battery clinical --trials 50 --out results/clinical

With ``--battery NAME`` (`toolkit.battery`: ``urdf/batteries/NAME.toml``) it runs every
condition of the battery on every scene with Constraint-RRTConnect instead, and writes per
condition: task success (and "person resisting" endings), tasks with a force held above the
quasi-static limit or a transient above the transient limit, peak transient and quasi-static
force, range-of-motion overshoot, slow-downs / holds / yields / repairs / replans / re-grasp
estimates, the slip simulated and estimated, the time to goal against the same task undisturbed
(the battery's ``none`` condition), the recovery latency against the initial planning time, and
the real-time factor.

Trial ``i`` of every (scene, planner, disturbance) executes the query of seed ``SEED + i`` (as
``m4c execute --scene S --seed SEED+i --planner P --disturbance D``). The paper executed under
one unnamed condition: its task success (Table III for Constraint-RRTConnect with the on-policy
checker, Table II for MPPI) is set beside our rows with the default disturbance (``tremor``).
"""

from __future__ import annotations

import argparse

from eval import arguments as arg
from eval.experiments.frame import Context, Experiment, Outcome, main_of

KEYS = ("planner", "scene", "disturbance")
PLANNERS = ("crrtc", "mppi")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from eval.experiments.trials import runnable

    p.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=runnable())
    p.add_argument(
        "--disturbances", nargs="+", help="default: every one (none tremor resist slip tracking)"
    )
    arg.add_checkpoints(p, what="checkpoint of the learned filter, for every scene or one (repeat)")
    arg.add_threshold(p, default="f1")
    arg.add_time_limits(p)
    p.add_argument(
        "--battery", help="run a battery of conditions (urdf/batteries: clinical) instead"
    )
    p.add_argument(
        "--conditions", nargs="+", help="with --battery: only these conditions (by name)"
    )


def run(ctx: Context) -> Outcome:
    if ctx.args.battery:
        return run_battery(ctx)
    from eval.experiments import paper
    from eval.experiments.comparison import (
        Column,
        check_disturbances,
        checkpoints_by_scene,
        comparison_plots,
        comparison_table,
        summarize,
        time_limit,
    )
    from eval.experiments.trials import Trial, preload, run_trial, uses_checker
    from toolkit.physics import DEFAULT_DISTURBANCE, DISTURBANCES

    a = ctx.args
    disturbances = a.disturbances or list(DISTURBANCES)
    check_disturbances(disturbances)
    ckpt = checkpoints_by_scene(a.checkpoint, a.scenes, any(map(uses_checker, a.planners)))
    trials = [
        Trial(
            i,
            scene,
            a.seed + i,
            planner,
            execute=True,
            disturbance=d,
            checker=ckpt.get(scene) if uses_checker(planner) else None,
            threshold=a.threshold,
            time_limit_s=time_limit(a, planner),
        )
        for scene in a.scenes
        for planner in a.planners
        for d in disturbances
        for i in range(a.trials)
    ]
    preload(execute=True, checker=any(map(uses_checker, a.planners)))
    records = ctx.map(run_trial, trials, desc="execute_50")
    rows = summarize(records, KEYS)

    def ref(row: dict) -> dict | None:
        if row["disturbance"] != DEFAULT_DISTURBANCE:
            return None
        if row["planner"] == "mppi":
            return paper.TABLE_II.get(("mppi", row["scene"]))
        return paper.TABLE_III.get(row["scene"]) if row["planner"] != "atlas-rrtc" else None

    for row in rows:
        row["paper"] = ref(row)
    cols = [
        Column("task success", "task_success", paper_key="task_success"),
        Column("initial plan success", "initial_plan_success"),
        Column("initial plan (s)", "initial_planning_time_s"),
        Column("execution (s)", "executed_time_s", 2),
        Column("replans", "replans", 2, stat="mean"),
        Column("repairs", "repairs", 2, stat="mean"),
        Column("goal error (m)", "goal_error_m", 4),
        Column("contact pos. error (m)", "max_contact_pos_error_m", 5),
        Column("peak grasp force (N)", "peak_grasp_force_n", 1, stat="max"),
        Column("min clearance (m)", "min_clearance_m", 4, stat="min"),
    ]
    table = comparison_table(rows, KEYS, cols, ref)
    table += (
        f"\n\nThe paper's task success (Table III for Constraint-RRTConnect, Table II for MPPI) "
        f"stands beside our rows with the default disturbance ({DEFAULT_DISTURBANCE}) only."
    )
    plot_fns = comparison_plots(records, rows, KEYS, ref, "task_success", "execution")
    return Outcome(records, rows, table, plot_fns)


EXPERIMENT = Experiment(
    "execute_50",
    "Task success per disturbance, both scenes, ours and MPPI",
    50,
    add_arguments,
    run,
    trials_are="trials per planner, scene and disturbance",
)


def run_battery(ctx: Context) -> Outcome:
    """Every condition of ``--battery`` on every scene, Constraint-RRTConnect."""
    from eval.experiments.battery_table import battery_rows, battery_table
    from eval.experiments.trials import Trial, preload, run_trial
    from toolkit.battery import load_battery

    a = ctx.args
    battery = load_battery(a.battery)
    names = [c.name for c in battery.conditions]
    chosen = a.conditions or names
    for c in chosen:
        battery.condition(c)  # a SceneError names an unknown one
    if "none" in names and "none" not in chosen:
        chosen = ["none", *chosen]  # the undisturbed reference of the time to goal
    trials = [
        Trial(
            i,
            scene,
            a.seed + i,
            "crrtc",
            execute=True,
            battery=a.battery,
            condition=c,
            time_limit_s=a.time_limit,
        )
        for scene in a.scenes
        for c in chosen
        for i in range(a.trials)
    ]
    preload(execute=True)
    records = ctx.map(run_trial, trials, desc=f"battery {battery.name}")
    rows = battery_rows(records)
    return Outcome(records, rows, battery_table(rows, battery.name))


main = main_of(EXPERIMENT)

if __name__ == "__main__":
    raise SystemExit(main())
