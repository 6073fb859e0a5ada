"""§V-A: analytical Constraint-RRTConnect, 50 trials per scene, beside the paper's numbers.

    python -m eval.experiments.analytical_50 --out results/analytical_50
    m4c eval analytical_50 --trials 50 --out results/analytical_50

Trial ``i`` plans from the rest pose to the goal of seed ``SEED + i`` with planner seed
``SEED + i`` (the same as ``m4c plan --scene S --seed SEED+i``): success, initial planning time,
the largest contact residual of each path and the planner's projection success rate. Projection
statistics come from ``--projection-attempts`` random samples per scene and projector, drawn the
way each is used (`eval.bench.plan.projection_stats`): the paper's sampler (uniform robot
angles, the arm at rest) for ``handshake``, uniform arm angles for our ``analytic``.

The paper's configuration runs on the same trials as a second row (``crrtc-paper``: steering in
the robot's joints, each step projected by the handshake IK; ``--no-paper-configuration`` leaves
it out), so that a difference from the paper splits into what the configuration accounts for
(measured here) and everything else.
"""

from __future__ import annotations

import argparse
from functools import partial
from typing import Any

from eval import arguments as arg
from eval.experiments.frame import Context, Experiment, Outcome, main_of

PROJECTORS = ("handshake", "analytic")
REASONS = ("valid", "state_invalid", "not_converged", "unreachable", "robot_limits")


def add_arguments(p: argparse.ArgumentParser) -> None:
    arg.add_time_limits(p, default_s=10.0, mppi=False)
    p.add_argument(
        "--projection-attempts",
        type=int,
        default=2000,
        help="random projections per scene and projector (the paper: 12,692 / 18,598)",
    )
    p.add_argument(
        "--paper-configuration",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also plan the same trials in the paper's configuration (crrtc-paper)",
    )


def _projection_item(item: tuple[str, str, int, int]) -> dict[str, Any]:
    from eval.bench.plan import projection_stats
    from eval.experiments.trials import system_of

    scene, projector, attempts, seed = item
    system = system_of(scene)
    return {"scene": system.scene.name, **projection_stats(system, projector, attempts, seed)}


def _paper_mean(scene: str, key: str) -> float | None:
    from eval.experiments.paper import ANALYTICAL_50

    value = ANALYTICAL_50.get(scene, {}).get(key)
    return None if value is None else value[0]  # type: ignore[index]


