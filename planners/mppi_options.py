"""`MPPIOptions`: the settings of the MPPI baseline, with their units."""

from __future__ import annotations

from dataclasses import dataclass, field

from planners.vector_field import VectorFieldOptions
from toolkit import UnknownNameError

GOAL_METRICS: tuple[str, ...] = ("robot", "state")


@dataclass(frozen=True)
class MPPIOptions:
    """Settings of `planners.mppi.MPPIPlanner` (defaults: the original's where it had them).

    Attributes:
        samples: Rollouts per iteration ``K``.
        noise_variance_rad2: Control noise covariance ``sigma^2`` (times identity) [rad^2].
        temperature: ``lambda`` of the sample weights [cost units].
        action_smoothing: ``alpha``: fraction of the weighted noise added to the nominal [1].
        control_limit_rad: Largest robot joint increment of a sampled control per step (the
            nominal and the executed steps are not bounded by it, as in the original) [rad].
        waypoint_density_per_rad: The nominal's waypoints along the guide are about
            ``1 / density`` apart in the robot's joints, one control each, so the horizon is
            about the guide's remaining length times the density (`planners.mppi_guide`) [1/rad].
        max_horizon: Longest horizon [steps] (the original had no cap).
        weight_goal: Goal convergence weight [cost/rad].
        goal_metric: Distance of the goal convergence cost: ``robot`` (the robot's 6 joints,
            the original's state) or ``state`` (all 10 angles).
        weight_path_length: Path length weight [cost per rad of realized robot joint motion].
        weight_collision: Collision weight [cost/step].
        collision_threshold_m: Collision threshold ``d_0`` [m].
        collision_cutoff_m: Pairs whose bounding spheres are farther apart than this count with
            that lower bound instead of their exact distance (cost at most
            ``d_0 / cutoff`` per step there) [m]; see `NumpyDistances.clearance`.
        collision_skip_mount: Leave pairs with the robot's mount out of the collision cost.
        weight_contact: Contact residual weight [cost/step].
        contact_pos_scale_m: Position mismatch counted as one unit [m].
        contact_rot_scale_rad: Orientation mismatch counted as one unit [rad].
        weight_rom: Range-of-motion weight [cost/step per margin].
        rom_margin_rad: Width of the penalised band inside each ROM limit [rad].
        human_ik_orientation_weight_m: Orientation weight of the arm's IK when it follows the
            robot [m/rad] (the original's PyBullet IK weighed a radian as a metre).
        human_ik_damping: Damping of the arm's damped-least-squares IK steps, added to
            ``J^T J`` [1] (PyBullet's IK, Buss's damped least squares: lambda = 0.6, squared).
        rollout_human_ik_iterations: Human IK steps per rollout step (the original's 50).
        rollout_robot_iterations: Robot re-solve steps per rollout step (0: none).
        execute_human_ik_iterations: Human IK steps (at most) of an executed step.
        reference_waypoints: Waypoints of the original's initial trajectory
            (`NominalGuide.reference_path`; 2: the straight line to the goal in the robot's
            joints).
        replan_every_steps: Executed steps between two MPPI iterations.
        iterations_per_replan: MPPI iterations at each replan.
        goal_tolerance_m: Success radius of ``grasp_robot`` around the goal's grasp point [m].
        final_approach: Append the goal state once within the tolerance (see `planners.mppi`).
        follower: Vector-field follower settings.
    """

    samples: int = 500
    noise_variance_rad2: float = 0.005
    temperature: float = 0.5
    action_smoothing: float = 0.5
    control_limit_rad: float = 0.05
    waypoint_density_per_rad: float = 5.0
    max_horizon: int = 30
    weight_goal: float = 1000.0
    goal_metric: str = "robot"
    weight_path_length: float = 600.0
    weight_collision: float = 300.0
    collision_threshold_m: float = 0.01
    collision_cutoff_m: float = 0.1
    collision_skip_mount: bool = True
    weight_contact: float = 30.0
    contact_pos_scale_m: float = 0.01
    contact_rot_scale_rad: float = 0.1
    weight_rom: float = 100.0
    rom_margin_rad: float = 0.05
    human_ik_orientation_weight_m: float = 1.0
    human_ik_damping: float = 0.36
    rollout_human_ik_iterations: int = 50
    rollout_robot_iterations: int = 1
    execute_human_ik_iterations: int = 50
    reference_waypoints: int = 5
    replan_every_steps: int = 3
    iterations_per_replan: int = 1
    goal_tolerance_m: float = 0.05
    final_approach: bool = True
    follower: VectorFieldOptions = field(default_factory=VectorFieldOptions)

    def __post_init__(self) -> None:
        if self.goal_metric not in GOAL_METRICS:
            raise UnknownNameError("goal metric", self.goal_metric, GOAL_METRICS)
        if self.samples < 2:
            raise ValueError(f"need at least 2 samples, got {self.samples}")
        if self.noise_variance_rad2 <= 0 or self.temperature <= 0:
            raise ValueError("noise variance and temperature must be positive")
        if not 0.0 < self.action_smoothing <= 1.0:
            raise ValueError(f"action smoothing must be in (0, 1], got {self.action_smoothing}")
        if self.control_limit_rad <= 0 or self.goal_tolerance_m <= 0:
            raise ValueError("control limit and goal tolerance must be positive")
        if self.max_horizon < 2 or self.waypoint_density_per_rad <= 0:
            raise ValueError("max_horizon must be at least 2 and the waypoint density positive")
        if self.human_ik_damping < 0 or self.human_ik_orientation_weight_m < 0:
            raise ValueError("the arm's IK damping and orientation weight must not be negative")
        if self.rollout_human_ik_iterations < 1 or self.execute_human_ik_iterations < 1:
            raise ValueError("the arm must follow: human IK iterations must be at least 1")
        if self.replan_every_steps < 1 or self.iterations_per_replan < 1:
            raise ValueError("replan_every_steps and iterations_per_replan must be at least 1")
