"""Constrained MPPI with vector-field tracking: the original Manip4Care planner, as a baseline.

The "clamp by human" variant of the original system on our model, validity rules and result type.

**Dynamics** (`MPPIPlanner.dynamics`, batched over the K rollouts). Controls are robot joint
increments ``u`` (6,), at most ``control_limit_rad`` per joint and step: ``q_R <- clip(q_R + u)``
to the robot's limits; the arm follows the grasp: damped-least-squares steps of the human IK
(`BatchedKinematics.human_ik`, position first with the orientation weighted by
``human_ik_orientation_weight_m`` = 0.2 m/rad, clipped to the range of motion, warm-started at the
previous ``q_H``) toward the robot's ``grasp_robot`` pose; then one damped-least-squares step of
the robot toward the arm's ``grasp_human`` pose, as the original re-solved the robot after the
human (robot FK, human IK, human FK, robot IK). With the handshake projector's 0.05 m/rad the arm
matches the grasp position alone and leaves the wrist to follow whatever orientation results:
0.05 rad robot commands then move the robot by 0.14 rad (median, largest joint) instead of 0.08,
and 24 of 30 benchmark queries were solved instead of 29 (see `eval.bench_mppi`).

**One MPPI iteration** from state ``x`` with nominal controls ``U`` (H, 6): K noise sequences
``eps ~ N(0, sigma^2 I)`` (the last one zero), ``V = clip(U + eps)``, rollouts, costs ``S_k``,
weights ``w_k ~ exp(-(S_k - min S) / lambda)``, then ``U <- U + alpha sum_k w_k eps_k`` (action
smoothing ``alpha``). Horizon: ``initial_horizon`` (15) at first, then
``max(floor(|x_goal - x| * 5), 2)`` (at most ``max_horizon``). The first nominal controls walk
the original's initial trajectory (`reference_path`: ``q_H`` interpolated to the goal at 5
points, the robot held in closed form) at the control limit; later ones walk the previous nominal
rollout from its waypoint nearest the current state, then on to the goal, as the original did.

**Costs** of a rollout (weights and units in `MPPIOptions`):

- goal convergence (original weight 1000): ``|q_R,H - q_R,goal|`` [rad] of the rollout's last
  state (``goal_metric="state"`` measures all 10 angles instead);
- path length (original weight 600): ``sum_t |q_R,t - q_R,t-1|`` [rad] of the rollout's robot
  joints. The original summed the commanded increments; the arm clamps part of a command away, so
  the realized motion is what the path costs, and only the robot's: near the shoulder's coordinate
  singularity (flexion and external-rotation axes aligned at 90 degrees of abduction) small grasp
  motions swing both arm angles by tenths of a radian, which as path length stalled the planner;
- collision (original weight 300, threshold ``d_0 = 0.01 m``): per step ``d_0 / d`` above the
  threshold (original), ``1 + (d_0 - d) / d_0`` below it, with ``d`` the smallest proxy distance
  of the checked collision pairs from `CollisionProxy` (capsules and spheres that contain the
  bodies, exact primitives for the scene; a lower bound of coal's distances, by 1 cm at the
  median). Pairs farther apart than ``collision_cutoff_m`` (0.1 m) by their bounding spheres
  count with that bound. Pairs with the robot's own mount are left out of this cost: the UR5's
  upper arm sits 3 cm above its pedestal at rest, under 1 cm for the proxy, which would pin the
  smallest distance below the threshold and hide every other pair; executed states still check
  them on the meshes;
- contact residual (ours, 30 per step): ``|e_pos| / 0.01 m + |e_rot| / 0.1 rad`` of the grasp
  mismatch left after the arm has followed the commanded robot pose: the part of the command the
  arm cannot follow;
- range of motion (ours, 100 per step): ``sum_j`` of how deep ``q_H`` lies inside a 0.05 rad band
  at each ROM limit, in units of the band (the band ends at the goal where the goal is closer to
  the limit);
- the standard MPPI control cost ``|lambda sum_t U_t Sigma^-1 eps_t|`` (as in the original).

**Execution.** The vector-field follower (`planners.vector_field`, the original's parameters)
tracks MPPI's nominal rollout (the original appended the goal to it; toward a goal the arm cannot
follow straight, that pulled the follower into commands the clamp cancels). Each executed step
commands the follower's robot increment (clipped to the control limit) through the same dynamics
with a converged human IK, then projects the state exactly (analytic projector by default: keeps
``q_H``, re-solves ``q_R`` in closed form on the nearest branch), densifies the step and checks
every new waypoint with the full validity test (meshes); a step that fails, or changes the
robot's IK branch, is not executed and forces a fresh MPPI iteration. MPPI replans every
``replan_every_steps`` executed steps (the original replanned every 5 s of wall time; a step
count keeps runs deterministic for a seed). Success, as in the original: ``grasp_robot`` within
``goal_tolerance_m`` (0.05 m) of the goal's grasp point and every waypoint valid; the original
then commanded the goal configuration, as ``final_approach`` does here (its densified segment
must be valid too, else the path ends where the tolerance was met). Failure when the time limit
(default 30 s) is reached.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, field

import numpy as np

from planners.batched_kinematics import BatchedKinematics
from planners.collision_proxy import CollisionProxy
from planners.crrtc import SearchResult
from planners.result import densify_path
from planners.vector_field import VectorFieldFollower, VectorFieldOptions
from toolkit import CoupledModel, CoupledSystem, UnknownNameError
from toolkit.projectors import Projector
from toolkit.robot_ik import branch_flags
from toolkit.validity import MemoizedValidity, ValidityChecker

DEFAULT_TIME_LIMIT_S = 30.0
GOAL_METRICS: tuple[str, ...] = ("robot", "state")
_GEOMETRY: weakref.WeakKeyDictionary[CoupledModel, tuple[BatchedKinematics, CollisionProxy]] = (
    weakref.WeakKeyDictionary()
)


def batched_geometry(model: CoupledModel) -> tuple[BatchedKinematics, CollisionProxy]:
    """The batched kinematics and collision proxy of a model, built once per model."""
    found = _GEOMETRY.get(model)
    if found is None:
        kinematics = BatchedKinematics(model)
        found = (kinematics, CollisionProxy(model, kinematics))
        _GEOMETRY[model] = found
    return found


@dataclass(frozen=True)
class MPPIOptions:
    """Settings of `MPPIPlanner` (defaults: the original's where it had them, see the module).

    Attributes:
        samples: Rollouts per iteration ``K``.
        noise_variance_rad2: Control noise covariance ``sigma^2`` (times identity) [rad^2].
        temperature: ``lambda`` of the sample weights [cost units].
        action_smoothing: ``alpha``: fraction of the weighted noise added to the nominal [1].
        control_limit_rad: Largest robot joint increment per step [rad].
        initial_horizon: Horizon of the first iteration [steps].
        waypoint_density_per_rad: Later horizons are ``floor(|q_goal - q| * density)`` [1/rad].
        min_horizon, max_horizon: Bounds of that horizon [steps] (the original had no upper one).
        weight_goal: Goal convergence weight [cost/rad].
        goal_metric: Distance of the goal convergence cost and the horizon: ``robot`` (the
            robot's 6 joints, the original's state) or ``state`` (all 10 angles).
        weight_path_length: Path length weight [cost per rad of realized robot joint motion].
        weight_collision: Collision weight [cost/step].
        collision_threshold_m: Collision threshold ``d_0`` [m].
        collision_cutoff_m: Pairs whose bounding spheres are farther apart than this count with
            that lower bound instead of their exact proxy distance (cost at most
            ``d_0 / cutoff`` per step there) [m]; see `CollisionProxy.clearance`.
        collision_skip_mount: Leave pairs with the robot's mount out of the collision cost.
        weight_contact: Contact residual weight [cost/step].
        contact_pos_scale_m: Position mismatch counted as one unit [m].
        contact_rot_scale_rad: Orientation mismatch counted as one unit [rad].
        weight_rom: Range-of-motion weight [cost/step per margin].
        rom_margin_rad: Width of the penalised band inside each ROM limit [rad].
        human_ik_orientation_weight_m: Orientation weight of the arm's IK when it follows the
            robot [m/rad] (position first; see the module docstring).
        rollout_human_ik_iterations: Human IK steps per rollout step.
        rollout_robot_iterations: Robot re-solve steps per rollout step (0: none).
        execute_human_ik_iterations: Human IK steps (at most) of an executed step.
        reference_waypoints: Waypoints of the original's initial trajectory (`reference_path`;
            2: the straight line to the goal in the robot's joints).
        replan_every_steps: Executed steps between two MPPI iterations.
        iterations_per_replan: MPPI iterations at each replan.
        goal_tolerance_m: Success radius of ``grasp_robot`` around the goal's grasp point [m].
        final_approach: Append the goal state once within the tolerance (see the module).
        follower: Vector-field follower settings.
    """

    samples: int = 500
    noise_variance_rad2: float = 0.005
    temperature: float = 0.5
    action_smoothing: float = 0.5
    control_limit_rad: float = 0.05
    initial_horizon: int = 15
    waypoint_density_per_rad: float = 5.0
    min_horizon: int = 2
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
    human_ik_orientation_weight_m: float = 0.2
    rollout_human_ik_iterations: int = 2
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
        if not 1 <= self.min_horizon <= self.max_horizon or self.initial_horizon < 1:
            raise ValueError("horizons must satisfy 1 <= min_horizon <= max_horizon")
        if self.rollout_human_ik_iterations < 1 or self.execute_human_ik_iterations < 1:
            raise ValueError("the arm must follow: human IK iterations must be at least 1")
        if self.replan_every_steps < 1 or self.iterations_per_replan < 1:
            raise ValueError("replan_every_steps and iterations_per_replan must be at least 1")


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


@dataclass(frozen=True)
class IterationRecord:
    """One MPPI iteration: where, how long a horizon, and the nominal rollout's costs."""

    step: int  # executed steps so far
    horizon: int  # [steps]
    distance: float  # goal distance of the state the iteration started from [rad]
    nominal_cost: float
    goal_cost: float
    best_sample_cost: float


class MPPIPlanner:
    """Constrained MPPI ("clamp by human") with a vector-field follower (see the module docstring).

    Args:
        system: The scene's coupled system.
        projector: Projector of executed steps (default: analytic).
        options: Settings.
        validity: The query's validity checker (a `MemoizedValidity` lets certification reuse it).
    """

    def __init__(
        self,
        system: CoupledSystem,
        projector: Projector | None = None,
        options: MPPIOptions | None = None,
        validity: ValidityChecker | MemoizedValidity | None = None,
    ) -> None:
        self.system = system
        self.options = options or MPPIOptions()
        self.projector = projector or system.projector("analytic")
        self.densify_projector = system.projector("analytic")  # as `finish` densifies
        self.validity = validity or MemoizedValidity(system.validity)
        self.kinematics, self.proxy = batched_geometry(system.model)
        self._cost_pairs = (
            self.proxy.pairs_without("mount") if self.options.collision_skip_mount else None
        )
        self.follower = VectorFieldFollower(
            self.proxy, self._follow, self.options.follower, pairs=self._cost_pairs
        )
        m = system.model
        self._lo, self._hi = m.x_lower.copy(), m.x_upper.copy()
        self.history: list[IterationRecord] = []
        self.projection_calls = 0
        self.projection_successes = 0
        self.rejected_steps = 0
        self._flags: np.ndarray | None = None  # the start's IK branch, set by `solve`

    # -- dynamics --------------------------------------------------------------------------------
    def dynamics(
        self,
        x: np.ndarray,
        u: np.ndarray,
        human_iterations: int,
        robot_iterations: int,
        step_tol_rad: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States (N, 10) after robot increments ``u`` (N, 6) [rad], and the grasp mismatch.

        Returns ``(x_next, e_pos_m, e_rot_rad)``: the mismatch (N,) between the commanded robot
        grasp pose and the arm's after it followed, before the robot re-solve. Rollouts run a
        fixed number of IK steps (``step_tol_rad = 0``); an executed step stops the human IK once
        its steps fall below ``step_tol_rad``.
        """
        kin = self.kinematics
        out = np.array(x, dtype=float)
        out[:, :6] = np.clip(out[:, :6] + u, self._lo[:6], self._hi[:6])
        R_r, p_r = kin.grasp_robot_pose(out)
        ik = kin.human_ik(
            out,
            R_r,
            p_r,
            iterations=human_iterations,
            orientation_weight_m=self.options.human_ik_orientation_weight_m,
            tol_pos_m=0,
            tol_rot_rad=0,
            step_tol_rad=step_tol_rad,
        )
        out[:, 6:] = ik.q
        if robot_iterations > 0:
            rk = kin.robot_ik(
                out,
                ik.R,
                ik.p,
                iterations=robot_iterations,
                tol_pos_m=0,
                tol_rot_rad=0,
                evaluate_last=False,
            )
            out[:, :6] = rk.q
        return out, ik.pos_error_m, ik.rot_error_rad

    def _follow(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        o = self.options
        return self.dynamics(x, u, o.rollout_human_ik_iterations, o.rollout_robot_iterations)[0]

    def rollout(self, x0: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, ...]:
        """States (K, H, 10) and grasp mismatches (K, H) of control sequences ``V`` (K, H, 6)."""
        o = self.options
        K, H, _ = V.shape
        states = np.empty((K, H, 10))
        e_pos = np.empty((K, H))
        e_rot = np.empty((K, H))
        x = np.repeat(np.asarray(x0, dtype=float)[None], K, axis=0)
        for t in range(H):
            x, e_pos[:, t], e_rot[:, t] = self.dynamics(
                x, V[:, t], o.rollout_human_ik_iterations, o.rollout_robot_iterations
            )
            states[:, t] = x
        return states, e_pos, e_rot

    # -- costs -----------------------------------------------------------------------------------
    def costs(
        self,
        x0: np.ndarray,
        states: np.ndarray,
        V: np.ndarray,
        e_pos: np.ndarray,
        e_rot: np.ndarray,
        goal: np.ndarray,
        U: np.ndarray,
        eps: np.ndarray,
    ) -> RolloutCosts:
        """Cost terms of rollouts (see the module docstring); ``U`` is the nominal, ``eps`` the
        (bounded) noise."""
        o = self.options
        K, H, _ = V.shape
        goal_cost = o.weight_goal * self.goal_distance(states[:, -1], goal)
        q_R = states[..., :6]
        prev = np.concatenate([np.broadcast_to(x0[:6], (K, 1, 6)), q_R[:, :-1]], axis=1)
        path = o.weight_path_length * np.linalg.norm(q_R - prev, axis=-1).sum(axis=1)
        d = self.proxy.clearance(
            states.reshape(-1, 10), o.collision_cutoff_m, self._cost_pairs
        ).reshape(K, H)
        d0 = o.collision_threshold_m
        per_step = np.where(d > d0, d0 / np.maximum(d, d0), 1.0 + (d0 - d) / d0)
        collision = o.weight_collision * per_step.sum(axis=1)
        contact = o.weight_contact * (
            e_pos / o.contact_pos_scale_m + e_rot / o.contact_rot_scale_rad
        ).sum(axis=1)
        q_H = states[..., 6:]
        m = o.rom_margin_rad
        lo = np.minimum(self._lo[6:] + m, goal[6:])
        hi = np.maximum(self._hi[6:] - m, goal[6:])
        depth = np.maximum(lo - q_H, 0.0) + np.maximum(q_H - hi, 0.0)
        rom = o.weight_rom * depth.sum(axis=(1, 2)) / m
        inv_var = 1.0 / o.noise_variance_rad2
        perturbation = np.abs(o.temperature * inv_var * np.einsum("tj,ktj->k", U, eps))
        return RolloutCosts(goal_cost, path, collision, contact, rom, perturbation)

    # -- one MPPI iteration ----------------------------------------------------------------------
    def iterate(
        self, x: np.ndarray, U: np.ndarray, goal: np.ndarray, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, float, float, float]:
        """Update the nominal controls ``U`` (H, 6) from state ``x``.

        Returns ``(U_new, nominal_states (H + 1, 10), nominal_cost, nominal_goal_cost,
        best_sample_cost)``; the nominal states start with ``x``.
        """
        o = self.options
        K, (H, _) = o.samples, U.shape
        limit = o.control_limit_rad
        eps = rng.standard_normal((K, H, 6)) * math.sqrt(o.noise_variance_rad2)
        eps[-1] = 0.0  # the nominal itself is one of the samples
        V = np.clip(U[None] + eps, -limit, limit)
        eps = V - U[None]
        states, e_pos, e_rot = self.rollout(x, V)
        total = self.costs(x, states, V, e_pos, e_rot, goal, U, eps).total
        w = np.exp(-(total - total.min()) / o.temperature)
        w /= w.sum()
        U_new = np.clip(U + o.action_smoothing * np.einsum("k,ktj->tj", w, eps), -limit, limit)
        n_states, n_pos, n_rot = self.rollout(x, U_new[None])
        c = self.costs(x, n_states, U_new[None], n_pos, n_rot, goal, U_new, np.zeros((1, H, 6)))
        nominal = np.concatenate([x[None], n_states[0]], axis=0)
        return U_new, nominal, float(c.total[0]), float(c.goal[0]), float(total.min())

    def goal_distance(self, x: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Distance (N,) [rad] of states (N, 10) to the goal: the robot's 6 angles (``goal_metric``
        ``robot``, the original's) or all 10 (``state``)."""
        d = x - goal
        if self.options.goal_metric == "robot":
            d = d[:, :6]
        return np.linalg.norm(d, axis=-1)

    def horizon(self, x: np.ndarray, goal: np.ndarray) -> int:
        """``max(floor(|q_goal - q| * density), min_horizon)``, at most ``max_horizon``."""
        o = self.options
        n = math.floor(float(self.goal_distance(x[None], goal)[0]) * o.waypoint_density_per_rad)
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
        ik = self.system.ik
        for s in np.linspace(0.0, 1.0, max(n, 2))[1:-1]:
            q_H = (1.0 - s) * start[6:] + s * goal[6:]
            T = self.densify_projector.transform_grasp_human_to_world(q_H)
            q_R = ik.same_branch(T, out[-1][:6])
            if q_R is not None:
                out.append(np.concatenate([q_R, q_H]))
        out.append(np.asarray(goal, dtype=float))
        return np.array(out)

    def nominal_controls(self, x: np.ndarray, plan: np.ndarray, horizon: int) -> np.ndarray:
        """Controls (H, 6) that follow ``plan`` (m, 10) from its waypoint nearest ``x`` on.

        The robot path ``q_R(x)``, then the plan's robot angles after its waypoint nearest ``x``
        (10-D distance), is walked at the control limit (the largest joint moving
        ``control_limit_rad`` per step) for ``horizon`` steps; past its end the controls are 0.
        """
        limit = self.options.control_limit_rad
        k = int(np.argmin(np.linalg.norm(plan - x, axis=1)))
        P = np.concatenate([x[None, :6], plan[k + 1 :, :6]], axis=0)
        seg = np.abs(np.diff(P, axis=0)).max(axis=1) if len(P) > 1 else np.zeros(0)
        s = np.concatenate([[0.0], np.cumsum(seg)])  # max-abs arc length [rad]
        s_new = np.minimum(limit * np.arange(horizon + 1), s[-1])
        Q = np.stack([np.interp(s_new, s, P[:, j]) for j in range(6)], axis=1)
        return np.clip(np.diff(Q, axis=0), -limit, limit)

    # -- execution -------------------------------------------------------------------------------
    def execute(self, x: np.ndarray, dq_R: np.ndarray) -> tuple[list[np.ndarray] | None, str]:
        """Apply a robot increment for real: follow, project, densify, check every waypoint.

        Returns the new waypoints (the last is the new state) or None and why not.
        """
        o = self.options
        u = np.clip(dq_R, -o.control_limit_rad, o.control_limit_rad)
        commanded, _, _ = self.dynamics(
            x[None], u[None], o.execute_human_ik_iterations, 0, step_tol_rad=1e-10
        )
        self.projection_calls += 1
        r = self.projector.project(commanded[0])
        if not r.success:
            return None, f"projection failed ({r.reason})"
        self.projection_successes += 1
        if self._flags is not None and np.any(branch_flags(r.x[:6]) != self._flags):
            return None, "the projection changed the robot's IK branch"
        step = self.system.scene.tolerances.max_step_rad
        dense = densify_path(np.stack([x, r.x]), self.densify_projector, step)
        if dense is None:
            return None, "the step could not be densified within the step bound"
        for y in dense[1:]:
            v = self.validity.is_valid(y)
            if not v.valid:
                return None, f"{v.reason} ({v.detail})"
        return list(dense[1:]), ""

    def _grasp_distance(self, x: np.ndarray, p_goal: np.ndarray) -> float:
        _, p = self.kinematics.grasp_robot_pose(x[None])
        return float(np.linalg.norm(p[0] - p_goal))

    # -- the loop --------------------------------------------------------------------------------
    def solve(
        self,
        start: np.ndarray,
        goals: list[np.ndarray],
        rng: np.random.Generator,
        time_limit_s: float = DEFAULT_TIME_LIMIT_S,
    ) -> SearchResult:
        """Drive from ``start`` toward the goal alternative nearest it (robot angles).

        ``goals`` are valid goal states that share the start's inverse-kinematics branch (see
        `planners.goal_alternatives`); they hold the same arm pose, so any of them is reached when
        the grasp is within the tolerance of its grasp point.
        """
        o = self.options
        t_end = time.perf_counter() + time_limit_s
        x = np.array(start, dtype=float)
        if not goals:
            return SearchResult(False, np.empty((0, 10)), "no goal", (), 0, 0, 0)
        goal = min(goals, key=lambda g: float(np.linalg.norm(g[:6] - x[:6])))
        self._flags = branch_flags(x[:6])
        _, p_goal = self.kinematics.grasp_robot_pose(goal[None])
        p_goal = p_goal[0]
        path = [x.copy()]
        U: np.ndarray | None = None
        plan = self.reference_path(x, goal)
        steps, iterations, since_replan = 0, 0, o.replan_every_steps
        last_reason = ""
        while True:
            gap = self._grasp_distance(x, p_goal)
            if gap <= o.goal_tolerance_m:
                if o.final_approach:
                    tail = self._final_approach(x, goal)
                    if tail is not None:
                        path.extend(tail)
                return SearchResult(
                    True,
                    np.array(path),
                    "",
                    (),
                    self.projection_calls,
                    self.projection_successes,
                    iterations,
                )
            if time.perf_counter() > t_end:
                reason = (
                    f"time limit ({time_limit_s:g} s) reached with the grasp {gap:.3f} m from "
                    f"the goal after {steps} executed steps"
                )
                if last_reason:
                    reason += f" (last rejected step: {last_reason})"
                return SearchResult(
                    False,
                    np.empty((0, 10)),
                    reason,
                    (),
                    self.projection_calls,
                    self.projection_successes,
                    iterations,
                )
            if since_replan >= o.replan_every_steps:
                H = o.initial_horizon if U is None else self.horizon(x, goal)
                U = self.nominal_controls(x, plan, H)
                for _ in range(o.iterations_per_replan):
                    U, nominal, cost, goal_cost, best = self.iterate(x, U, goal, rng)
                    iterations += 1
                    d = float(self.goal_distance(x[None], goal)[0])
                    self.history.append(IterationRecord(steps, len(U), d, cost, goal_cost, best))
                plan = np.concatenate([nominal, goal[None]])  # the original's next guide
                self.follower.set_trajectory(nominal)
                since_replan = 0
            command = self.follower.command(x)
            new, why = self.execute(x, command.dq_R)
            since_replan += 1
            if new is None:
                self.rejected_steps += 1
                last_reason = why
                since_replan = o.replan_every_steps  # fresh samples next time
                continue
            path.extend(new)
            x = new[-1]
            steps += 1

    def _final_approach(self, x: np.ndarray, goal: np.ndarray) -> list[np.ndarray] | None:
        """The densified segment to the goal state if every waypoint of it is valid."""
        if np.abs(goal - x).max() == 0.0:
            return []
        step = self.system.scene.tolerances.max_step_rad
        dense = densify_path(np.stack([x, goal]), self.densify_projector, step)
        if dense is None:
            return None
        for y in dense[1:]:
            if not self.validity.is_valid(y).valid:
                return None
        return list(dense[1:])
