"""Bed bathing from random initial arm poses: optimised against random next poses on the same
trials (`planners.bathing.bathe`).

    m4c eval bathing --trials 20 --out results/bathing
    python -m eval.experiments.bathing --trials 20 --scenes supine --out results/bathing

Trial ``i`` of every (task, method) starts from the arm pose drawn with seed ``SEED + i`` (the
holder's valid goals on the scene with the wiper at rest, `planners.goals.sample_goal`) and runs
with seed ``SEED + i`` (as ``m4c bathe --scene S --start-seed SEED+i --seed SEED+i
--next-pose M``): the optimised and the random next pose start from the same pose with the same
disturbance. ``--scenes`` names the bathing tasks (``urdf/bathing``: supine, seated).

Per task and method: the coverage reached, the trials reaching ``--coverage``, the
repositionings and rounds (median), simulated and wall time, the real-time factor, planning
time, the peak pad and grasp forces, the share of the pad's contact time inside the band, and
the failures by reason; then, trial by trial, whether the optimised next pose needed fewer
repositionings than the random one. The original Manip4Care published no bathing numbers, so
there is nothing to set beside ours. The plot: the median coverage after each round.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from eval import arguments as arg
from eval.experiments.frame import Context, Experiment, Outcome, main_of
from eval.experiments.tables import NA, describe, groups, markdown, values

METHODS = ("optimised", "random")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    p.add_argument("--coverage", type=float, default=0.95, help="a trial's coverage goal")
    p.add_argument("--rounds", type=arg.positive_int, default=10, help="rounds of wiping at most")
    p.add_argument(
        "--candidates", type=arg.positive_int, default=50, help="arm poses drawn per choice"
    )
    p.add_argument("--disturbance", default="tremor", help="acting through every trial")


@dataclass(frozen=True)
class BathingTrial:
    """One trial: the task, the method, its index and seed, the options."""

    index: int
    task: str
    method: str
    seed: int
    coverage: float
    rounds: int
    candidates: int
    disturbance: str


def run_bathing_trial(t: BathingTrial) -> dict[str, Any]:
    """Run one trial; its record (a trial that cannot start says why)."""
    from planners.bathing import BathingOptions, NextPoseOptions, bathe, random_start
    from toolkit import ToolkitError
    from toolkit.bathing import load_bathing_task

    task = load_bathing_task(t.task)
    record: dict[str, Any] = {
        "index": t.index,
        "scene": t.task,
        "method": t.method,
        "seed": t.seed,
    }
    try:
        start = random_start(task, np.random.default_rng(t.seed))
        options = BathingOptions(
            coverage=t.coverage,
            rounds=t.rounds,
            next_pose=t.method,
            next_pose_options=NextPoseOptions(candidates=t.candidates),
            disturbance=t.disturbance,
        )
        r = bathe(task, start, options, seed=t.seed)
    except ToolkitError as exc:
        return record | {"success": False, "reason": f"cannot start: {exc}", "failure": "start"}
    wiping = [k.wiping for k in r.rounds]
    return record | {
        "start": start.tolist(),
        "success": r.success,
        "reason": r.reason,
        "failure": failure_kind(r.reason),
        "coverage": r.coverage,
        "coverage_by_region": r.coverage_by_region,
        "coverage_after_round": [k.coverage for k in r.rounds],
        "rounds": len(r.rounds),
        "repositionings": r.repositionings,
        "targets": r.targets,
        "simulated_s": r.simulated_s,
        "wall_time_s": r.wall_s,
        "real_time_factor": r.real_time_factor,
        "planning_time_s": r.planning_s,
        "peak_pad_force_n": r.peak_pad_force_n,
        "peak_grasp_force_n": r.peak_grasp_force_n,
        "grasp_force_limit_n": r.grasp_force_limit_n,
        "contact_s": r.contact_s,
        "in_band_s": r.in_band_s,
        "in_band_share": r.in_band_s / r.contact_s if r.contact_s > 0 else None,
        "over_band": r.peak_pad_force_n > r.band_n[1],
        "wiping_violations": sum(bool(w.violation or w.wiper_collision) for w in wiping),
    }


def failure_kind(reason: str) -> str:
    """A trial's reason as a category for the table ("" on success)."""
    if not reason:
        return ""
    for pattern, kind in (
        (r"^coverage", "coverage short after the last round"),
        (r"no chosen pose exposes", "no pose exposes what is left"),
        (r"reached none", "holder reached no chosen pose"),
        (r"wiping", "wiping stopped"),
        (r"repositioning", "repositioning unsafe"),
    ):
        if re.search(pattern, reason):
            return kind
    return "other"


