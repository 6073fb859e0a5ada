"""Soak: many plans on both built-in scenes, every returned path judged by an independent check.

    python -m eval.soak --plans 1000 --out soak.json

The scenes take turns (by default supine, then seated): the ``k``-th plan on a scene has its goal
drawn by `planners.sample_goal` from seed ``5000 + k`` (supine) or ``6000 + k`` (seated), and the
default planner (`planners.plan`, planner seed ``k``) plans to it from the scene's rest pose.

`IndependentCheck` judges every waypoint of every returned (densified) path without the project's
validity code: plain Pinocchio and coal on the file `toolkit.export_urdf` writes, the tolerances
read from the scene's TOML file, and its own pair list: every pair of links except a link and its
parent or child (links fixed to one another count as one), and every obstacle against every moving
link. It reports joint limits (the arm's range of motion is in the URDF limits), the grasp frames'
agreement, the step between waypoints, and collisions nearer than ``collision_margin_m`` (touching
included): robot against itself, robot against the arm, either against an obstacle.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time
import tomllib
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from eval.output import check_output_path, write_atomic
from planners import plan, sample_goal
from toolkit import (
    BUILTIN_SCENES,
    JOINT_NAMES,
    CoupledSystem,
    SceneError,
    ToolkitError,
    export_urdf,
    load_scene,
)
from toolkit.scene import builtin_scene_path

GOAL_SEED_BASE: dict[str, int] = {"supine": 5000, "seated": 6000}
CHECK_REASONS: tuple[str, ...] = (
    "bad_path",  # not an (n, 10) array of finite numbers
    "joint_limits",  # a joint outside its URDF limits (robot limits, the arm's range of motion)
    "contact",  # the grasp frames apart by more than the scene's contact tolerances
    "step",  # a joint moves more than the scene's max_step_rad between two waypoints
    "robot_self_collision",  # two robot links nearer than the collision margin
    "robot_arm_collision",  # a robot link and the person's arm
    "arm_self_collision",  # the arm's two segments (never checked: they are adjacent)
    "obstacle_collision",  # a moving link and the body, the furniture or the robot's mount
)
RSS_EVERY = 100  # plans between two peak-RSS readings
STEP_SLACK_RAD = 1e-9  # rounding allowed above max_step_rad (the densified steps sit just below)


@dataclass(frozen=True)
class Finding:
    """The first waypoint of a path that fails one test, and what failed there."""

    reason: str
    waypoint: int
    detail: str


@dataclass(frozen=True)
class PathVerdict:
    """The independent check of one path.

    Attributes:
        ok: True when no test failed at any waypoint.
        waypoints: Waypoints checked.
        findings: One per failing test (its first waypoint), in `CHECK_REASONS` order.
        max_contact_pos_m, max_contact_rot_rad: Worst grasp-frame disagreement [m, rad].
        max_step_rad: Largest change of any joint between consecutive waypoints [rad].
    """

    ok: bool
    waypoints: int
    findings: tuple[Finding, ...]
    max_contact_pos_m: float = float("nan")
    max_contact_rot_rad: float = float("nan")
    max_step_rad: float = float("nan")


def _scene_file(scene: str | Path) -> Path:
    return builtin_scene_path(str(scene)) if str(scene) in BUILTIN_SCENES else Path(scene)


def _category(a: str, b: str) -> str:
    """The finding of a colliding pair of links (URDF names as `export_urdf` writes them)."""
    if a.startswith("obstacle_") or b.startswith("obstacle_"):
        return "obstacle_collision"
    human = a.startswith("human_") + b.startswith("human_")
    return ("robot_self_collision", "robot_arm_collision", "arm_self_collision")[human]


class IndependentCheck:
    """Every-waypoint check of a path with plain Pinocchio and coal on the exported URDF.

    Attributes:
        urdf_path: The exported file the check reads.
        tolerances: ``contact_pos_m``, ``contact_rot_rad``, ``max_step_rad``,
            ``collision_margin_m``, as the scene's TOML file gives them.
        pairs: The checked pairs, as (link, link) names, in the geometry model's pair order.
    """

    def __init__(self, scene: str | Path, joint_names: Sequence[str] = JOINT_NAMES) -> None:
        source = _scene_file(scene)
        try:
            with source.open("rb") as f:
                toml = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise SceneError(f"cannot read the scene file: {exc}", source=str(source)) from exc
        table = toml.get("tolerances", {})
        keys = ("contact_pos_m", "contact_rot_rad", "max_step_rad", "collision_margin_m")
        missing = [k for k in keys if k not in table]
        if missing:
            raise SceneError(f"missing {', '.join(missing)}", key="tolerances", source=str(source))
        self.tolerances = {k: float(table[k]) for k in keys}
        self._dir = tempfile.TemporaryDirectory(prefix="m4c_soak_")
        self.urdf_path = export_urdf(load_scene(source), Path(self._dir.name) / "system.urdf")
        model = pin.buildModelFromUrdf(str(self.urdf_path))
        self.model, self.data = model, model.createData()
        ids = [model.getJointId(n) for n in joint_names]
        if model.nq != len(joint_names) or any(j >= model.njoints for j in ids):
            raise SceneError(f"the URDF's joints are not {list(joint_names)}", source=str(source))
        self._q_index = np.array([model.joints[j].idx_q for j in ids])
        self._joint_of_q = {model.joints[j].idx_q: model.names[j] for j in range(1, model.njoints)}
        self._frames = tuple(model.getFrameId(n) for n in ("grasp_robot", "grasp_human"))
        if max(self._frames) >= model.nframes:
            raise SceneError("the URDF has no grasp_robot or grasp_human frame", source=str(source))
        obstacles = {f"obstacle_{o['name']}" for o in toml.get("obstacles", [])}
        self._build_pairs(obstacles, str(source))

    def _build_pairs(self, obstacles: set[str], source: str) -> None:
        model = self.model
        geom = pin.buildGeomFromUrdf(model, str(self.urdf_path), pin.COLLISION)
        objects = geom.geometryObjects
        links = [model.frames[o.parentFrame].name for o in objects]
        bodies = [o.parentJoint for o in objects]  # links fixed to one another share a joint
        if not obstacles <= set(links):
            raise SceneError(f"obstacles {sorted(obstacles - set(links))} missing", source=source)
        self.pairs: list[tuple[str, str]] = []
        for i in range(len(objects)):
            for j in range(i + 1, len(objects)):
                a, b = bodies[i], bodies[j]
                if a == b:
                    continue
                obstacle = links[i] in obstacles or links[j] in obstacles
                if not obstacle and (model.parents[a] == b or model.parents[b] == a):
                    continue
                geom.addCollisionPair(pin.CollisionPair(i, j))
                self.pairs.append((links[i], links[j]))
        self.geom_model, self.geom_data = geom, pin.GeometryData(geom)
        for request in self.geom_data.collisionRequests:
            request.security_margin = self.tolerances["collision_margin_m"]

    def _q(self, x: np.ndarray) -> np.ndarray:
        q = np.zeros(self.model.nq)
        q[self._q_index] = x
        return q

    def clearance(self, x: np.ndarray) -> tuple[float, tuple[str, str]]:
        """Smallest coal distance over the checked pairs at state ``x`` [m], and that pair."""
        pin.computeDistances(self.model, self.data, self.geom_model, self.geom_data, self._q(x))
        d = [r.min_distance for r in self.geom_data.distanceResults]
        k = int(np.argmin(d))
        return float(d[k]), self.pairs[k]

    def _collisions(self, q: np.ndarray) -> list[tuple[str, str, str, float]]:
        """(finding, link, link, distance [m]) of every pair nearer than the margin at ``q``."""
        args = (self.model, self.data, self.geom_model, self.geom_data)
        if not pin.computeCollisions(*args, q, True):
            return []
        pin.computeCollisions(*args, q, False)
        out = []
        for k, result in enumerate(self.geom_data.collisionResults):
            if result.isCollision():
                d = pin.computeDistance(self.geom_model, self.geom_data, k).min_distance
                out.append((_category(*self.pairs[k]), *self.pairs[k], d))
        return out

    def check(self, path: object) -> PathVerdict:
        """Judge every waypoint of ``path`` (n, 10) [rad], joints in ``joint_names`` order."""
        p = np.asarray(path, dtype=float)
        if p.ndim != 2 or p.shape[1] != len(self._q_index) or len(p) < 1:
            return PathVerdict(False, 0, (Finding("bad_path", 0, f"shape {p.shape}"),))
        if not np.all(np.isfinite(p)):
            return PathVerdict(False, len(p), (Finding("bad_path", 0, "NaN or inf"),))
        tol, m, found = self.tolerances, self.model, {}
        lo, hi = m.lowerPositionLimit, m.upperPositionLimit
        fr, fh = self._frames
        worst_p = worst_r = 0.0
        for i, x in enumerate(p):
            q = self._q(x)
            excess = np.maximum(lo - q, q - hi)
            j = int(np.argmax(excess))
            if excess[j] > 0.0 and "joint_limits" not in found:
                found["joint_limits"] = Finding(
                    "joint_limits",
                    i,
                    f"{self._joint_of_q[j]} = {q[j]:.6f} rad, {excess[j]:.2e} rad outside",
                )
            pin.framesForwardKinematics(m, self.data, q)
            err = pin.log6(self.data.oMf[fr].actInv(self.data.oMf[fh]))
            pos, rot = float(np.linalg.norm(err.linear)), float(np.linalg.norm(err.angular))
            worst_p, worst_r = max(worst_p, pos), max(worst_r, rot)
            if (pos > tol["contact_pos_m"] or rot > tol["contact_rot_rad"]) and (
                "contact" not in found
            ):
                found["contact"] = Finding("contact", i, f"{pos:.2e} m, {rot:.2e} rad apart")
            for reason, a, b, d in self._collisions(q):
                if reason not in found:
                    gap = f"{d * 1e3:.2f} mm apart" if d > 0 else "touching or interpenetrating"
                    found[reason] = Finding(reason, i, f"{a}--{b} {gap}")
        steps = np.abs(np.diff(p, axis=0)).max(axis=1) if len(p) > 1 else np.zeros(1)
        k = int(np.argmax(steps))
        if steps[k] > tol["max_step_rad"] + STEP_SLACK_RAD:
            found["step"] = Finding("step", k, f"{steps[k]:.4f} rad to the next waypoint")
        findings = tuple(found[r] for r in CHECK_REASONS if r in found)
        return PathVerdict(not found, len(p), findings, worst_p, worst_r, float(steps[k]))


@dataclass(frozen=True)
class PlanRecord:
    """One soak query and what became of it.

    Attributes:
        scene, goal_seed, seed: The query (goal sampler seed, planner seed).
        solved: Whether the planner returned a path.
        reason: The planner's reason when not solved, or the error it raised.
        planning_time_s: The plan's wall time [s].
        verdict: The independent check of the returned path (None when not solved).
    """

    scene: str
    goal_seed: int
    seed: int
    solved: bool
    reason: str
    planning_time_s: float
    verdict: PathVerdict | None = None

    @property
    def failed(self) -> bool:
        """A returned path the independent check rejects, or an error instead of a result."""
        return self.reason.startswith("error:") or (
            self.verdict is not None and not self.verdict.ok
        )


@dataclass(frozen=True)
class SoakSummary:
    """Totals of a soak run.

    Attributes:
        plans, solved, failed: Queries run, paths returned, queries failed (see `PlanRecord`).
        waypoints_checked: Waypoints the independent check judged.
        failures_by_reason: Failed paths per `CHECK_REASONS` entry (a path may count under
            several), plus ``error`` for queries that raised.
        unsolved_by_reason: Unsolved queries per planner reason.
        unsolved: Every unsolved query: scene, seeds and the planner's reason.
        peak_rss_mb: Peak resident memory [MB] after every `RSS_EVERY` plans and at the end.
        failures: Every failed query: scene, seeds and findings.
        elapsed_s: Wall time of the whole run [s].
        planning_time_s: Median, 95th percentile and largest wall time of a returned plan [s].
        worst: Worst contact disagreement [m, rad] and step [rad] over the returned paths.
    """

    plans: int
    solved: int
    failed: int
    waypoints_checked: int
    failures_by_reason: dict[str, int]
    unsolved_by_reason: dict[str, int]
    unsolved: list[dict]
    peak_rss_mb: dict[int, float]
    failures: list[dict]
    elapsed_s: float
    planning_time_s: dict[str, float] = field(default_factory=dict)
    worst: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        return asdict(self)


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far [MB] (``ru_maxrss`` is in KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_query(
    system: CoupledSystem,
    check: IndependentCheck,
    goal_seed: int,
    seed: int,
    time_limit_s: float | None = None,
) -> PlanRecord:
    """Plan one soak query and judge its path; an exception becomes a failed `PlanRecord`."""
    name = system.scene.name
    t0 = time.perf_counter()
    try:
        goal = sample_goal(system, np.random.default_rng(goal_seed))
        result = plan(system, system.rest_state(), goal, seed=seed, time_limit_s=time_limit_s)
    except Exception as exc:  # a query that raises is a failure to report, not a crash
        return PlanRecord(name, goal_seed, seed, False, f"error: {type(exc).__name__}: {exc}", 0.0)
    elapsed = time.perf_counter() - t0
    if not result.success:
        return PlanRecord(name, goal_seed, seed, False, result.reason, elapsed)
    return PlanRecord(name, goal_seed, seed, True, "", elapsed, check.check(result.path))


def run_soak(
    plans: int,
    scenes: Sequence[str] = ("supine", "seated"),
    time_limit_s: float | None = None,
    progress: bool = True,
) -> SoakSummary:
    """Run ``plans`` queries over ``scenes`` in turn (see the module docstring) and sum them up."""
    t0 = time.perf_counter()
    systems = {s: CoupledSystem(s) for s in scenes}
    checks = {s: IndependentCheck(s) for s in scenes}
    failures_by_reason: Counter[str] = Counter()
    unsolved_by_reason: Counter[str] = Counter()
    unsolved: list[dict] = []
    rss: dict[int, float] = {}
    failures: list[dict] = []
    solved = waypoints = 0
    times: list[float] = []
    worst = {"contact_pos_m": 0.0, "contact_rot_rad": 0.0, "step_rad": 0.0}
    bar = tqdm(range(plans), desc="soak", unit="plan", disable=not progress)
    for i in bar:
        scene, k = scenes[i % len(scenes)], i // len(scenes)
        r = run_query(systems[scene], checks[scene], GOAL_SEED_BASE[scene] + k, k, time_limit_s)
        solved += r.solved
        query = {"scene": r.scene, "goal_seed": r.goal_seed, "seed": r.seed, "reason": r.reason}
        if not r.solved and not r.failed:
            unsolved_by_reason[r.reason] += 1
            unsolved.append(query)
        if r.verdict is not None:
            times.append(r.planning_time_s)
            waypoints += r.verdict.waypoints
            worst["contact_pos_m"] = max(worst["contact_pos_m"], r.verdict.max_contact_pos_m)
            worst["contact_rot_rad"] = max(worst["contact_rot_rad"], r.verdict.max_contact_rot_rad)
            worst["step_rad"] = max(worst["step_rad"], r.verdict.max_step_rad)
        if r.failed:
            findings = r.verdict.findings if r.verdict is not None else ()
            failures_by_reason.update([f.reason for f in findings] or ["error"])
            failures.append({**query, "findings": [asdict(f) for f in findings]})
        if (i + 1) % RSS_EVERY == 0 or i + 1 == plans:
            rss[i + 1] = round(peak_rss_mb(), 1)
        bar.set_postfix(
            solved=solved, failed=len(failures), rss_mb=f"{peak_rss_mb():.0f}", refresh=False
        )
    return SoakSummary(
        plans,
        solved,
        len(failures),
        waypoints,
        dict(failures_by_reason),
        dict(unsolved_by_reason),
        unsolved,
        rss,
        failures,
        time.perf_counter() - t0,
        {k: float(np.percentile(times, q)) for k, q in (("median", 50), ("p95", 95), ("max", 100))}
        if times
        else {},
        worst,
    )


def format_summary(s: SoakSummary) -> str:
    """The summary as a few lines of text."""
    lines = [
        f"{s.plans} plans in {s.elapsed_s:.0f} s: {s.solved} paths returned, "
        f"{s.waypoints_checked} waypoints checked independently, {s.failed} failed",
        "peak RSS: " + ", ".join(f"{mb:.0f} MB at {n} plans" for n, mb in s.peak_rss_mb.items()),
        "plan time: " + ", ".join(f"{k} {v:.2f} s" for k, v in s.planning_time_s.items()),
        f"worst contact {s.worst['contact_pos_m']:.1e} m, {s.worst['contact_rot_rad']:.1e} rad; "
        f"largest step {s.worst['step_rad']:.4f} rad",
    ]
    if s.failures_by_reason:
        lines.append("failures by reason: " + json.dumps(s.failures_by_reason))
        lines += [
            f"  {f['scene']} goal seed {f['goal_seed']} seed {f['seed']}: "
            + (
                "; ".join(
                    f"{g['reason']} at waypoint {g['waypoint']}: {g['detail']}"
                    for g in f["findings"]
                )
                or f["reason"]
            )
            for f in s.failures
        ]
    if s.unsolved_by_reason:
        lines.append("unsolved by reason: " + json.dumps(s.unsolved_by_reason))
        lines += [f"  {u['scene']} goal seed {u['goal_seed']} seed {u['seed']}" for u in s.unsolved]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m eval.soak``: exit 0 when no path failed, 1 otherwise, 2 on a usage error."""
    ap = argparse.ArgumentParser(prog="python -m eval.soak", description=__doc__.splitlines()[0])
    ap.add_argument(
        "--plans", type=int, default=1000, help="queries, scenes in turn (default 1000)"
    )
    ap.add_argument(
        "--scene", action="append", choices=sorted(GOAL_SEED_BASE), help="default: both, in turn"
    )
    ap.add_argument("--time-limit", type=float, help="per plan [s] (default: the planner's, 10)")
    ap.add_argument("--out", help="also write the JSON summary to this file")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.plans < 1:
        ap.error("--plans must be at least 1")
    if args.time_limit is not None and not args.time_limit > 0:
        ap.error("--time-limit must be positive")
    try:
        if args.out:
            check_output_path(args.out, "--out")
        summary = run_soak(
            args.plans, args.scene or ("supine", "seated"), args.time_limit, not args.no_progress
        )
    except ToolkitError as exc:
        print(f"eval.soak: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("eval.soak: interrupted; nothing written", file=sys.stderr)
        return 130
    print(format_summary(summary))
    if args.out:
        write_atomic(args.out, json.dumps(summary.to_json(), indent=2) + "\n", "--out")
        print(f"summary written to {args.out}")
    return 0 if summary.failed == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
