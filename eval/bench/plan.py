"""Planning benchmark: success, initial planning time and projection statistics per variant.

    python -m eval.bench.plan --scene supine --trials 50
    python -m eval.bench.plan --scene all --trials 10 --variants all --json bench.json
    python -m eval.bench.plan --scene all --trials 50 --edge-check both
    python -m eval.bench.plan --scene SCENE.toml --trials 50 --lattice both
    python -m eval.bench.plan --vs-ompl --trials 50    # ours against OMPL's Atlas RRTConnect

Each trial plans from the scene's rest pose to a goal drawn by `planners.sample_goal` with the
trial's own seed, so every variant sees the same queries. Projection statistics come from random
samples drawn the way each projector is used: the paper's sampler (uniform robot angles, the arm at
rest) for ``handshake`` and ``dls``, uniform arm angles for ``analytic``. ``--edge-check both`` runs
every crrtc variant with each of `planners.crrtc.EDGE_CHECKS` (one-state or batched chart edge
checks), one after the other in this process, on the same queries; ``--lattice both`` likewise
runs them with and without the lattice stage of chart steering (`planners.lattice`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from eval.output import check_output_path, write_atomic
from planners import CRRTConnectOptions, PlanResult, plan, sample_goal
from planners.crrtc import EDGE_CHECKS
from toolkit import PROJECTOR_NAMES, CoupledSystem
from toolkit.batched_validity import batched_validity
from toolkit.errors import ToolkitError
from toolkit.projectors.base import FAILURE_REASONS


@dataclass(frozen=True)
class Variant:
    """One planner configuration."""

    planner: str
    space: str
    projector: str
    sampler: str = "human"
    edge_check: str = "single"
    lattice: bool = True  # crrtc's lattice stage (chart steering only)

    @property
    def label(self) -> str:
        extra = "" if self.sampler == "human" else f"/{self.sampler}-sampler"
        extra += "" if self.edge_check == "single" else f"/{self.edge_check}-edges"
        extra += "" if self.lattice or self.space != "chart" else "/no-lattice"
        return f"{self.planner}/{self.space}/{self.projector}{extra}"

    def plan(
        self,
        system: CoupledSystem,
        start: np.ndarray,
        goal: np.ndarray,
        time_limit_s: float,
        seed: int,
    ) -> PlanResult:
        """`planners.plan` of one query in this configuration."""
        options = (
            CRRTConnectOptions(
                sampler=self.sampler,
                edge_check=self.edge_check,
                lattice_after_iterations=(
                    CRRTConnectOptions.lattice_after_iterations if self.lattice else None
                ),
            )
            if self.planner == "crrtc"
            else None
        )
        return plan(
            system,
            start,
            goal,
            planner=self.planner,
            space=self.space,
            projector=self.projector,
            time_limit_s=time_limit_s,
            seed=seed,
            options=options,
        )


DEFAULT_VARIANTS = (Variant("crrtc", "chart", "analytic"),)
GOAL_SEED = 1000  # the variants' first goal seed
GOAL_SEED_VS_OMPL = 7000  # --vs-ompl's and --profile's (the README's comparison)
ALL_VARIANTS = (
    Variant("crrtc", "chart", "analytic"),
    Variant("crrtc", "chart", "analytic", sampler="robot"),
    Variant("crrtc", "joint", "handshake", sampler="robot"),
    Variant("crrtc", "joint", "dls", sampler="robot"),
    Variant("RRTConnect", "atlas", "dls"),
    Variant("RRTConnect", "tangent_bundle", "dls"),
    Variant("RRTConnect", "projected", "dls"),
    Variant("RRT", "projected", "dls"),
)


def projection_stats(system: CoupledSystem, name: str, samples: int, seed: int) -> dict:
    """Success rates, failures by reason and median time of one projector on random samples.

    ``valid + state_invalid + not_converged + unreachable + robot_limits == samples``: a
    projection either succeeds and passes (``valid``) or fails the validity test
    (``state_invalid``), or fails for one of `toolkit.projectors.base.FAILURE_REASONS`.
    """
    rng = np.random.default_rng(seed)
    m = system.model
    rest = system.rest_state()
    projector = system.projector(name)
    times = []
    counts = dict.fromkeys(("valid", "state_invalid", *FAILURE_REASONS), 0)
    for _ in range(samples):
        x = rest.copy()
        if name == "analytic":
            x[6:] = rng.uniform(m.x_lower[6:], m.x_upper[6:])
        else:
            x[:6] = rng.uniform(m.x_lower[:6], m.x_upper[:6])
        t = time.perf_counter()
        r = projector.project(x)
        times.append(time.perf_counter() - t)
        if not r.success:
            counts[r.reason] += 1
        else:
            counts["valid" if system.validity.is_valid(r.x) else "state_invalid"] += 1
    return {
        "projector": name,
        "samples": samples,
        "converged_rate": (counts["valid"] + counts["state_invalid"]) / samples,
        "valid_rate": counts["valid"] / samples,
        **counts,
        "median_time_us": float(np.median(times) * 1e6),
    }


def run_variant(
    system: CoupledSystem,
    variant: Variant,
    trials: int,
    time_limit_s: float,
    goal_seed: int,
    progress: bool,
    max_failures: int | None = None,
    seed_offset: int = 0,
) -> dict:
    """Plan ``trials`` queries with one variant; return its summary row.

    Trial ``i`` plans to goal seed ``goal_seed + i`` with planner seed ``seed_offset + i``; the
    row's ``unsolved_queries`` lists the ``i`` of the unsolved ones. With ``max_failures``, stop
    after that many unsolved queries plus one; ``trials`` in the row is then the number of
    queries planned.
    """
    start = system.rest_state()
    times, ok, calls, succ, pos, rot, unsolved = [], 0, 0, 0, [], [], []
    for i in tqdm(
        range(trials),
        desc=f"{system.scene.name} {variant.label}",
        disable=not progress,
        file=sys.stderr,
        leave=False,
    ):
        goal = sample_goal(system, np.random.default_rng(goal_seed + i))
        r = variant.plan(system, start, goal, time_limit_s, seed_offset + i)
        times.append(r.planning_time_s)
        ok += r.success
        if not r.success:
            unsolved.append(i)
        calls += r.projection_calls
        succ += r.projection_successes
        if r.success:
            pos.append(r.max_contact_pos_error_m)
            rot.append(r.max_contact_rot_error_rad)
        if max_failures is not None and len(times) - ok > max_failures:
            break
    return {
        "scene": system.scene.name,
        "variant": variant.label,
        "trials": len(times),
        "success": ok,
        "median_time_s": float(np.median(times)),
        "p95_time_s": float(np.percentile(times, 95)),
        "mean_time_s": float(np.mean(times)),
        "planner_projection_success_rate": succ / calls if calls else float("nan"),
        "max_contact_pos_error_m": float(max(pos)) if pos else float("nan"),
        "max_contact_rot_error_rad": float(max(rot)) if rot else float("nan"),
        "unsolved_queries": unsolved,
        "times_s": times,  # per trial, in order
    }


OMPL_PEER = Variant("RRTConnect", "atlas", "dls")  # the strongest peer we measured


def vs_ompl(
    system: CoupledSystem, trials: int, goal_seed: int, time_limit_s: float, progress: bool
) -> dict:
    """Our default planner and OMPL's RRTConnect on its Atlas space (DLS projector) on the same
    queries (rest pose to goal seed ``goal_seed + i``, planner seed ``i``), alternating which
    runs first, in this process; one row with both sides' successes, medians and the ratio.

    Medians are over every query, an unsolved one at the time it took (its limit, at most)."""
    start = system.rest_state()
    times: dict[str, list[float]] = {"ours": [], "ompl": []}
    solved: dict[str, list[bool]] = {"ours": [], "ompl": []}
    for i in tqdm(
        range(trials), desc=f"{system.scene.name} vs OMPL", disable=not progress, file=sys.stderr
    ):
        goal = sample_goal(system, np.random.default_rng(goal_seed + i))
        order = ("ours", "ompl") if i % 2 == 0 else ("ompl", "ours")
        for who in order:
            v = DEFAULT_VARIANTS[0] if who == "ours" else OMPL_PEER
            r = v.plan(system, start, goal, time_limit_s, i)
            times[who].append(r.planning_time_s)
            solved[who].append(bool(r.success))
    both = [a and b for a, b in zip(solved["ours"], solved["ompl"], strict=True)]
    row = {
        "scene": system.scene.name,
        "trials": trials,
        "goal_seeds": [goal_seed, goal_seed + trials - 1],
    }
    for who in ("ours", "ompl"):
        t = np.array(times[who])
        row[who] = {
            "variant": (DEFAULT_VARIANTS[0] if who == "ours" else OMPL_PEER).label,
            "solved": int(sum(solved[who])),
            "median_s": float(np.median(t)),
            "p95_s": float(np.percentile(t, 95)),
            "median_both_solved_s": float(np.median(t[both])) if any(both) else float("nan"),
            "times_s": t.tolist(),
            "solved_each": solved[who],
        }
    row["ratio_of_medians"] = row["ompl"]["median_s"] / row["ours"]["median_s"]
    return row


# where the default planner's time goes: (what, module path ending, function name)
PROFILED = (
    ("plan, in all", "planners/plan.py", "plan"),
    ("chart steering", "planners/crrtc.py", "_steer_chart"),
    ("the robot's IK for the arm (analytic projector)", "projectors/analytic.py", "robot_for_arm"),
    ("validity tests", "toolkit/validity.py", "is_valid"),
    ("of them: collision test", "toolkit/model.py", "first_collision"),
    ("certification of the returned path", "planners/result.py", "certify_path"),
    ("goal alternatives (other postures)", "planners/plan.py", "goal_alternatives"),
)


def profile(system: CoupledSystem, trials: int, goal_seed: int, time_limit_s: float) -> dict:
    """cProfile of the default planner over ``trials`` queries: the cumulative time of each of
    `PROFILED` and its share of planning (the profiler's overhead included)."""
    import cProfile
    import pstats

    start = system.rest_state()
    goals = [sample_goal(system, np.random.default_rng(goal_seed + i)) for i in range(trials)]
    plan(system, start, goals[0], seed=0, time_limit_s=time_limit_s)  # warm, outside the clock
    prof = cProfile.Profile()
    prof.enable()
    for i, goal in enumerate(goals):
        plan(system, start, goal, seed=i, time_limit_s=time_limit_s)
    prof.disable()
    stats = pstats.Stats(prof).stats  # (file, line, name) -> (cc, nc, tottime, cumtime, callers)
    cum: dict[str, float] = {}
    for what, path, name in PROFILED:
        # the outermost of same-named functions of one module (a memo around the test)
        cum[what] = max(
            (
                v[3]
                for (file, _, func), v in stats.items()
                if func == name and file.replace("\\", "/").endswith(path)
            ),
            default=0.0,
        )
    total = cum["plan, in all"]
    return {
        "scene": system.scene.name,
        "trials": trials,
        "total_s": total,
        "functions": [
            {"what": w, "s": t, "share": t / total if total else 0.0} for w, t in cum.items()
        ],
    }


def format_profile(rows: list[dict]) -> str:
    lines = ["| where the time goes | " + " | ".join(r["scene"] for r in rows) + " |"]
    lines.append("|---|" + "---|" * len(rows))
    for k, (what, _, _) in enumerate(PROFILED):
        cells = [f"{100 * r['functions'][k]['share']:.0f} %" for r in rows]
        lines.append(f"| {what} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_vs_ompl(rows: list[dict], time_limit_s: float) -> str:
    """The comparison as a Markdown table."""
    from eval.provenance import version_text

    lines = [
        "| scene | ours: solved, median, p95 | OMPL Atlas RRTConnect: solved, median, p95 | "
        "ratio of medians |",
        "|---|---|---|---|",
    ]
    for r in rows:
        o, p = r["ours"], r["ompl"]
        lines.append(
            f"| {r['scene']} | {o['solved']}/{r['trials']}, {o['median_s'] * 1e3:.0f} ms, "
            f"{o['p95_s'] * 1e3:.0f} ms | {p['solved']}/{r['trials']}, "
            f"{p['median_s'] * 1e3:.0f} ms, {p['p95_s'] * 1e3:.0f} ms | "
            f"{r['ratio_of_medians']:.1f}x |"
        )
    seeds = rows[0]["goal_seeds"] if rows else [0, 0]
    lines.append(
        f"\nGoals `sample_goal` seeds {seeds[0]}-{seeds[1]} from the rest pose, {time_limit_s:g} s "
        f"limit, the two planners alternating in one run; medians over every query. "
        f"m4c {version_text()}, Python {platform.python_version()}, {platform.machine()}, "
        f"{os.cpu_count()} CPUs."
    )
    return "\n".join(lines)


def format_table(rows: list[dict], proj: list[dict]) -> str:
    """The benchmark as two plain-text tables."""
    head = (
        f"{'scene':7} {'variant':44} {'success':>9} {'median s':>9} {'p95 s':>8} "
        f"{'proj ok':>8} {'max pos m':>10} {'max rot rad':>11}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['scene']:7} {r['variant']:44} {r['success']:>4}/{r['trials']:<4} "
            f"{r['median_time_s']:9.3f} {r['p95_time_s']:8.3f} "
            f"{r['planner_projection_success_rate']:8.3f} {r['max_contact_pos_error_m']:10.1e} "
            f"{r['max_contact_rot_error_rad']:11.1e}"
        )
    for r in rows:
        if r.get("unsolved_queries"):
            lines.append(
                f"unsolved ({r['scene']} {r['variant']}): trials {r['unsolved_queries']} "
                "(trial i: goal seed --goal-seed + i)"
            )
    lines.append("")
    head2 = (
        f"{'scene':7} {'projector':10} {'samples':>8} {'converged':>10} {'valid':>7} "
        f"{'median us':>10}"
    )
    lines += [head2, "-" * len(head2)]
    for p in proj:
        lines.append(
            f"{p['scene']:7} {p['projector']:10} {p['samples']:8d} "
            f"{p['converged_rate']:10.3f} {p['valid_rate']:7.3f} "
            f"{p['median_time_us']:10.1f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="all", help="supine, seated, a TOML path, or all")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--variants", choices=("default", "all"), default="default")
    ap.add_argument("--time-limit", type=float, default=10.0, help="per query [s]")
    ap.add_argument(
        "--goal-seed",
        type=int,
        help=f"goal i uses seed goal_seed + i (default {GOAL_SEED}; with --vs-ompl or "
        f"--profile, {GOAL_SEED_VS_OMPL})",
    )
    ap.add_argument(
        "--seed-offset", type=int, default=0, help="trial i plans with planner seed offset + i"
    )
    ap.add_argument("--projection-samples", type=int, default=1000)
    ap.add_argument("--json", help="also write the results to this JSON file")
    ap.add_argument(
        "--edge-check",
        choices=(*EDGE_CHECKS, "both"),
        default="single",
        help="crrtc's chart edge checks: one-state, batched, or both (every crrtc variant twice)",
    )
    ap.add_argument(
        "--lattice",
        choices=("on", "off", "both"),
        default="on",
        help="crrtc's lattice stage for chart steering (planners.lattice): on (default), off, or "
        "both (every chart variant twice)",
    )
    ap.add_argument(
        "--vs-ompl",
        action="store_true",
        help="only the comparison of our default planner with OMPL's Atlas RRTConnect on the "
        "same queries (default goal seeds 7000 on, as in the README), as a Markdown table",
    )
    ap.add_argument(
        "--profile",
        action="store_true",
        help="only profile the default planner on the queries (cProfile): the share of planning "
        "time in steering, IK, validity, collision and certification",
    )
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error("--trials must be at least 1")
    if args.json:
        try:
            check_output_path(args.json, "--json")
        except ToolkitError as exc:
            ap.error(str(exc))
    scenes = ["supine", "seated"] if args.scene == "all" else [args.scene]
    if args.profile:
        goal_seed = GOAL_SEED_VS_OMPL if args.goal_seed is None else args.goal_seed
        rows = [profile(CoupledSystem(n), args.trials, goal_seed, args.time_limit) for n in scenes]
        print(format_profile(rows))
        if args.json:
            write_atomic(
                args.json,
                json.dumps(
                    {"profile": rows, "args": {**vars(args), "goal_seed": goal_seed}}, indent=2
                ),
            )
        return 0
    if args.vs_ompl:
        goal_seed = GOAL_SEED_VS_OMPL if args.goal_seed is None else args.goal_seed
        rows = [
            vs_ompl(CoupledSystem(n), args.trials, goal_seed, args.time_limit, not args.no_progress)
            for n in scenes
        ]
        print(format_vs_ompl(rows, args.time_limit))
        if args.json:
            out = {"vs_ompl": rows, "args": {**vars(args), "goal_seed": goal_seed}}
            write_atomic(args.json, json.dumps(out, indent=2), "--json")
        return 0
    goal_seed = GOAL_SEED if args.goal_seed is None else args.goal_seed
    variants = DEFAULT_VARIANTS if args.variants == "default" else ALL_VARIANTS
    checks = EDGE_CHECKS if args.edge_check == "both" else (args.edge_check,)
    variants = tuple(
        dataclasses.replace(v, edge_check=c) if v.planner == "crrtc" else v
        for v in variants
        for c in (checks if v.planner == "crrtc" else checks[:1])
    )
    lattices = {"on": (True,), "off": (False,), "both": (True, False)}[args.lattice]
    variants = tuple(
        dataclasses.replace(v, lattice=on)
        for v in variants
        for on in (lattices if v.space == "chart" else (True,))
    )
    rows, proj = [], []
    for name in scenes:
        system = CoupledSystem(name)
        if "batched" in checks:  # built (or loaded) before the clock runs, as in a long session
            batched_validity(system)
        for v in variants:
            rows.append(
                run_variant(
                    system,
                    v,
                    args.trials,
                    args.time_limit,
                    goal_seed,
                    not args.no_progress,
                    seed_offset=args.seed_offset,
                )
            )
        for p in PROJECTOR_NAMES:
            proj.append(
                {
                    "scene": system.scene.name,
                    **projection_stats(system, p, args.projection_samples, goal_seed),
                }
            )
    print(format_table(rows, proj))
    if args.json:
        out = {"plans": rows, "projections": proj, "args": {**vars(args), "goal_seed": goal_seed}}
        write_atomic(args.json, json.dumps(out, indent=2), "--json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
