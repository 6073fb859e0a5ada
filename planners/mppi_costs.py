"""`RolloutCost`: the cost terms of MPPI's rollouts (weights and units in `MPPIOptions`).

- goal convergence: ``|q_R,H - q_R,goal|`` [rad] of the rollout's last state
  (``goal_metric="state"`` measures all 10 angles instead);
- path length: ``sum_t |q_R,t - q_R,t-1|`` [rad] of the rollout's robot joints. The original
  summed the commanded increments; the arm clamps part of a command away, so the realized motion
  is what the path costs, and only the robot's: near the shoulder's coordinate singularity
  (flexion and external-rotation axes aligned at 90 degrees of abduction) small grasp motions
  swing both arm angles by tenths of a radian, which as path length stalled the planner;
- collision (threshold ``d_0``): per step ``d_0 / d`` above the threshold (the original's),
  ``1 + (d_0 - d) / d_0`` below it, with ``d`` the smallest conservative distance of the checked
  collision pairs from `NumpyDistances` (capsules and spheres that contain the bodies, exact
  primitives for the scene: a lower bound of coal's distances). Pairs farther apart than
  ``collision_cutoff_m`` by their bounding spheres count with that bound. Pairs with the robot's
  own mount may be left out: the UR5's upper arm sits close above its pedestal at rest, closer
  still for the bounding capsules, which would pin the smallest distance below the threshold and
  hide every other pair; executed states still check them on the meshes;
- contact residual (ours): ``|e_pos| / pos_scale + |e_rot| / rot_scale`` per step of the grasp
  mismatch left after the arm has followed the commanded robot pose: the part of the command the
  arm cannot follow;
- range of motion (ours): ``sum_j`` per step of how deep ``q_H`` lies inside a band of
  ``rom_margin_rad`` at each ROM limit, in units of the band (the band ends at the goal where the
  goal is closer to the limit);
- the standard MPPI control cost ``|lambda sum_t U_t Sigma^-1 eps_t|`` (as in the original).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from planners.mppi_options import MPPIOptions

if TYPE_CHECKING:
    from toolkit.geometry import NumpyDistances


@dataclass(frozen=True)
class RolloutCosts:
    """Cost terms (K,) of a batch of rollouts, and their sum."""

    goal: np.ndarray
    path_length: np.ndarray
    collision: np.ndarray
    contact: np.ndarray
    rom: np.ndarray
    perturbation: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return (
            self.goal + self.path_length + self.collision + self.contact + self.rom
        ) + self.perturbation


class RolloutCost:
    """The cost of rollouts (see the module docstring).

    Args:
        distances: The model's conservative batched distances (`NumpyDistances`).
        pairs: The collision pairs the cost checks (None: all).
        x_lower, x_upper: The state's limits (10,) [rad].
        options: The MPPI settings (weights and scales).
    """

    def __init__(
        self,
        distances: NumpyDistances,
        pairs: np.ndarray | None,
        x_lower: np.ndarray,
        x_upper: np.ndarray,
        options: MPPIOptions,
    ) -> None:
        self.distances = distances
        self.pairs = pairs
        self._lo, self._hi = x_lower[6:].copy(), x_upper[6:].copy()
        self.options = options

    def goal_distance(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Distance (N,) [rad] of states (N, 10) to the goal: the robot's 6 angles (``goal_metric``
        ``robot``, the original's) or all 10 (``state``)."""
        d = x - goal
        if self.options.goal_metric == "robot":
            d = d[:, :6]
        return np.linalg.norm(d, axis=-1)

    def __call__(
        self,
        x0: np.ndarray,
        states: np.ndarray,
        e_pos: np.ndarray,
        e_rot: np.ndarray,
        goal: np.ndarray,
        U: np.ndarray,
        eps: np.ndarray,
    ) -> RolloutCosts:
        """Cost terms of rollouts from ``x0``: states (K, H, 10), grasp mismatches (K, H), the
        nominal controls ``U`` (H, 6) and the (bounded) noise ``eps`` (K, H, 6)."""
        o = self.options
        K, H, _ = states.shape
        goal_cost = o.weight_goal * self.goal_distance(states[:, -1], goal)
        q_R = states[..., :6]
        prev = np.concatenate([np.broadcast_to(x0[:6], (K, 1, 6)), q_R[:, :-1]], axis=1)
        path = o.weight_path_length * np.linalg.norm(q_R - prev, axis=-1).sum(axis=1)
        d = self.distances.clearance(states.reshape(-1, 10), o.collision_cutoff_m, self.pairs)
        d = d.reshape(K, H)
        d0 = o.collision_threshold_m
        per_step = np.where(d > d0, d0 / np.maximum(d, d0), 1.0 + (d0 - d) / d0)
        collision = o.weight_collision * per_step.sum(axis=1)
        contact = o.weight_contact * (
            e_pos / o.contact_pos_scale_m + e_rot / o.contact_rot_scale_rad
        ).sum(axis=1)
        q_H = states[..., 6:]
        m = o.rom_margin_rad
        lo = np.minimum(self._lo + m, goal[6:])
        hi = np.maximum(self._hi - m, goal[6:])
        depth = np.maximum(lo - q_H, 0.0) + np.maximum(q_H - hi, 0.0)
        rom = o.weight_rom * depth.sum(axis=(1, 2)) / m
        inv_var = 1.0 / o.noise_variance_rad2
        perturbation = np.abs(o.temperature * inv_var * np.einsum("tj,ktj->k", U, eps))
        return RolloutCosts(goal_cost, path, collision, contact, rom, perturbation)
