"""Time parameterisation of a path: toppra, time-optimal under joint speed and acceleration limits.

The path is a natural cubic spline through its waypoints (a clamped one has no slope at its
ends, and toppra then crawls over its last grid interval: tens of seconds seen), waypoints
nearer than `MIN_CHORD_RAD` to the one before left out; toppra's grid holds every waypoint,
where the spline's second derivative peaks, and at least `GRID_PER_WAYPOINT` points per
waypoint.

Where toppra cannot parameterise a path (a zig-zag path makes its spline badly conditioned), the
path is timed with straight segments from rest to rest instead. The limits come from the scene's
``[timing]`` table: the UR5 model's joint speed limits scaled by
a care factor and one robot acceleration limit, and the arm's comfort speed and acceleration per
joint. toppra enforces them at its grid points, so they are applied with a small safety factor
(`LIMIT_MARGIN`) and the sampled trajectory is checked against the full limits.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit import ArgumentError, CoupledSystem, TimingError

LIMIT_MARGIN = 0.95  # toppra's limits, as a fraction of the scene's (it enforces them on its grid)
SLOWDOWN_PASSES = 12  # uniform slow-downs tried before the limits count as not met
GRID_POINTS = 200  # toppra's grid along the path (its cost grows linearly with it)
GRID_PER_WAYPOINT = 4  # ... and at least this many grid points per waypoint
# a waypoint this near the one before it (any joint, rad) is left out of the spline: a chord
# much shorter than its neighbours bends the spline sharply there, and the acceleration between
# toppra's grid points then slows the whole trajectory down
MIN_CHORD_RAD = 1e-3


@dataclass(frozen=True)
class Trajectory:
    """A timed path, sampled at the scene's sample period (and at its end).

    Attributes:
        times_s: Sample times (n,) [s], from 0.
        positions: Joint angles (n, 10) [rad], `JOINT_NAMES` order.
        velocities: (n, 10) [rad/s].
        accelerations: (n, 10) [rad/s^2].
        duration_s: The last sample's time [s].
    """

    times_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    duration_s: float

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities at ``t_s`` [s], linearly interpolated (held after the end)."""
        t = min(max(t_s, 0.0), self.duration_s)
        k = int(np.clip(np.searchsorted(self.times_s, t) - 1, 0, len(self.times_s) - 2))
        t0, t1 = self.times_s[k], self.times_s[k + 1]
        w = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        q = (1 - w) * self.positions[k] + w * self.positions[k + 1]
        qd = (1 - w) * self.velocities[k] + w * self.velocities[k + 1]
        return q, qd

    def to_json(self) -> dict[str, Any]:
        """The arrays as lists, for the plan's and the execution's JSON."""
        return {
            "duration_s": self.duration_s,
            "times_s": self.times_s.tolist(),
            "positions": self.positions.tolist(),
            "velocities": self.velocities.tolist(),
            "accelerations": self.accelerations.tolist(),
        }


def joint_limits(system: CoupledSystem) -> tuple[np.ndarray, np.ndarray]:
    """Speed (10,) [rad/s] and acceleration (10,) [rad/s^2] limits from the scene and the UR5."""
    system.scene.require("timing")
    t = system.scene.timing
    robot_speed = np.asarray(system.model.model.velocityLimit)[system.model.v_index[:6]]
    speed = np.concatenate([robot_speed * t.robot_speed_care_factor, t.arm_max_speed_rad_s])
    accel = np.concatenate([np.full(6, t.robot_max_accel_rad_s2), t.arm_max_accel_rad_s2])
    return speed, accel


