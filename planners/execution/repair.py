"""Repair from the physical state: the robot moves, the person's joints are where they are.

The analytic projector's rule, applied to what the simulation measures: a drifted state keeps the
arm's four measured angles and only the robot is solved for them (nothing clips the person's
joints into range as if they were there). Three certified pieces take the robot from where it is
back onto a plan:

1. the *correction*: the robot alone, from its measured angles to those that hold the arm where
   it is (the arm does not move, so the contact residual falls along it);
2. if the arm is outside the range the execution's plans keep, a *recovery* that brings it back in
   along a chart path (arm angles interpolated, the robot solved at every waypoint), the
   overshoot never growing;
3. a *reconnection* onto the plan's remaining waypoints by a chart segment (a repair), or, where
   no segment is valid, a new plan from the recovered state (a replan).

`certify_correction` checks the first two as any path is checked, except that a waypoint may
carry the residual or the range-of-motion overshoot the measured state started with, never more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.result import Certification, certify_path, densify_path
from toolkit import CoupledSystem
from toolkit.limits import first_joint_outside
from toolkit.model import LIMIT_SLACK_RAD
from toolkit.physics.shoulder import ShoulderAngles

RECONNECT_OFFSETS: tuple[int, ...] = (0, 3, 8, 15, 30)  # waypoints past the nearest one tried
RECONNECT_WINDOW = 60  # waypoints of the remaining plan searched for the nearest one


@dataclass(frozen=True)
class Correction:
    """The robot's way from the measured state back into the plans' valid set.

    Attributes:
        success: True when every piece exists and is certified.
        path: Waypoints (n, 10) [rad] from the measured state to ``end``.
        end: The state the correction ends at: on the manifold, inside the range plans keep.
        recovered_rom: True when the arm had to be brought back into its range.
        certification: `certify_correction` of ``path``.
        reason: ``""`` on success, else what failed.
    """

    success: bool
    path: np.ndarray
    end: np.ndarray
    recovered_rom: bool
    certification: Certification | None
    reason: str = ""


def rom_overshoot_rad(system: CoupledSystem, x: np.ndarray) -> float:
    """How far the arm is past its range of motion (0 inside) [rad]."""
    m = system.model
    return float(max(0.0, np.max(m.x_lower[6:] - x[6:]), np.max(x[6:] - m.x_upper[6:])))


def certify_correction(
    system: CoupledSystem, path: np.ndarray, residual_cap: tuple[float, float] | None = None
) -> Certification:
    """Check a correction path from a measured state: robot limits, collisions and the step
    bound at every waypoint; the contact residual never above the larger of the tolerance and the
    first waypoint's (nor above ``residual_cap``, (m, rad), where given), the range-of-motion
    overshoot never growing, and the last waypoint valid."""
    tol = system.scene.tolerances
    m = system.model
    path = np.asarray(path, dtype=float)
    first = system.constraint.error(path[0])
    pos_cap = max(tol.contact_pos_m, first.pos_m) + 1e-9
    rot_cap = max(tol.contact_rot_rad, first.rot_rad) + 1e-9
    if residual_cap is not None:
        pos_cap, rot_cap = min(pos_cap, residual_cap[0]), min(rot_cap, residual_cap[1])
    worst_p = worst_r = 0.0
    overshoot = rom_overshoot_rad(system, path[0]) + 1e-9
    # a measured state may be in collision already (pushed there): those pairs may stay in
    # contact along the way, never deeper than they have been; no other pair may touch (found
    # at the first collision met: a start that touches nothing costs no second check)
    touching = depth_m = None
    reason = ""
    for i, x in enumerate(path):
        err = system.constraint.error(x)
        worst_p, worst_r = max(worst_p, err.pos_m), max(worst_r, err.rot_rad)
        if first_joint_outside(x[:6], m.x_lower[:6], m.x_upper[:6], LIMIT_SLACK_RAD) >= 0:
            reason = f"waypoint {i}: a robot joint outside its limits"
        elif err.pos_m > pos_cap or err.rot_rad > rot_cap:
            reason = f"waypoint {i}: contact residual {err.pos_m:.2e} m grows"
        elif (o := rom_overshoot_rad(system, x)) > overshoot:
            reason = f"waypoint {i}: the arm goes further past its range ({o:.4f} rad)"
        elif (pair := m.first_collision(x)) is not None:
            if touching is None:
                touching = m.colliding_pairs(path[0]) if i == 0 else np.empty(0, dtype=int)
                depth_m = m.distances(path[0], touching) if touching.size else np.empty(0)
            reason = _deeper_contact(m, x, i, pair, touching, depth_m)
            if not reason:
                depth_m = np.maximum(depth_m, m.distances(x, touching))
        if reason:
            break
        overshoot = min(overshoot, rom_overshoot_rad(system, x) + 1e-9)
    if not reason:
        v = system.validity.is_valid(path[-1])
        if not v.valid:
            reason = f"last waypoint: {v.reason} ({v.detail})"
    steps = np.abs(np.diff(path, axis=0)).max(axis=1) if len(path) > 1 else np.zeros(1)
    if not reason and steps.max() > tol.max_step_rad + 1e-9:
        reason = f"step {int(np.argmax(steps))}: {steps.max():.4f} rad > {tol.max_step_rad} rad"
    return Certification(not reason, len(path), worst_p, worst_r, float(steps.max()), reason)


def _deeper_contact(
    m, x: np.ndarray, i: int, pair, touching: np.ndarray, depth_m: np.ndarray
) -> str:
    """Why waypoint ``i`` (``x``, where ``pair`` collides) is refused, or "" when only pairs
    that touched at the start touch, none deeper than ``depth_m`` [m] (signed distances)."""
    now = m.colliding_pairs(x)
    if not set(now.tolist()) <= set(touching.tolist()):
        return f"waypoint {i}: collision {pair}"
    if np.any(m.distances(x, touching) < depth_m - 1e-9):
        return f"waypoint {i}: collision {pair} deeper than at the start"
    return ""


def _arm_path(
    x: np.ndarray, arm_rad: np.ndarray, projector, step_rad: float, max_waypoints: int = 4096
) -> np.ndarray | None:
    """Waypoints from ``x`` to the arm angles ``arm_rad``: the arm's angles interpolated, the
    robot solved for each (seeded by the previous), no joint moving more than ``step_rad``
    between two; None where the robot cannot follow (no posture, or a branch change). (A
    projection would clip an arm that is out of range back into it at every waypoint.)"""
    n = max(1, math.ceil(float(np.abs(arm_rad - x[6:]).max()) / step_rad))
    while n <= max_waypoints:
        out = [x]
        for a in np.linspace(0.0, 1.0, n + 1)[1:]:
            arm = x[6:] + a * (arm_rad - x[6:])
            q_R, _ = projector.robot_for_arm(arm, out[-1][:6])
            if q_R is None:
                return None
            out.append(np.concatenate([q_R, arm]))
        path = np.array(out)
        if np.abs(np.diff(path, axis=0)).max() <= step_rad + 1e-12:
            return path
        n *= 2
    return None


def _robot_only(x: np.ndarray, q_robot: np.ndarray, step_rad: float) -> np.ndarray:
    """Waypoints from ``x`` to the same arm angles with the robot at ``q_robot``."""
    n = max(1, math.ceil(float(np.abs(q_robot - x[:6]).max()) / step_rad))
    out = np.repeat(x[None], n + 1, axis=0)
    out[:, :6] = x[:6] + np.linspace(0.0, 1.0, n + 1)[:, None] * (q_robot - x[:6])
    return out


def correct(
    system: CoupledSystem,
    planning: CoupledSystem,
    x: np.ndarray,
    max_robot_move_rad: float,
    toward: np.ndarray | None = None,
) -> Correction:
    """The correction (and recovery) from the measured state ``x`` (10,) [rad].

    The robot is solved for the arm's measured angles (nearest its own, at most
    ``max_robot_move_rad`` away on any joint); if the arm is outside ``planning``'s range of
    motion, a chart path brings it to the nearest angles inside it (where none exists, inside
    ``system``'s own range). ``system``'s validity certifies the path. Where that fails on a
    collision the measured state was pushed into, and ``toward`` (a valid state, e.g. where the
    plan has the arm now) is given, a chart path from ``x`` to ``toward``'s arm angles is tried
    instead: it must leave the contact, never deeper (`certify_correction`).
    """
    first = _correct(system, planning, x, max_robot_move_rad)
    if first.success or toward is None or "collision" not in first.reason:
        return first
    if system.model.first_collision(x) is None:
        return first  # the contact is the correction's own doing, not the measured state's
    dense = _arm_path(
        x,
        np.asarray(toward, dtype=float)[6:],
        system.projector("analytic"),
        system.scene.tolerances.max_step_rad,
    )
    if dense is None:
        return first
    cert = certify_correction(system, dense)
    if not cert.ok:
        return first
    return Correction(True, dense, dense[-1], False, cert, "")


def _correct(
    system: CoupledSystem, planning: CoupledSystem, x: np.ndarray, max_robot_move_rad: float
) -> Correction:
    """`correct`'s first way: the robot onto the measured arm, then back into the range."""
    x = np.asarray(x, dtype=float)
    step = system.scene.tolerances.max_step_rad
    proj = system.projector("analytic")
    q_R, why = proj.robot_for_arm(x[6:], x[:6])
    if q_R is None:
        return Correction(False, x[None], x, False, None, f"no robot posture holds the arm: {why}")
    if np.abs(q_R - x[:6]).max() > max_robot_move_rad:
        move = float(np.abs(q_R - x[:6]).max())
        return Correction(False, x[None], x, False, None, f"the robot would move {move:.3f} rad")
    path = _robot_only(x, q_R, step)
    y = path[-1]
    recovered, why = False, ""
    for ranged in (planning, system):  # the range plans keep; failing that, the scene's own
        lo, hi = ranged.model.x_lower[6:], ranged.model.x_upper[6:]
        inside = np.clip(y[6:], lo, hi)
        if np.abs(inside - y[6:]).max() == 0.0:
            why = ""  # inside this range already (a recovery into the narrower one failed)
            break
        if np.abs(inside[:3] - y[6:9]).max() > 0.0:  # the shoulder: turned as little as it can
            shoulder = ShoulderAngles(system.model.tree)  # (the tree is the model's, cached)
            inside[:3] = shoulder.nearest_inside(y[6:9], lo[:3], hi[:3])[0]
        dense = _arm_path(y, inside, proj, step)
        if dense is None:
            why = "no chart path back into the range"
            continue
        path, recovered, why = np.vstack([path, dense[1:]]), True, ""
        break
    if why:
        return Correction(False, path, y, True, None, why)
    cert = certify_correction(system, path)
    return Correction(cert.ok, path, path[-1], recovered, cert, cert.reason)


def reconnect(
    system: CoupledSystem, start: np.ndarray, remaining: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """A certified chart segment from ``start`` (on the manifold) onto the plan's
    ``remaining`` waypoints, and those waypoints from where it joins them to their end (the
    segment's last waypoint is the tail's first), or None: the segment goes to the nearest of
    the first `RECONNECT_WINDOW` waypoints, or a few further on, whichever certifies first."""
    if len(remaining) == 0:
        return None
    proj = system.projector("analytic")
    step = system.scene.tolerances.max_step_rad
    window = remaining[:RECONNECT_WINDOW]
    nearest = int(np.argmin(np.abs(window - start).max(axis=1)))
    tried: set[int] = set()
    for offset in RECONNECT_OFFSETS:
        k = min(nearest + offset, len(remaining) - 1)
        if k in tried:
            continue
        tried.add(k)
        dense = densify_path(np.vstack([start, remaining[k]]), proj, step)
        if dense is None:
            continue
        if certify_path(system, dense, step).ok:
            return dense, remaining[k:]
    return None
