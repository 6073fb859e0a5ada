"""`MPPIUpdate`: one MPPI iteration: sample controls around the nominal, roll out, weigh, update.

From state ``x`` with nominal controls ``U`` (H, 6): K noise sequences ``eps ~ N(0, sigma^2 I)``
(the last one zero, so that the nominal, clipped like every sample, is one of them),
``V = clip(U + eps)`` to the control limit, ``eps <- V - U``, rollouts, costs ``S_k``, weights
``w_k ~ exp(-(S_k - min S) / lambda)``, then ``U <- U + alpha sum_k w_k eps_k`` (action smoothing
``alpha``), and the new nominal's rollout with the arm's IK converged. As in the original, only the
samples are bounded: the nominal keeps the guide's waypoint steps (`planners.mppi_guide`), so its
rollout, which the follower tracks, reaches toward the goal.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from planners.mppi_costs import RolloutCost
from planners.mppi_dynamics import ArmFollowingDynamics
from planners.mppi_options import MPPIOptions


class Iteration(NamedTuple):
    """What one MPPI iteration returns.

    Attributes:
        controls: The updated nominal controls (H, 6) [rad].
        nominal: The updated nominal's rollout (H + 1, 10), starting at the iteration's state
            (the arm's IK converged at each step).
        nominal_cost: Its total cost.
        goal_cost: Its goal convergence cost.
        best_sample_cost: The lowest total cost among the samples.
    """

    controls: np.ndarray
    nominal: np.ndarray
    nominal_cost: float
    goal_cost: float
    best_sample_cost: float


class MPPIUpdate:
    """One MPPI iteration (see the module docstring)."""

    def __init__(
        self, dynamics: ArmFollowingDynamics, cost: RolloutCost, options: MPPIOptions
    ) -> None:
        self.dynamics = dynamics
        self.cost = cost
        self.options = options

    def __call__(
        self, x: np.ndarray, U: np.ndarray, goal: np.ndarray, rng: np.random.Generator
    ) -> Iteration:
        """Update the nominal controls ``U`` (H, 6) from state ``x`` toward ``goal``."""
        o = self.options
        K, (H, _) = o.samples, U.shape
        limit = o.control_limit_rad
        eps = rng.standard_normal((K, H, 6)) * math.sqrt(o.noise_variance_rad2)
        eps[-1] = 0.0
        V = np.clip(U[None] + eps, -limit, limit)
        eps = V - U[None]
        states, e_pos, e_rot = self.dynamics.rollout(x, V)
        total = self.cost(x, states, e_pos, e_rot, goal, U, eps).total
        w = np.exp(-(total - total.min()) / o.temperature)
        w /= w.sum()
        U_new = U + o.action_smoothing * np.einsum("k,ktj->tj", w, eps)
        n_states, n_pos, n_rot = self.dynamics.rollout(x, U_new[None], converged=True)
        c = self.cost(x, n_states, n_pos, n_rot, goal, U_new, np.zeros((1, H, 6)))
        nominal = np.concatenate([x[None], n_states[0]], axis=0)
        return Iteration(U_new, nominal, float(c.total[0]), float(c.goal[0]), float(total.min()))
