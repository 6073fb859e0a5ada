"""Timed paths that are checked between their waypoints, not only at them.

toppra's spline passes through a path's certified waypoints; between them it is a curve the
certification never saw. `timed_path` samples the timed trajectory wherever it has moved half a
step bound since the last checked sample and checks those samples as waypoints are checked. A
sample that fails gets a denser path (twice the waypoints, projected) and a new timing; if the
densest path still fails, straight segments from rest to rest between the waypoints are tried
(the given path's, then the densest); if they fail too, or the limits are still exceeded, it
is a `TimingError`.
"""

from __future__ import annotations

import numpy as np

from planners.execution.repair import certify_correction
from planners.result import densify_path
from planners.timing import (
    GRID_POINTS,
    Trajectory,
    _distinct_waypoints,
    _rest_to_rest,
    joint_limits,
    time_parameterize,
)
from toolkit import CoupledSystem, TimingError
from toolkit.batched_validity import batched_validity
from toolkit.limits import first_joint_outside
from toolkit.model import LIMIT_SLACK_RAD
from toolkit.validity import limits_reason

# samples up to this many are checked by the one-state test, more in one batch (the batched
# test's fixed cost, about 1 ms, is some ten one-state tests; both give the same verdicts)
ONE_STATE_SAMPLES = 8
REFINEMENTS = 2  # times a path is made denser before a failing sample is an error
# between a correction's waypoints the contact residual may exceed theirs by at most this much
# (m, rad): the robot's reference is what holds the arm, so a sample off the manifold turns the
# physical arm away from the angles the sample has (near the shoulder's gimbal a few milliradians
# of it are past the range while the sample's angles are not)
CORRECTION_RESIDUAL_SLACK = (1e-4, 1e-3)


def check_indices(traj: Trajectory, spacing_rad: float) -> np.ndarray:
    """Sample indices a check visits: one wherever some joint has moved ``spacing_rad`` since
    the last one (and the last sample)."""
    pos = traj.positions
    out = [0]
    for i in range(1, len(pos)):
        if np.abs(pos[i] - pos[out[-1]]).max() >= spacing_rad:
            out.append(i)
    if out[-1] != len(pos) - 1:
        out.append(len(pos) - 1)
    return np.array(out)


def _first_invalid(system: CoupledSystem, traj: Trajectory) -> tuple[float, str] | None:
    """The first failing sample's time [s] and reason, or None: the joint limits at every
    sample (a spline's overshoot past a waypoint at a limit lasts a few samples), the whole
    validity test wherever a joint has moved half a step bound."""
    m = system.model
    joint_out = first_joint_outside(traj.positions, m.x_lower, m.x_upper, LIMIT_SLACK_RAD)
    rows_out = np.flatnonzero(joint_out >= 0)
    first_out = int(rows_out[0]) if rows_out.size else len(traj.times_s)
    step = system.scene.tolerances.max_step_rad
    idx = check_indices(traj, 0.5 * step)
    first_bad, why = len(traj.times_s), ""
    if len(idx) <= ONE_STATE_SAMPLES:  # a short reconnection: below the batch's fixed cost
        for i in idx:
            verdict = system.validity.is_valid(traj.positions[i])
            if not verdict:
                first_bad, why = int(i), verdict.reason
                break
    else:
        batch = batched_validity(system).check(traj.positions[idx])
        if not batch.valid.all():
            k = int(np.argmin(batch.valid))
            first_bad, why = int(idx[k]), str(batch.reason[k])
    if first_out < first_bad:
        return float(traj.times_s[first_out]), limits_reason(int(joint_out[first_out]))
    if first_bad < len(traj.times_s):
        return float(traj.times_s[first_bad]), why
    return None