def _rest_to_rest(
    way: np.ndarray, speed: np.ndarray, accel: np.ndarray, period: float, at_knots: bool = False
) -> Trajectory:
    """Straight segments between the waypoints, each from rest to rest on the fastest synchronised
    trapezoid the limits allow (slower than toppra's, but feasible for any path); sampled every
    ``period`` [s], or at the waypoints with ``at_knots``."""
    starts, durations, profiles = [0.0], [], []
    for a, b in itertools.pairwise(way):
        d = np.abs(b - a)
        moving = d > 0
        v = float(np.min(speed[moving] / d[moving]))  # the profile u(t) in [0, 1]: u' <= v
        acc = float(np.min(accel[moving] / d[moving]))  # u'' <= acc
        ramp = min(v / acc, np.sqrt(1.0 / acc))  # time to full (or peak) speed
        peak = acc * ramp
        T = 2.0 * ramp + max(0.0, 1.0 - peak * ramp) / peak
        durations.append(T)
        profiles.append((ramp, peak, acc))
        starts.append(starts[-1] + T)
    duration = starts[-1]
    times = np.array(starts) if at_knots else np.append(np.arange(0.0, duration, period), duration)
    k = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(durations) - 1)
    pos, vel, acc_out = (np.empty((len(times), way.shape[1])) for _ in range(3))
    for i, (t, seg) in enumerate(zip(times, k, strict=True)):
        ramp, peak, acc = profiles[seg]
        T, tau = durations[seg], min(t - starts[seg], durations[seg])
        if tau < ramp:
            u, du, ddu = 0.5 * acc * tau**2, acc * tau, acc
        elif tau <= T - ramp:
            u, du, ddu = 0.5 * acc * ramp**2 + peak * (tau - ramp), peak, 0.0
        else:
            r = T - tau
            u, du, ddu = 1.0 - 0.5 * acc * r**2, acc * r, -acc
        delta = way[seg + 1] - way[seg]
        pos[i], vel[i], acc_out[i] = way[seg] + u * delta, du * delta, ddu * delta
    pos[0], pos[-1] = way[0], way[-1]
    return Trajectory(times, pos, vel, acc_out, duration)


def time_parameterize(
    system: CoupledSystem,
    path: np.ndarray,
    grid_points: int = GRID_POINTS,
    period_s: float | None = None,
    at_knots: bool = False,
) -> Trajectory:
    """Time-optimal trajectory along ``path`` (n, 10) [rad], at rest at both ends, on toppra's
    grid of ``grid_points`` (at least `GRID_PER_WAYPOINT` per waypoint, and the waypoints; its
    cost grows linearly with them).

    Samples every ``period_s`` [s] (default: the scene's ``sample_period_s``) and at the end;
    with ``at_knots``, at the times the trajectory passes the path's waypoints instead
    (those within `MIN_CHORD_RAD` of the one before, once). Either way the limits are checked
    at the periodic samples (and at the knots), so the same path and period give the same
    timing.

    Raises:
        ArgumentError: a path of the wrong shape or with non-finite values, or a period that is
            not a positive number.
        SceneError: the scene has no ``[timing]`` table.
        TimingError: the limits still exceeded after `SLOWDOWN_PASSES` uniform slow-downs.
    """
    toppra = _toppra()
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 10 or len(path) < 1 or not np.all(np.isfinite(path)):
        raise ArgumentError("path", f"expected a finite (n, 10) array, got shape {path.shape}")
    if period_s is not None and not (math.isfinite(period_s) and period_s > 0):
        raise ArgumentError("period_s", f"must be a positive number of seconds, not {period_s}")
    speed, accel = joint_limits(system)
    period = system.scene.timing.sample_period_s if period_s is None else float(period_s)
    way = _distinct_waypoints(path, MIN_CHORD_RAD)
    if len(way) < 2:
        z = np.zeros((1, 10))
        return Trajectory(np.zeros(1), way[:1].copy(), z, z.copy(), 0.0)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(way, axis=0), axis=1))])
    spline = toppra.SplineInterpolator(s / s[-1], way, bc_type="natural")
    logging.getLogger("toppra").setLevel(logging.ERROR)  # its warnings precede our fallback
    limits = _constraints(speed, accel)
    # the spline's second derivative is linear between its knots, so its peaks are at the
    # waypoints: they are grid points, where toppra holds the limits
    n_grid = max(grid_points, GRID_PER_WAYPOINT * len(way))
    grid = np.union1d(np.linspace(0.0, 1.0, n_grid), s / s[-1])
    algo = toppra.algorithm.TOPPRA(
        limits, spline, gridpoints=grid, parametrizer="ParametrizeConstAccel"
    )
    traj = algo.compute_trajectory(0.0, 0.0)
    if traj is None:  # a badly conditioned spline (a zig-zag path): stop at every waypoint
        return _rest_to_rest(way, speed, accel, period, at_knots)
    knots = _knot_times_s(traj, s / s[-1]) if at_knots else np.zeros(0)
    # toppra holds the limits on its grid; between grid points the spline's curvature can push a
    # sample slightly past them. Slow the whole trajectory uniformly until every sample is within.
    k = 1.0
    ratio = math.inf
    for _ in range(SLOWDOWN_PASSES):
        duration = float(traj.duration) * k
        times = np.append(np.arange(0.0, duration, period), duration)
        if at_knots:
            times = np.union1d(times, knots * k)
        u = times / k
        velocities = np.asarray(traj(u, 1)) / k
        accelerations = np.asarray(traj(u, 2)) / k**2
        ratio = max(
            float((np.abs(velocities) / speed).max()),
            float(np.sqrt((np.abs(accelerations) / accel).max())),
        )
        if ratio <= 1.0:
            break
        k *= ratio * 1.001
    if ratio > 1.0:
        raise TimingError(
            f"the trajectory still exceeds its limits by {100 * (ratio - 1):.1f} % after "
            f"{SLOWDOWN_PASSES} uniform slow-downs"
        )
    if at_knots:  # the knots only, now that every sample is within the limits
        keep = np.isin(times, knots * k)
        times, u = knots * k, knots
        velocities, accelerations = velocities[keep], accelerations[keep]
    positions = np.asarray(traj(u))
    positions[0], positions[-1] = way[0], way[-1]
    velocities[0], velocities[-1] = 0.0, 0.0
    return Trajectory(times, positions, velocities, accelerations, duration)