def _median(rows: list[dict[str, Any]], key: str, digits: int = 2) -> str:
    d = describe(values(rows, key))
    return NA if d is None else f"{d['median']:.{digits}f}"


def _max(rows: list[dict[str, Any]], key: str, digits: int = 1) -> str:
    d = describe(values(rows, key))
    return NA if d is None else f"{d['max']:.{digits}f}"


def summarize(records: list[dict[str, Any]], goal: float) -> list[dict[str, Any]]:
    """One row per task and method."""
    rows = []
    for (task, method), rs in groups(records, "scene", "method").items():
        reached = [r for r in rs if r.get("coverage", 0.0) >= goal - 1e-12]
        failures: dict[str, int] = {}
        for r in rs:
            if r.get("failure"):
                failures[r["failure"]] = failures.get(r["failure"], 0) + 1
        rows.append(
            {
                "scene": task,
                "method": method,
                "trials": len(rs),
                "reached_goal": len(reached),
                "success": sum(bool(r.get("success")) for r in rs),
                "coverage": describe(values(rs, "coverage")),
                "repositionings": describe(values(rs, "repositionings")),
                "repositionings_to_goal": describe(values(reached, "repositionings")),
                "rounds": describe(values(rs, "rounds")),
                "simulated_s": describe(values(rs, "simulated_s")),
                "wall_time_s": describe(values(rs, "wall_time_s")),
                "real_time_factor": describe(values(rs, "real_time_factor")),
                "planning_time_s": describe(values(rs, "planning_time_s")),
                "peak_pad_force_n": describe(values(rs, "peak_pad_force_n")),
                "peak_grasp_force_n": describe(values(rs, "peak_grasp_force_n")),
                "in_band_share": describe(values(rs, "in_band_share")),
                "over_band": sum(bool(r.get("over_band")) for r in rs),
                "wiping_violations": sum(r.get("wiping_violations", 0) for r in rs),
                "failures": failures,
                "_records": rs,
            }
        )
    return rows


def paired(records: list[dict[str, Any]], goal: float) -> list[dict[str, Any]]:
    """Per task, trial by trial: the optimised and the random method's repositionings."""
    out = []
    by = groups(records, "scene", "index")
    per_task: dict[str, dict[str, int]] = {}
    for (task, _), rs in by.items():
        m = {r["method"]: r for r in rs if "repositionings" in r}
        if set(METHODS) <= set(m):
            o, r = m["optimised"], m["random"]
            c = per_task.setdefault(task, {"fewer": 0, "same": 0, "more": 0, "pairs": 0})
            key, other = _rank(o, goal), _rank(r, goal)
            c["fewer" if key < other else "same" if key == other else "more"] += 1
            c["pairs"] += 1
    for task, c in per_task.items():
        out.append({"scene": task, **c})
    return out


def _rank(r: dict[str, Any], goal: float) -> tuple:
    """A trial's rank, better first: reaching the coverage goal, then fewer repositionings to
    it; short of it, more coverage."""
    if r["coverage"] >= goal - 1e-12:
        return (0, r["repositionings"], 0.0)
    return (1, 0, -r["coverage"])


