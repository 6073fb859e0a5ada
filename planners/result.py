"""`SearchResult`, `PlanResult`, path densification and certification shared by every planner."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.timing import Trajectory
from toolkit import JOINT_NAMES, CoupledSystem
from toolkit.batched_validity import batched_validity
from toolkit.projectors import Projector
from toolkit.validity import MemoizedValidity, ValidityChecker


@dataclass(frozen=True)
class SearchResult:
    """What a search returns before densification and certification."""

    success: bool
    path: np.ndarray
    reason: str
    tree_sizes: tuple[int, ...]
    projection_calls: int
    projection_successes: int
    iterations: int
    stats: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Certification:
    """Every-waypoint check of a path.

    Attributes:
        ok: True when every waypoint is valid and no joint moves more than the step bound.
        waypoints: Number of waypoints checked.
        max_contact_pos_error_m: Largest grasp-frame position error along the path [m].
        max_contact_rot_error_rad: Largest grasp-frame orientation error along the path [rad].
        max_step_rad: Largest change of any joint between consecutive waypoints [rad].
        reason: ``""`` when ok, else what failed first and where.
    """

    ok: bool
    waypoints: int
    max_contact_pos_error_m: float
    max_contact_rot_error_rad: float
    max_step_rad: float
    reason: str = ""


def certify_path(
    system: CoupledSystem,
    path: np.ndarray,
    max_step_rad: float | None = None,
    validity: ValidityChecker | MemoizedValidity | None = None,
) -> Certification:
    """Check every waypoint of ``path`` (n, 10) for validity and the step bound between them.

    The waypoints are checked in one batch (`toolkit.batched_validity`) unless ``validity`` is
    given (the query's `MemoizedValidity` already holds most of a planned path's waypoints,
    some of them remembered from the planner's batched edge checks): both give the same
    certification, with the one-state test's verdicts, worst contact errors (recomputed one by
    one where the batch's, or the remembered ones, come within 1e-12 of the worst) and reason
    for the first invalid waypoint.
    """
    step_bound = system.scene.tolerances.max_step_rad if max_step_rad is None else max_step_rad
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != len(JOINT_NAMES) or len(path) < 1:
        return Certification(False, 0, math.nan, math.nan, math.nan, f"bad path shape {path.shape}")
    one_state = validity is not None and validity is not system.validity
    if one_state:
        results = [validity.is_valid(x) for x in path]
        valid = np.array([v.valid for v in results])
        pos = np.array([v.contact_pos_m for v in results])
        rot = np.array([v.contact_rot_rad for v in results])
    else:
        batch = batched_validity(system).check(path)
        valid, pos, rot = batch.valid, batch.contact_pos_m, batch.contact_rot_rad
    worst = []
    for values, name in ((pos, "pos_m"), (rot, "rot_rad")):
        known = ~np.isnan(values)
        if not known.any():
            worst.append(0.0)
        else:  # the one-state value where the batch's (or a remembered one) could be the largest
            near = np.flatnonzero(known & (values >= values[known].max() - 1e-12))
            one = [getattr(system.constraint.error(path[i]), name) for i in near]
            worst.append(max(0.0, *one))
    reason = ""
    if not valid.all():
        i = int(np.argmin(valid))
        v = results[i] if one_state else system.validity.is_valid(path[i])
        reason = f"waypoint {i}: {v.reason} ({v.detail})"
    steps = np.abs(np.diff(path, axis=0)).max(axis=1) if len(path) > 1 else np.zeros(1)
    max_step = float(steps.max())
    if not reason and max_step > step_bound + 1e-9:
        i = int(np.argmax(steps))
        reason = f"step {i}->{i + 1}: {max_step:.4f} rad > {step_bound} rad"
    return Certification(not reason, len(path), worst[0], worst[1], max_step, reason)


def densify_path(
    path: np.ndarray, projector: Projector, max_step_rad: float, max_depth: int = 12
) -> np.ndarray | None:
    """Insert projected waypoints until no joint moves more than ``max_step_rad`` between two.

    Each inserted waypoint is the linear interpolation of its neighbours, projected with the
    previous waypoint as seed. Returns None when the projection cannot keep the steps bounded
    (a branch change or a failed projection between two waypoints).
    """
    out = [np.asarray(path[0], dtype=float)]
    for b in np.asarray(path[1:], dtype=float):
        seg = _densify_segment(out[-1], b, projector, max_step_rad, max_depth)
        if seg is None:
            return None
        out.extend(seg)
    return np.array(out)


def _densify_segment(
    a: np.ndarray, b: np.ndarray, projector: Projector, h: float, depth: int
) -> list[np.ndarray] | None:
    if np.abs(b - a).max() <= h:
        return [b]
    if depth == 0:
        return None
    mid = 0.5 * (a + b)
    r = projector.project(mid)
    if not r.success:
        return None
    left = _densify_segment(a, r.x, projector, h, depth - 1)
    if left is None:
        return None
    right = _densify_segment(r.x, b, projector, h, depth - 1)
    if right is None:
        return None
    return left + right


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one planning query.

    Attributes:
        success: True only when a path was found and certified at every waypoint.
        reason: ``""`` on success, else why not (time limit, invalid start, failed certification).
        path: Waypoints (n, 10) [rad], densified; empty (0, 10) on failure.
        planning_time_s: Wall time of the search, densification and certification [s].
        projection_calls, projection_successes: Projector calls during planning and how many
            succeeded.
        tree_sizes: Node counts of the trees (start tree, goal tree) or ``()``.
        max_contact_pos_error_m, max_contact_rot_error_rad: Worst contact residual along the path.
        planner, space, projector: What planned.
        scene, seed: The query's scene name and random seed.
        stats: Further planner-specific diagnostics.
        trajectory: The path timed by `planners.timing.time_parameterize`, or None.
    """

    success: bool
    reason: str
    path: np.ndarray
    planning_time_s: float
    projection_calls: int
    projection_successes: int
    tree_sizes: tuple[int, ...]
    max_contact_pos_error_m: float
    max_contact_rot_error_rad: float
    planner: str
    space: str
    projector: str
    scene: str
    seed: int
    stats: dict[str, Any] = field(default_factory=dict)
    trajectory: Trajectory | None = None

    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable dict with the CLI's fields."""

        def clean(v: float) -> float | None:
            return None if v is None or not math.isfinite(v) else float(v)

        return {
            "success": self.success,
            "reason": self.reason,
            "scene": self.scene,
            "seed": self.seed,
            "planner": self.planner,
            "space": self.space,
            "projector": self.projector,
            "planning_time_s": self.planning_time_s,
            "projection_calls": self.projection_calls,
            "projection_successes": self.projection_successes,
            "tree_sizes": list(self.tree_sizes),
            "max_contact_pos_error_m": clean(self.max_contact_pos_error_m),
            "max_contact_rot_error_rad": clean(self.max_contact_rot_error_rad),
            "waypoints": len(self.path),
            "joint_names": list(JOINT_NAMES),
            "path": [[float(v) for v in x] for x in self.path],
            "stats": self.stats,
            "trajectory": None if self.trajectory is None else self.trajectory.to_json(),
        }