@functools.cache
def _toppra() -> Any:
    """toppra, imported once, its optional-solver lookup answered from memory: every `TOPPRA`
    construction asks `toppra.solverwrapper.available_solvers`, which searches ``sys.path`` for
    two optional packages (about 0.6 ms, a fifth of timing a short reconnection), though what is
    installed does not change while a process runs. The answer is the library's own."""
    import toppra
    import toppra.algorithm
    import toppra.constraint
    import toppra.solverwrapper

    found = toppra.solverwrapper.available_solvers(output_msg=False)
    toppra.solverwrapper.available_solvers = lambda output_msg=True: found
    return toppra


_CONSTRAINTS: dict[bytes, list[Any]] = {}


def _constraints(speed: np.ndarray, accel: np.ndarray) -> list[Any]:
    """toppra's speed and acceleration constraints at `LIMIT_MARGIN` of ``speed`` and
    ``accel`` (10,), built once per limits (building them formats their arrays for toppra's
    log: a few milliseconds, each time a repair is timed)."""
    toppra = _toppra()
    key = speed.tobytes() + accel.tobytes()
    if key not in _CONSTRAINTS:
        _CONSTRAINTS[key] = [
            toppra.constraint.JointVelocityConstraint(np.stack([-speed, speed], 1) * LIMIT_MARGIN),
            toppra.constraint.JointAccelerationConstraint(
                np.stack([-accel, accel], 1) * LIMIT_MARGIN
            ),
        ]
    return _CONSTRAINTS[key]


def _distinct_waypoints(path: np.ndarray, min_chord_rad: float) -> np.ndarray:
    """``path`` without the waypoints nearer than ``min_chord_rad`` (any joint) to the one kept
    before them; the last waypoint is always kept (in place of a kept one too near it)."""
    keep = [0]
    for i in range(1, len(path)):
        if np.abs(path[i] - path[keep[-1]]).max() >= min_chord_rad:
            keep.append(i)
    if keep[-1] != len(path) - 1:  # the last one is too near the one kept before it
        if len(keep) > 1:
            keep[-1] = len(path) - 1
        elif np.abs(path[-1] - path[0]).max() > 1e-12:
            keep.append(len(path) - 1)
    return path[keep]


def _knot_times_s(traj: Any, knots_u: np.ndarray) -> np.ndarray:
    """Times [s] at which toppra's constant-acceleration parametrisation ``traj`` reaches the
    path parameters ``knots_u`` (increasing, from 0 to 1): on each grid interval the parameter
    moves as ``s0 + v0 t + u t^2 / 2``, solved for ``t``."""
    ss, ts = np.asarray(traj._ss), np.asarray(traj._ts)
    vs, us = np.asarray(traj._velocities), np.asarray(traj._us)
    out = np.empty(len(knots_u))
    for i, target in enumerate(knots_u):
        k = int(np.clip(np.searchsorted(ss, target, side="right") - 1, 0, len(us) - 1))
        d, v0, a = target - ss[k], vs[k], us[k]
        if abs(a) > 1e-12:
            disc = max(v0 * v0 + 2.0 * a * d, 0.0)
            dt = (-v0 + math.sqrt(disc)) / a if v0 > 0 or a > 0 else 0.0
        else:
            dt = d / v0 if v0 > 0 else 0.0
        out[i] = ts[k] + min(max(dt, 0.0), ts[k + 1] - ts[k])
    out[0], out[-1] = ts[0], ts[-1]
    return out