def table(rows: list[dict[str, Any]], pairs: list[dict[str, Any]], goal: float) -> str:
    header = [
        "task", "next pose", f"coverage >= {goal:g}", "coverage (median, min)",
        "repositionings (median)", "repositionings to the goal (median)", "rounds (median)",
        "simulated (s)", "wall (s)", "real time x", "planning (s)", "peak pad force (N)",
        "pad contact in band", "peak grasp force (N)", "failures",
    ]  # fmt: skip
    body = []
    for row in rows:
        rs = row["_records"]
        cov = row["coverage"]
        fails = "; ".join(f"{k}: {v}" for k, v in sorted(row["failures"].items())) or "none"
        body.append(
            [
                row["scene"],
                row["method"],
                f"{row['reached_goal']}/{row['trials']}",
                NA if cov is None else f"{cov['median']:.2f}, {cov['min']:.2f}",
                _median(rs, "repositionings", 1),
                NA
                if row["repositionings_to_goal"] is None
                else f"{row['repositionings_to_goal']['median']:.1f}",
                _median(rs, "rounds", 1),
                _median(rs, "simulated_s", 0),
                _median(rs, "wall_time_s", 0),
                _median(rs, "real_time_factor", 1),
                _median(rs, "planning_time_s", 1),
                _max(rs, "peak_pad_force_n"),
                _median(rs, "in_band_share", 2),
                _max(rs, "peak_grasp_force_n", 0),
                fails,
            ]
        )
    text = markdown(header, body)
    text += (
        "\n\nMedians over the trials (simulated, wall and planning time, the real-time factor, "
        "the share of the pad's contact time with its force in the band); the forces are the "
        "largest of any step of any trial. The original Manip4Care published no bathing "
        "numbers: no paper column."
    )
    if pairs:
        text += "\n\n" + markdown(
            ["task", "pairs", "optimised fewer", "the same", "optimised more"],
            [[p["scene"], p["pairs"], p["fewer"], p["same"], p["more"]] for p in pairs],
        )
        text += (
            "\n\nTrial by trial, the same start and seed: the optimised next pose counts as "
            "needing fewer repositionings where it reached the goal and the random one did not, "
            "or both did and it needed fewer; where neither did, where it covered more."
        )
    return text


def coverage_figure(records: list[dict[str, Any]], rounds: int) -> Any:
    """The median coverage after each round, per task and method (a trial that stopped keeps its
    last coverage)."""
    from eval.experiments.plots import _figure

    fig = _figure(6.5, 3.6)
    ax = fig.add_subplot()
    for i, ((task, method), rs) in enumerate(groups(records, "scene", "method").items()):
        curves = [r["coverage_after_round"] for r in rs if r.get("coverage_after_round")]
        if not curves:
            continue
        n = max(len(c) for c in curves)
        padded = np.array([c + [c[-1]] * (n - len(c)) for c in curves])
        ax.plot(
            range(n), np.median(padded, axis=0), "-o" if method == "optimised" else "--s",
            color=f"C{i // 2}", ms=4, label=f"{task}, {method}",
        )  # fmt: skip
    ax.set_xlabel("round (repositionings before it)")
    ax.set_ylabel("coverage (median over trials)")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlim(-0.2, max(1, rounds - 1) + 0.2)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def run(ctx: Context) -> Outcome:
    from toolkit import ArgumentError
    from toolkit.bathing import load_bathing_task
    from toolkit.execution_spec import disturbance_components

    a = ctx.args
    if not 0.0 < a.coverage <= 1.0:
        raise ArgumentError("--coverage", f"must be a share in (0, 1], got {a.coverage}")
    disturbance_components(a.disturbance)
    for task in a.scenes:
        load_bathing_task(task)  # an unknown task is refused before any trial
    trials = [
        BathingTrial(i, task, m, a.seed + i, a.coverage, a.rounds, a.candidates, a.disturbance)
        for task in a.scenes
        for i in range(a.trials)
        for m in a.methods
    ]
    records = ctx.map(run_bathing_trial, trials, desc="bathing")
    rows = summarize(records, a.coverage)
    pairs = paired(records, a.coverage)
    text = table(rows, pairs, a.coverage)
    for row in rows:
        del row["_records"]
    plots = {"coverage_per_round.png": lambda: coverage_figure(records, a.rounds)}
    return Outcome(records, rows, text, plots, {"paired": pairs})


EXPERIMENT = Experiment(
    "bathing",
    "Bed bathing from random initial arm poses, optimised against random next poses",
    20,
    add_arguments,
    run,
    trials_are="trials per task and method",
)

main = main_of(EXPERIMENT)

if __name__ == "__main__":
    raise SystemExit(main())
