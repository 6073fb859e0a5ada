"""`StepExecutor`: MPPI's commands executed for real, every executed waypoint certified.

Each executed step commands a robot increment through the dynamics with a converged human IK (the
follower's command as it is, its norm capped by the follower's maximum speed: the original
executed it so; MPPI's control limit bounds only the sampled controls), then projects the state
exactly (analytic projector by
default: keeps ``q_H``, re-solves ``q_R`` in closed form on the nearest branch), densifies the step
and checks every new waypoint with the full validity test (meshes); a step that fails, or changes
the robot's IK branch, is not executed.
"""

from __future__ import annotations

import numpy as np

from planners.mppi_dynamics import ArmFollowingDynamics
from planners.mppi_options import MPPIOptions
from planners.result import densify_path
from toolkit import CoupledSystem
from toolkit.projectors import Projector
from toolkit.robot_ik import branch_flags
from toolkit.validity import MemoizedValidity, ValidityChecker


class StepExecutor:
    """Executes robot increments and segments to a state (see the module docstring).

    Attributes:
        projection_calls, projection_successes: Projections of executed steps, and successes.
    """

    def __init__(
        self,
        system: CoupledSystem,
        dynamics: ArmFollowingDynamics,
        projector: Projector,
        validity: ValidityChecker | MemoizedValidity,
        options: MPPIOptions,
    ) -> None:
        self.dynamics = dynamics
        self.projector = projector
        self.densify_projector = system.projector("analytic")  # as `planners.plan` densifies
        self.validity = validity
        self.step_rad = system.scene.tolerances.max_step_rad
        self.options = options
        self.projection_calls = 0
        self.projection_successes = 0

    def step(
        self, x: np.ndarray, dq_R: np.ndarray, branch: np.ndarray | None = None
    ) -> tuple[list[np.ndarray] | None, str]:
        """Apply a robot increment for real: follow, project, densify, check every waypoint.

        ``branch``: the robot's IK branch flags the step must keep (None: any). Returns the new
        waypoints (the last is the new state) or None and why not.
        """
        o = self.options
        commanded, _, _ = self.dynamics(
            x[None],
            np.asarray(dq_R, dtype=float)[None],
            o.execute_human_ik_iterations,
            0,
            step_tol_rad=1e-10,
        )
        self.projection_calls += 1
        r = self.projector.project(commanded[0])
        if not r.success:
            return None, f"projection failed ({r.reason})"
        self.projection_successes += 1
        if branch is not None and np.any(branch_flags(r.x[:6]) != branch):
            return None, "the projection changed the robot's IK branch"
        return self.segment(x, r.x)

    def segment(self, x: np.ndarray, y: np.ndarray) -> tuple[list[np.ndarray] | None, str]:
        """The densified segment from ``x`` to ``y`` (without ``x``) if every waypoint of it is
        valid, else None and why not."""
        dense = densify_path(np.stack([x, y]), self.densify_projector, self.step_rad)
        if dense is None:
            return None, "the step could not be densified within the step bound"
        for w in dense[1:]:
            v = self.validity.is_valid(w)
            if not v.valid:
                return None, f"{v.reason} ({v.detail})"
        return list(dense[1:]), ""
