"""The wiper's strokes executed in the simulation, the pad's normal force regulated into the band,
while the holder holds the arm.

`execute_wiping` runs a `planners.bathing.WipingPlan` in a `toolkit.physics.Simulation` of the
bathing model (`toolkit.bathing.bathing_physics`: the pad is the only part of the wiper that
touches anything, and only the arm's skin, riding on a foam spring). The wiper tracks the
plan's waypoints on joint PD control, timed by the pad's speed and the joints' speeds
(`WipingControl`). On a stroke (from its first contact waypoint to its last) the control is
hybrid: along the skin the pad follows the plan; along the pad's axis it is pushed into the skin
by a depth that an integral force loop adjusts, at every physics step, until the contact force
is the target (the depth mapped to the joints through the wiper's Jacobian at the planned
waypoint). At a stroke's first contact waypoint the pad presses before it slides (up to
`WipingControl.press_s`); on the retreat the depth is let go of.

The holder holds where it is, its integral action carrying the arm's weight, and the wiping
force is one more load on its grasp, checked at every step by the safe executor's rules: above
the scene's transient limit (``physics.transient_grasp_force_n``), or above its yield level
(``execution.force_yield_fraction`` of ``physics.max_grasp_force_n``) for its
``execution.yield_delay_s``, the pad lifts off and the round ends. At the monitor's rate the
holder-and-arm state is checked as the executor checks it (`planners.execution.Record`: range
of motion, collisions, the grasp gap), and the wiper's measured pose against the scene and
itself (coal, `toolkit.bathing.WiperModel.collisions` at no margin, the pad allowed on the skin
only on a stroke); a collision there stops the wiper where it is and ends the round.

A target is **wiped** when, at a physics step with the contact force inside the band, the pad
face's centre is within the wiping radius of it, both where the simulation has them (the arm's
bodies as simulated, not as planned; the face as the tool carries it, uncompressed: the foam's
compression, a few millimetres, is left out of the distance). A pass above the skin, or one
pressing harder than the band, wipes nothing.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from planners.bathing.wiping import WipingPlan
from planners.execution import Record
from toolkit import CoupledSystem
from toolkit.bathing import PAD_FRAME, SkinTargets, WiperModel
from toolkit.errors import ArgumentError, PhysicsError


@dataclass(frozen=True)
class WipingControl:
    """How the wiper's motion is timed and its pad's force regulated.

    Attributes:
        force_target_n: The contact force the loop holds on a stroke [N] (inside the band).
        force_ceiling_n: Above this force the pad backs off at ``retract_rate_m_s``, on a
            stroke, its approach and its retreat [N] (between the target and the band's top).
        retract_rate_m_s: How fast it backs off [m/s].
        force_gain_m_ns: The integral gain from force error to press depth [m/(N s)].
        depth_rate_m_s: The press depth changes at most this fast [m/s].
        max_depth_m: The press depth is at most this, either way [m] (negative: the pad held
            back from where the plan has it, the skin met early).
        press_s: At a stroke's first contact waypoint the pad presses this long at most before
            it slides (less once the force is in the band) [s].
        pad_speed_m_s: The pad's largest speed along a stroke, its approach and retreat [m/s].
        joint_speed_rad_s: The wiper's largest joint speed between strokes [rad/s].
        check_rate_hz: How often the states are checked and recorded [Hz].
    """

    force_target_n: float = 5.0
    force_ceiling_n: float = 8.0
    retract_rate_m_s: float = 0.1
    force_gain_m_ns: float = 0.01
    depth_rate_m_s: float = 0.02
    max_depth_m: float = 0.012
    press_s: float = 1.0
    pad_speed_m_s: float = 0.05
    joint_speed_rad_s: float = 0.5
    check_rate_hz: float = 25.0

    def __post_init__(self) -> None:
        for name in (
            "force_target_n",
            "force_ceiling_n",
            "retract_rate_m_s",
            "force_gain_m_ns",
            "depth_rate_m_s",
            "max_depth_m",
            "pad_speed_m_s",
            "joint_speed_rad_s",
            "check_rate_hz",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ArgumentError(name, f"must be a positive number, got {value!r}")
        if not (math.isfinite(self.press_s) and self.press_s >= 0):
            raise ArgumentError("press_s", f"must be a number >= 0, got {self.press_s!r}")


@dataclass(frozen=True)
class WipingExecution:
    """One round of wiping as simulated.

    Attributes:
        wiped: Per target, whether the pad passed within the wiping radius of it with the
            contact force in the band (N,).
        touched: Per target, whether it passed so at any force above zero (N,).
        times_s: Simulated times of the checks (M,) [s].
        states: The holder-and-arm states there (M, 10) [rad].
        wiper_q: The wiper's measured joint angles there (M, 6) [rad].
        pad_force_n: The pad's contact force there (M,) [N].
        wiped_at_s: Per target, the simulated time it was first wiped (N,) [s]; NaN if not.
        contact_s: How long the pad pressed on the skin (force above zero) [s].
        in_band_s: How long it pressed with the force in the band [s].
        peak_pad_force_n: The largest contact force of any step [N].
        peak_grasp_force_n: The largest grasp force of any step [N].
        quasi_static_grasp_force_n: The largest grasp force held for
            `planners.execution.QUASI_STATIC_S` [N].
        violation: The first invalid holder-and-arm state (as the executor words it), or "".
        wiper_collision: The first collision of the wiper's measured pose, or "".
        start_s, end_s: Simulated time at the start and the end [s].
        wall_s: Its wall time [s].
        reason: "" when the plan ran to its end, else why it stopped.
    """

    wiped: np.ndarray
    touched: np.ndarray
    times_s: np.ndarray
    states: np.ndarray
    wiper_q: np.ndarray
    pad_force_n: np.ndarray
    wiped_at_s: np.ndarray
    contact_s: float
    in_band_s: float
    peak_pad_force_n: float
    peak_grasp_force_n: float
    quasi_static_grasp_force_n: float
    violation: str
    wiper_collision: str
    start_s: float
    end_s: float
    wall_s: float
    reason: str = ""

    @property
    def success(self) -> bool:
        """Ran to its end with no invalid state and no collision of the wiper."""
        return not (self.reason or self.violation or self.wiper_collision)


def _durations_s(wiper: WiperModel, plan: WipingPlan, control: WipingControl) -> np.ndarray:
    """Each segment's duration (K - 1,) [s]: the pad at most ``pad_speed_m_s`` where it is near
    or on the skin (a stroke with its approach and retreat), the joints at most
    ``joint_speed_rad_s`` everywhere."""
    q = plan.path
    pads = np.array([wiper.pad_pose(qi).translation for qi in q])
    joint = np.abs(np.diff(q, axis=0)).max(axis=1) / control.joint_speed_rad_s
    pad = np.linalg.norm(np.diff(pads, axis=0), axis=1) / control.pad_speed_m_s
    of = plan.stroke_of
    near = (of[:-1] >= 0) & (of[:-1] == of[1:])  # a segment of a stroke, approach to retreat
    return np.where(near, np.maximum(joint, pad), joint)


def execute_wiping(
    sim,
    system: CoupledSystem,
    wiper: WiperModel,
    plan: WipingPlan,
    targets: SkinTargets,
    band_n: tuple[float, float],
    wiped_within_m: float,
    control: WipingControl | None = None,
    q_hold: np.ndarray | None = None,
) -> WipingExecution:
    """Run ``plan`` in ``sim`` (a `toolkit.physics.Simulation` of the bathing model) from where
    it is; see the module.

    Args:
        sim: The simulation, its wiper at the plan's first waypoint (its rest).
        system: The holder's system without the wiper's obstacles (what is valid for the
            holder and the arm while the wiper moves).
        wiper: The wiper's model.
        plan: The wiper's motion (`planners.bathing.plan_wiping`).
        targets: The skin targets the plan was made for.
        band_n: The force band, lowest and highest [N].
        wiped_within_m: The wiping radius [m].
        control: Timing and force regulation (default `WipingControl()`).
        q_hold: The holder's position target while wiping (6) [rad]; default: its present one.

    Raises:
        ArgumentError: the force target outside the band, a plan of the wrong shape, a
            simulation without a wiper.
    """
    control = control or WipingControl()
    lo, hi = float(band_n[0]), float(band_n[1])
    if not lo < control.force_target_n < control.force_ceiling_n <= hi:
        raise ArgumentError(
            "control", f"needs band low {lo} N < force target < force ceiling <= band high {hi} N"
        )
    second = sim.physics.second
    if second is None:
        raise ArgumentError("sim", "a simulation of the bathing model (with the wiper) is needed")
    k = len(plan.path)
    if plan.path.ndim != 2 or plan.path.shape[1] != 6 or np.shape(plan.contact) != (k,):
        raise ArgumentError("plan", "a path of (K, 6) waypoints with K contact flags is needed")
    if np.shape(plan.stroke_of) != (k,):
        raise ArgumentError("plan", f"stroke_of needs one stroke index per waypoint ({k})")
    if not (math.isfinite(wiped_within_m) and wiped_within_m > 0):
        raise ArgumentError("wiped_within_m", f"must be a positive radius, got {wiped_within_m}")
    if q_hold is not None and (np.shape(q_hold) != (6,) or not np.all(np.isfinite(q_hold))):
        raise ArgumentError("q_hold", "expected the holder's 6 joint angles")
    wall0 = time.perf_counter()
    model, data = sim.model, sim.data
    spec = system.scene.execution
    yield_n = spec.force_yield_fraction * system.scene.physics.max_grasp_force_n
    transient_n = system.scene.physics.transient_grasp_force_n
    dt = sim.timestep_s
    q_hold = sim.robot_target() if q_hold is None else np.asarray(q_hold, dtype=float)
    steps_per_check = max(1, round(1.0 / (control.check_rate_hz * dt)))
    rec = Record(system, steps_per_check)
    pad_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PAD_FRAME)
    segments = sorted(set(targets.links))
    bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in segments]
    on = [np.array([name == link for name in targets.links]) for link in segments]
    n = len(targets)
    wiped, touched = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    wiped_at = np.full(n, np.nan)
    times, states, wiper_qs, forces = [], [], [], []
    contact_s = in_band_s = peak_pad = peak_grasp = 0.0
    collision, reason = "", ""
    unstable_at: float | None = None  # the simulation's time when it became unstable [s]
    high_since: float | None = None  # the grasp force above the yield level since [s]
    start_s = sim.time_s
    durations = _durations_s(wiper, plan, control)
    contact = plan.contact
    depth = 0.0
    step_count = 0
    x_ref = sim.state(None, system.model.x_lower, system.model.x_upper)

    def step(q_cmd: np.ndarray, qd_cmd: np.ndarray, on_skin: bool | str) -> float:
        nonlocal contact_s, in_band_s, peak_pad, peak_grasp, collision, step_count, x_ref
        nonlocal high_since
        sim.command_second(q_cmd, qd_cmd)
        sim.step(q_hold, np.zeros(6))
        step_count += 1
        force = sim.second_contact_force_n()
        grasp = sim.grasp_force_n()
        rec.force(grasp)
        peak_pad, peak_grasp = max(peak_pad, force), max(peak_grasp, grasp)
        if force > 0.0:
            contact_s += dt
            pad = data.xpos[pad_body]
            for body, mask in zip(bodies, on, strict=True):
                R = data.xmat[body].reshape(3, 3)
                world = targets.positions_link_m[mask] @ R.T + data.xpos[body]
                near = np.linalg.norm(world - pad, axis=1) <= wiped_within_m
                touched[np.flatnonzero(mask)[near]] = True
                if lo <= force <= hi:
                    idx = np.flatnonzero(mask)[near & ~wiped[mask]]
                    wiped[idx] = True
                    wiped_at[idx] = sim.time_s
            if lo <= force <= hi:
                in_band_s += dt
        if step_count % steps_per_check == 0:
            x = sim.state(x_ref, system.model.x_lower, system.model.x_upper)
            x_ref = x
            rec.tick(
                sim.time_s, x, sim.grasp_residual(), system, sim.shoulder_range_error_rad, True
            )
            q_meas = sim.second_position()
            times.append(sim.time_s)
            states.append(x)
            wiper_qs.append(q_meas)
            forces.append(force)
            if not collision:
                hits = wiper.collisions(q_meas, wiper.scene_at(system.model, x), True, on_skin, 0.0)
                if hits:
                    collision = f"t = {sim.time_s:.2f} s: {hits[0].part} / {hits[0].other}"
                    raise _StopError(f"the wiper touched {hits[0].other} with its {hits[0].part}")
        # the safe executor's rules: a transient above its limit at once, the yield level held
        # for its delay
        if grasp > transient_n:
            raise _GraspLimitError(grasp, f"the transient limit {transient_n:.0f} N")
        if grasp > yield_n:
            high_since = sim.time_s if high_since is None else high_since
            if sim.time_s - high_since >= spec.yield_delay_s:
                raise _GraspLimitError(grasp, f"the yield level {yield_n:.0f} N")
        else:
            high_since = None
        return force

    try:
        for k, seg_s in enumerate(durations):
            a, b = plan.path[k], plan.path[k + 1]
            stroke = bool(contact[k] and contact[k + 1])
            leaving = bool(contact[k] and not contact[k + 1])
            # where the pad may be on the skin: the segment its stroke wipes, no other
            of = int(plan.stroke_of[k])
            near_skin = bool(contact[k] or contact[k + 1]) and of >= 0
            skin = targets.links[plan.strokes[of].targets[0]] if near_skin else False
            steps = max(1, math.ceil(seg_s / dt))
            qd = (b - a) / (steps * dt)
            if stroke and (k == 0 or not contact[k - 1]):  # press before sliding
                for _ in range(max(1, math.ceil(control.press_s / dt))):
                    force = step(a + along_pad_axis(wiper, a, depth), np.zeros(6), skin)
                    depth = _regulate(depth, force, control, dt)
                    if lo + 0.1 * (hi - lo) <= force <= hi - 0.1 * (hi - lo):
                        break
            depth0 = depth
            near = plan.stroke_of[k] >= 0 and plan.stroke_of[k] == plan.stroke_of[k + 1]
            for i in range(1, steps + 1):
                q = a + (i / steps) * (b - a)
                if leaving:  # let go of the depth on the way out
                    depth = min(depth, depth0 * (1.0 - i / steps))
                elif not (stroke or near):
                    depth = 0.0
                force = step(q + along_pad_axis(wiper, q, depth), qd, skin)
                if stroke:
                    depth = _regulate(depth, force, control, dt)
                elif near and not leaving:  # a skin met early is pressed no harder
                    depth = min(0.0, _regulate(depth, force, control, dt))
        sim.command_second(plan.path[-1], np.zeros(6))  # at its last waypoint, still
    except _StopError as exc:  # the wiper stops where it is
        reason = exc.reason
        sim.command_second(sim.second_position(), np.zeros(6))
    except _GraspLimitError as exc:
        reason = f"grasp force {exc.force_n:.0f} N above {exc.limit}"
        try:
            _lift_off(sim, wiper, q_hold)
        except PhysicsError as again:
            reason += f"; then {again}"
            unstable_at = again.time_s
    except PhysicsError as exc:
        reason = str(exc)
        unstable_at = exc.time_s
    quasi = rec.quasi_static_force(steps_per_check * dt)
    return WipingExecution(
        wiped=wiped,
        touched=touched,
        times_s=np.array(times),
        states=np.array(states).reshape(-1, 10),
        wiper_q=np.array(wiper_qs).reshape(-1, 6),
        pad_force_n=np.array(forces),
        wiped_at_s=wiped_at,
        contact_s=contact_s,
        in_band_s=in_band_s,
        peak_pad_force_n=peak_pad,
        peak_grasp_force_n=peak_grasp,
        quasi_static_grasp_force_n=quasi,
        violation=rec.violation,
        wiper_collision=collision,
        start_s=start_s,
        end_s=sim.time_s if unstable_at is None else unstable_at,
        wall_s=time.perf_counter() - wall0,
        reason=reason,
    )


class _StopError(Exception):
    def __init__(self, reason: str) -> None:
        self.reason = reason


class _GraspLimitError(Exception):
    def __init__(self, force_n: float, limit: str) -> None:
        self.force_n = force_n
        self.limit = limit


def _regulate(depth: float, force: float, control: WipingControl, dt: float) -> float:
    """The next press depth: the integral of the force error, its rate and size bounded; above
    the ceiling the pad backs off at the retraction rate."""
    if force > control.force_ceiling_n:
        rate = -control.retract_rate_m_s
    else:
        rate = np.clip(
            control.force_gain_m_ns * (control.force_target_n - force),
            -control.depth_rate_m_s,
            control.depth_rate_m_s,
        )
    return float(np.clip(depth + rate * dt, -control.max_depth_m, control.max_depth_m))


def along_pad_axis(wiper: WiperModel, q: np.ndarray, distance_m: float) -> np.ndarray:
    """The joint offset (6) that moves the pad ``distance_m`` along its own z axis at ``q``
    (positive: into the skin), through the wiper's Jacobian there."""
    if distance_m == 0.0:
        return np.zeros(6)
    J = pin.computeFrameJacobian(
        wiper.model, wiper.data, q, wiper.frame_pad, pin.LOCAL_WORLD_ALIGNED
    )
    axis = wiper.data.oMf[wiper.frame_pad].rotation[:, 2]
    dq, *_ = np.linalg.lstsq(J, np.r_[distance_m * axis, 0.0, 0.0, 0.0], rcond=1e-6)
    return dq


def _lift_off(sim, wiper: WiperModel, q_hold: np.ndarray) -> None:
    """The pad straight off the skin, 4 cm along its axis over 0.4 s; the wiper then holds."""
    q0 = sim.second_position()
    dq = along_pad_axis(wiper, q0, -0.04)
    steps = max(1, round(0.4 / sim.timestep_s))
    for i in range(1, steps + 1):
        sim.command_second(q0 + dq * i / steps, dq / (steps * sim.timestep_s))
        sim.step(q_hold, np.zeros(6))
    sim.command_second(q0 + dq, np.zeros(6))
