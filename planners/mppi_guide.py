"""`NominalGuide`: where MPPI's nominal controls come from, as in the original.

The guide is a path of states: first the original's initial trajectory
(`NominalGuide.reference_path`: ``q_H`` interpolated to the goal, the robot held in closed form),
then the previous nominal rollout. Each replan resamples it finely, takes it from its waypoint
nearest the current state on, appends the goal, and keeps waypoints about
``1 / waypoint_density_per_rad`` apart in the robot's joints (`spaced_waypoints`): the nominal
controls are their differences, one per waypoint (the last 0), so the horizon is the number of
waypoints (at most ``max_horizon``; the original had no cap) and the nominal reaches the goal. The
samples around it are bounded by the control limit (`planners.mppi_update`), the nominal is not.
"""

from __future__ import annotations

import numpy as np

from planners.mppi_options import MPPIOptions
from planners.vector_field import resample
from toolkit import CoupledSystem
from toolkit.projectors import AnalyticProjector

RESAMPLED_WAYPOINTS = 500  # the original's fine resampling of a guide before spacing it


def spaced_waypoints(path: np.ndarray, spacing: float) -> np.ndarray:
    """The first point of ``path`` (m, d), then from each kept point the last one still within
    ``spacing`` of it (the next one if none is), and the last point [same units as ``path``]."""
    kept = [0]
    while kept[-1] < len(path) - 1:
        i = kept[-1]
        far = np.flatnonzero(np.linalg.norm(path[i + 1 :] - path[i], axis=1) > spacing)
        if far.size == 0:
            kept.append(len(path) - 1)
        else:
            kept.append(i + max(int(far[0]), 1))
    return path[kept]


class NominalGuide:
    """The initial guide and the nominal controls along a guide (see the module docstring)."""

    def __init__(self, system: CoupledSystem, options: MPPIOptions) -> None:
        self.ik = system.ik
        self.analytic = AnalyticProjector(system.model, system.constraint, system.ik)
        self.options = options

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

    def controls(self, x: np.ndarray, guide: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Nominal controls (H, 6) [rad] from ``x`` along ``guide`` (m, 10) to ``goal``.

        The guide resampled to `RESAMPLED_WAYPOINTS`, from its waypoint nearest ``x`` (robot
        angles) on, after ``x`` and before ``goal`` (unless it ends there), spaced by
        `spaced_waypoints`; the controls are the differences of those waypoints, then 0.
        """
        o = self.options
        fine = resample(guide[:, :6], RESAMPLED_WAYPOINTS)
        k = int(np.argmin(np.linalg.norm(fine - x[:6], axis=1)))
        path = [x[None, :6], fine[k:]]
        if np.abs(fine[-1] - goal[:6]).max() > 0.0:
            path.append(goal[None, :6])
        W = spaced_waypoints(np.concatenate(path), 1.0 / o.waypoint_density_per_rad)
        U = np.diff(np.concatenate([W, W[-1:]]), axis=0)
        return U[: o.max_horizon]
