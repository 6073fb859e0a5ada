"""The original system's vector-field trajectory follower, on the robot's joints.

Given a planned trajectory (here MPPI's), the follower picks as local goal ``g`` the furthest
waypoint whose control points all lie within the current clearance (plus a margin) of the current
control points, so that heading there cannot cut through an obstacle, and descends the potential

    phi(q_R) = (1 + w_a |q_R - g|^2) / (1 + w_r (d(q_R) - d_0))

with ``d`` the clearance [m] of the state reached by commanding ``q_R`` (the arm follows the grasp),
``d_0`` the collision threshold, ``w_a`` the attractive and ``w_r`` the repulsive weight. One step
is ``dq_R = -k dt grad(phi)``, its norm capped at the maximum speed. The attractive gradient is
analytic; the clearance's is a central difference over the 6 robot joints, evaluated in one batch.
Control points and clearance come from `NumpyDistances` (its capsules' end points, its smallest
pair distance), where the original used points on the robot's meshes and a point-cloud SDF.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from toolkit.geometry import NumpyDistances


def resample(path: np.ndarray, n: int) -> np.ndarray:
    """``n`` points (n, d) linearly interpolated along ``path`` (m, d), evenly in its index (a
    single point is repeated)."""
    s_old = np.linspace(0.0, 1.0, len(path)) if len(path) > 1 else np.zeros(1)
    s_new = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(s_new, s_old, path[:, k]) for k in range(path.shape[1])], axis=1)


@dataclass(frozen=True)
class VectorFieldOptions:
    """Settings of `VectorFieldFollower` (defaults: the original system's).

    Attributes:
        max_speed_rad: Largest norm of one step ``|dq_R|`` [rad].
        gain: Control gain ``k`` [1].
        time_step_s: Integration step ``dt`` [s]; a step is ``-k dt grad(phi)``.
        attractive_weight: ``w_a`` [1/rad^2].
        repulsive_weight: ``w_r`` [1/m].
        collision_threshold_m: ``d_0`` [m].
        lookahead_margin_m: Margin added to the clearance when picking the local goal [m].
        min_repulsive_argument_m: ``d - d_0`` is floored here so the denominator stays positive
            inside an obstacle [m].
        trajectory_samples: The trajectory is resampled to this many waypoints (linear; the
            original's 500).
        gradient_step_rad: Central-difference step of the clearance gradient [rad].
    """

    max_speed_rad: float = 0.3
    gain: float = 0.3
    time_step_s: float = 0.05
    attractive_weight: float = 10.0
    repulsive_weight: float = 2.0
    collision_threshold_m: float = 0.01
    lookahead_margin_m: float = 0.05
    min_repulsive_argument_m: float = -0.25
    trajectory_samples: int = 500
    gradient_step_rad: float = 1e-3

    def __post_init__(self) -> None:
        if self.max_speed_rad <= 0 or self.gain <= 0 or self.time_step_s <= 0:
            raise ValueError("max speed, gain and time step must be positive")
        if self.trajectory_samples < 2 or self.gradient_step_rad <= 0:
            raise ValueError("need at least 2 trajectory samples and a positive gradient step")
        if 1.0 + self.repulsive_weight * self.min_repulsive_argument_m <= 0:
            raise ValueError("min_repulsive_argument_m must keep 1 + w_r (d - d_0) positive")


@dataclass(frozen=True)
class FollowerStep:
    """One command of the follower.

    Attributes:
        dq_R: Robot joint increment (6,) [rad].
        goal_index: Index of the local goal among the resampled waypoints (-1: none, stay).
        clearance_m: Proxy clearance at the current state [m].
        potential: ``phi`` at the current state.
    """

    dq_R: np.ndarray  # noqa: N815 - frame-explicit name
    goal_index: int
    clearance_m: float
    potential: float


class VectorFieldFollower:
    """Tracks a trajectory of states (n, 10) with the potential field of the module docstring.

    Args:
        distances: Batched clearance and control points (`NumpyDistances`).
        dynamics: ``(x (N, 10), dq_R (N, 6)) -> x' (N, 10)``: the state reached by commanding a
            robot increment (the arm follows), used for the clearance gradient.
        options: Follower settings.
        pairs: Collision pairs (indices into `CoupledModel.pairs`) the clearance is taken over
            (default: all).
    """

    def __init__(
        self,
        distances: NumpyDistances,
        dynamics: Callable[[np.ndarray, np.ndarray], np.ndarray],
        options: VectorFieldOptions | None = None,
        pairs: np.ndarray | None = None,
    ) -> None:
        self.distances = distances
        self.pairs = pairs
        self.dynamics = dynamics
        self.options = options or VectorFieldOptions()
        self.trajectory = np.empty((0, 10))
        self._trajectory_points = np.empty((0, 0, 3))

    def set_trajectory(self, states: np.ndarray) -> None:
        """Follow ``states`` (n, 10) [rad] from now on (resampled, control points cached)."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        self.trajectory = resample(states, self.options.trajectory_samples)
        self._trajectory_points = self.distances.control_points(self.trajectory)

    def local_goal(self, x: np.ndarray, clearance_m: float) -> int:
        """Index of the furthest waypoint reachable within the clearance ball, or -1."""
        o = self.options
        points = self.distances.control_points(x[None])[0]
        moved = np.linalg.norm(self._trajectory_points - points[None], axis=-1).max(axis=1)
        ok = np.flatnonzero(moved <= clearance_m - o.collision_threshold_m + o.lookahead_margin_m)
        return int(ok[-1]) if ok.size else -1

    def command(self, x: np.ndarray) -> FollowerStep:
        """The next robot increment from state ``x`` (10,)."""
        o = self.options
        if len(self.trajectory) == 0:
            raise ValueError("no trajectory to follow: call set_trajectory first")
        h = o.gradient_step_rad
        du = np.zeros((13, 6))
        du[1:7] = h * np.eye(6)
        du[7:] = -h * np.eye(6)
        moved = self.dynamics(np.repeat(x[None], 13, axis=0), du)
        d = self.distances.clearance(moved, pairs=self.pairs)
        d0 = float(d[0])
        k = self.local_goal(x, d0)
        goal = x[:6] if k < 0 else self.trajectory[k, :6]
        diff = x[:6] - goal
        A = 1.0 + o.attractive_weight * float(diff @ diff)
        r = np.maximum(d - o.collision_threshold_m, o.min_repulsive_argument_m)
        B = 1.0 + o.repulsive_weight * r
        grad_A = 2.0 * o.attractive_weight * diff
        grad_B = (B[1:7] - B[7:]) / (2.0 * h)
        grad = grad_A / B[0] - A * grad_B / B[0] ** 2
        step = -o.gain * o.time_step_s * grad
        norm = float(np.linalg.norm(step))
        if norm > o.max_speed_rad:
            step *= o.max_speed_rad / norm
        return FollowerStep(step, k, d0, A / float(B[0]))
