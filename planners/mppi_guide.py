"""`NominalGuide`: where MPPI's nominal controls come from.

Each replan walks a guide path at the control limit from its waypoint nearest the current state.
The first guide is the original's initial trajectory (`NominalGuide.reference_path`: ``q_H``
interpolated to the goal, the robot held in closed form); later ones are the previous nominal
rollout, then the goal, as the original did. Horizon: ``initial_horizon`` at first, then
``max(floor(|x_goal - x| * density), min_horizon)``, at most ``max_horizon``.
"""

from __future__ import annotations

import math

import numpy as np

from planners.mppi_options import MPPIOptions
from toolkit import CoupledSystem
from toolkit.projectors import AnalyticProjector


class NominalGuide:
    """The guide path, the nominal controls that walk it, and the horizon."""

    def __init__(self, system: CoupledSystem, options: MPPIOptions) -> None:
        self.ik = system.ik
        self.analytic = AnalyticProjector(system.model, system.constraint, system.ik)
        self.options = options

    def horizon(self, goal_distance_rad: float) -> int:
        """``max(floor(distance * density), min_horizon)``, at most ``max_horizon`` [steps]."""
        o = self.options
        n = math.floor(goal_distance_rad * o.waypoint_density_per_rad)
        return int(min(max(n, o.min_horizon), o.max_horizon))

    def reference_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The original's initial trajectory (its ``get_init_traj_from_q_H``): waypoints (n, 10).

        ``q_H`` linearly interpolated from the start to the goal at ``reference_waypoints``
        points, the robot at each held by the closed-form IK on the start's branch, unwrapped to
        the previous waypoint's robot angles; no validity test (it only seeds MPPI's nominal
        controls). Waypoints the robot cannot hold so are skipped; the goal ends the path.
        """
        n = self.options.reference_waypoints
        out = [np.asarray(start, dtype=float)]
        for s in np.linspace(0.0, 1.0, max(n, 2))[1:-1]:
            q_H = (1.0 - s) * start[6:] + s * goal[6:]
            T = self.analytic.transform_grasp_human_to_world(q_H)
            q_R = self.ik.same_branch(T, out[-1][:6])
            if q_R is not None:
                out.append(np.concatenate([q_R, q_H]))
        out.append(np.asarray(goal, dtype=float))
        return np.array(out)

    def controls(self, x: np.ndarray, guide: np.ndarray, horizon: int) -> np.ndarray:
        """Controls (H, 6) that follow ``guide`` (m, 10) from its waypoint nearest ``x`` on.

        The robot path ``q_R(x)``, then the guide's robot angles after its waypoint nearest ``x``
        (10-D distance), is walked at the control limit (the largest joint moving
        ``control_limit_rad`` per step) for ``horizon`` steps; past its end the controls are 0.
        """
        limit = self.options.control_limit_rad
        k = int(np.argmin(np.linalg.norm(guide - x, axis=1)))
        P = np.concatenate([x[None, :6], guide[k + 1 :, :6]], axis=0)
        seg = np.abs(np.diff(P, axis=0)).max(axis=1) if len(P) > 1 else np.zeros(0)
        s = np.concatenate([[0.0], np.cumsum(seg)])  # max-abs arc length [rad]
        s_new = np.minimum(limit * np.arange(horizon + 1), s[-1])
        Q = np.stack([np.interp(s_new, s, P[:, j]) for j in range(6)], axis=1)
        return np.clip(np.diff(Q, axis=0), -limit, limit)