def timed_path(system: CoupledSystem, path: np.ndarray, short: bool = False) -> Trajectory:
    """Time ``path`` (certified waypoints on the manifold) and check it between waypoints.

    With ``short``, toppra's grid has four points per waypoint (at least 20, at most the
    default): for the few waypoints of a reconnection, timed while the robot waits; the check
    between waypoints and the re-check of the limits stay as they are.

    Raises:
        TimingError: the trajectory still leaves the valid set between waypoints after
            `REFINEMENTS` denser paths and as straight segments, or its limits cannot be met.
    """
    proj = system.projector("analytic")
    step = system.scene.tolerances.max_step_rad
    tried = [path]
    for k in range(REFINEMENTS + 1):
        traj = time_parameterize(system, path, _short_grid(path) if short else GRID_POINTS)
        bad = _first_invalid(system, traj)
        if bad is None:
            return traj
        if k == REFINEMENTS:
            break
        dense = densify_path(path, proj, step / 2 ** (k + 1))
        if dense is None:
            break
        path = dense
        tried.append(path)
    # the spline bends out of the valid set however dense the path: straight segments from
    # rest to rest between the waypoints (slower: it stops at each), the given ones first
    speed, accel = joint_limits(system)
    period = system.scene.timing.sample_period_s
    for way in (tried[0], tried[-1]) if len(tried) > 1 else tried:
        traj = _rest_to_rest(_distinct_waypoints(way, 1e-12), speed, accel, period)
        if _first_invalid(system, traj) is None:
            return traj
    raise TimingError(
        f"the timed trajectory is invalid between waypoints at t = {bad[0]:.2f} s ({bad[1]})",
        bad[0],
    )


def timed_correction(system: CoupledSystem, path: np.ndarray) -> Trajectory:
    """Time a correction path (`planners.execution.repair`) and check it between waypoints by
    the correction's own rules, the contact residual at most `CORRECTION_RESIDUAL_SLACK` above
    the waypoints' largest: straight segments from rest to rest for one of at most three
    waypoints, else a spline (straight segments where the spline fails the rules).

    Raises:
        TimingError: neither timing keeps the correction's rules.
    """
    path = np.asarray(path, dtype=float)
    speed, accel = joint_limits(system)
    period = system.scene.timing.sample_period_s
    errors = [system.constraint.error(x) for x in path]
    cap = (
        max(e.pos_m for e in errors) + CORRECTION_RESIDUAL_SLACK[0],
        max(e.rot_rad for e in errors) + CORRECTION_RESIDUAL_SLACK[1],
    )
    # a correction of a waypoint or two is a straight move: from rest to rest costs nothing to
    # time; a longer one (a recovery into the range) is a spline
    order = ("segments", "spline") if len(path) <= 3 else ("spline", "segments")
    for timing in order:
        if timing == "spline":
            traj = time_parameterize(system, path, _short_grid(path))
        else:
            keep = np.concatenate([[True], np.abs(np.diff(path, axis=0)).max(axis=1) > 1e-9])
            traj = _rest_to_rest(path[keep], speed, accel, period)
        idx = check_indices(traj, 0.5 * system.scene.tolerances.max_step_rad)
        cert = certify_correction(system, traj.positions[idx], cap)
        why = cert.reason if not (cert.ok or "step" in cert.reason) else ""
        # the residual changes faster than the samples the rest is checked at: every sample
        if not why and (off := _residual_past(system, traj, cap)):
            why = off
        if not why:
            return traj
    raise TimingError(f"the timed correction fails between waypoints: {why}")


def _residual_past(system: CoupledSystem, traj: Trajectory, cap: tuple[float, float]) -> str:
    """Where the contact residual of a trajectory's samples exceeds ``cap`` (m, rad), in
    words, or ""."""
    for t, x in zip(traj.times_s, traj.positions, strict=True):
        err = system.constraint.error(x)
        if err.pos_m > cap[0] + 1e-9 or err.rot_rad > cap[1] + 1e-9:
            return f"contact residual {err.pos_m:.2e} m, {err.rot_rad:.2e} rad at t = {t:.2f} s"
    return ""


def _short_grid(path: np.ndarray) -> int:
    """toppra's grid for a few waypoints: four points per waypoint, 20 to `GRID_POINTS`."""
    return max(20, min(GRID_POINTS, 4 * len(path)))


def still(x: np.ndarray, seconds: float) -> Trajectory:
    """Holding ``x`` (10,) for ``seconds`` [s]."""
    z = np.zeros((2, len(x)))
    return Trajectory(np.array([0.0, seconds]), np.stack([x, x]), z, z.copy(), seconds)


def concatenate(first: Trajectory, second: Trajectory) -> Trajectory:
    """``second`` after ``first`` (both at rest where they meet)."""
    if len(first.times_s) == 0:
        return second
    t = np.concatenate([first.times_s, first.duration_s + second.times_s[1:]])
    return Trajectory(
        t,
        np.vstack([first.positions, second.positions[1:]]),
        np.vstack([first.velocities, second.velocities[1:]]),
        np.vstack([first.accelerations, second.accelerations[1:]]),
        first.duration_s + second.duration_s,
    )