def run(ctx: Context) -> Outcome:
    from eval.experiments import paper, plots
    from eval.experiments.tables import (
        count,
        describe,
        fmt_count,
        fmt_ms,
        fmt_stat,
        fmt_value,
        groups,
        markdown,
        values,
    )
    from eval.experiments.trials import PLANNER_LABELS, Trial, run_trial
    from toolkit import ArgumentError

    a = ctx.args
    if a.projection_attempts < 0:
        raise ArgumentError("--projection-attempts", "must be at least 0")
    if not a.time_limit > 0:
        raise ArgumentError("--time-limit", f"must be positive, got {a.time_limit}")
    labels = ("crrtc", "crrtc-paper") if a.paper_configuration else ("crrtc",)
    trials = [
        Trial(i, scene, a.seed + i, label, time_limit_s=a.time_limit)
        for scene in a.scenes
        for label in labels
        for i in range(a.trials)
    ]
    records = ctx.map(run_trial, trials, desc="analytical_50 plans")
    items = [(s, p, a.projection_attempts, a.seed) for s in a.scenes for p in PROJECTORS]
    projections = (
        ctx.map(_projection_item, items, desc="projections") if a.projection_attempts else []
    )

    summary, rows = [], []
    by_scene = groups([r for r in records if r["planner"] == "crrtc"], "scene")
    for (scene, label), rs in groups(records, "scene", "planner").items():
        ref = paper.ANALYTICAL_50.get(scene, {})
        solved = [r for r in rs if r["initial_plan_success"]]
        calls = sum(r["projection_calls"] for r in rs)
        rate = sum(r["projection_successes"] for r in rs) / calls if calls else None
        row = {
            "scene": scene,
            "planner": label,
            "trials": len(rs),
            "success": count(rs, "initial_plan_success"),
            "initial_planning_time_s": describe(values(rs, "initial_planning_time_s")),
            "contact_pos_error_m": describe(values(solved, "max_contact_pos_error_m")),
            "contact_rot_error_rad": describe(values(solved, "max_contact_rot_error_rad")),
            "projection_success_rate": rate,
            "paper": ref,
        }
        summary.append(row)
        t = row["initial_planning_time_s"]
        rows.append(
            [
                scene,
                PLANNER_LABELS[label].display,
                fmt_count(row["success"]),
                fmt_count(ref.get("success")),
                fmt_ms(t),
                fmt_ms(ref.get("initial_planning_time_s")),
                fmt_stat(t, "median"),
                fmt_stat(t, "p95"),
                fmt_ms(row["contact_pos_error_m"], 5),
                fmt_ms(ref.get("contact_pos_error_m"), 5),
                fmt_ms(row["contact_rot_error_rad"], 4),
                fmt_ms(ref.get("contact_rot_error_rad"), 4),
                fmt_value(rate),
                fmt_value(ref.get("projection_success_rate"), 2),
            ]
        )
    table = markdown(
        [
            "scene",
            "planner",
            "success",
            "paper",
            "initial plan (s)",
            "paper",
            "median (s)",
            "p95 (s)",
            "contact pos. error (m)",
            "paper",
            "contact rot. error (rad)",
            "paper",
            "planner projection success",
            "paper",
        ],
        rows,
    )
    prow = []
    for p in projections:
        ref = paper.PROJECTION_ATTEMPTS.get(p["scene"]) if p["projector"] == "handshake" else None
        cells = [p["scene"], p["projector"], str(p["samples"])]
        for reason in REASONS:
            ours = p[reason] / p["samples"]
            theirs = ref[reason] / ref["attempts"] if ref and reason in ref else None
            cells += [fmt_value(ours), fmt_value(theirs)]
        prow.append(cells)
    if prow:
        header = ["scene", "projector", "attempts"]
        for reason in REASONS:
            header += [reason.replace("_", " "), "paper"]
        table += (
            "\n\nProjection attempts by outcome (share of attempts; the paper's from collecting "
            "5,000 positives, its sampler is the one `handshake` uses here):\n\n"
            + markdown(header, prow)
        )
    scenes = [k[0] for k in by_scene]
    plot_fns = {
        "planning_time.png": partial(
            plots.times_figure,
            {s: values(by_scene[(s,)], "initial_planning_time_s") for s in scenes},
            "Constraint-RRTConnect initial planning time",
            {s: _paper_mean(s, "initial_planning_time_s") for s in scenes},
        ),
        "success.png": partial(
            plots.success_figure,
            scenes,
            [row["success"] for row in summary if row["planner"] == "crrtc"],
            [paper.ANALYTICAL_50.get(s, {}).get("success") for s in scenes],
            "Constraint-RRTConnect plan success",
        ),
        "residual_pos.png": partial(
            plots.histogram_figure,
            {s: values(by_scene[(s,)], "max_contact_pos_error_m") for s in scenes},
            "largest contact position error along the path [m]",
            "contact position residuals",
            paper={s: _paper_mean(s, "contact_pos_error_m") for s in scenes},
        ),
        "residual_rot.png": partial(
            plots.histogram_figure,
            {s: values(by_scene[(s,)], "max_contact_rot_error_rad") for s in scenes},
            "largest contact orientation error along the path [rad]",
            "contact orientation residuals",
            paper={s: _paper_mean(s, "contact_rot_error_rad") for s in scenes},
        ),
    }
    return Outcome(records, summary, table, plot_fns, {"projections": projections})


EXPERIMENT = Experiment(
    "analytical_50",
    "§V-A: analytical Constraint-RRTConnect",
    50,
    add_arguments,
    run,
)
main = main_of(EXPERIMENT)

if __name__ == "__main__":
    raise SystemExit(main())
