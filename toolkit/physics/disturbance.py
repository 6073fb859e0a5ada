"""Named, seeded disturbances of an execution, with their magnitudes from the scene.

A disturbance is one component or several joined by ``+`` (``tremor+spasticity``); each acts
with the magnitudes of the scene's ``[disturbances]`` table (their sources are in
``docs/execution.md``). Torques act at the arm's joints: the elbow gets the stated torque, each of
the shoulder's three rotation axes the stated fraction of it.

- ``none``: nothing.
- ``tremor``: a sinusoidal torque at the scene's frequency, a random phase per joint.
- ``spasticity``: a velocity-dependent stretch reflex of the elbow flexors plus damping: with
  ``theta`` the elbow flexion and ``theta_dot`` its speed, the flexors are stretched as the elbow
  extends, and the reflex torque (toward flexion) is ``K_r * max(0, theta_th - theta)`` where the
  threshold ``theta_th = threshold + slope * max(0, -theta_dot)`` rises with the stretch speed;
  every arm joint also gets ``-B * speed`` (the shoulder the fraction of ``B``).
- ``resist``: voluntary resistance: at random times (mean interval from the scene) the person
  holds the arm where it is against being moved: a stiff, damped pull back toward the pose at
  that moment, capped at a peak that ramps up over a time drawn from the scene's ramp range, is
  held, then ramps down. A robot that keeps pushing meets the peak; one that stops meets
  nothing more than it already carried.
- ``spasm``: at random times a flexor impulse: the elbow toward flexion, the shoulder axes with a
  random sign, for the scene's duration.
- ``slip``: the cuff creeps along the forearm at the scene's rate, up to its maximum: the weld's
  relative pose moves (`Disturbance.grasp_offset_m`).
- ``tracking``: the robot's joint targets carry Gaussian noise and lag (first-order, the scene's
  time constant, which also filters the noise).

``scale`` multiplies every magnitude of the scene's (torques, stiffness and damping, slip, lag
and noise), as ``--disturbance-scale`` does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from toolkit.errors import ArgumentError
from toolkit.execution_spec import (
    DEFAULT_DISTURBANCE,
    DISTURBANCES,
    DisturbanceSpec,
    disturbance_components,
)

__all__ = ["DEFAULT_DISTURBANCE", "DISTURBANCES", "Disturbance", "disturbance_components"]

_SPEED_DEADBAND_RAD_S = 0.01  # below this a joint's motion has no direction to resist


@dataclass
class Disturbance:
    """One disturbance's state over a run (mutable: it evolves with time).

    Attributes:
        name: One of `DISTURBANCES`, or several joined by ``+``.
        spec: The scene's magnitudes.
        scale: Multiplies every magnitude (>= 0).
        rng: The disturbance's own generator.
        components: The parsed components of ``name``.
    """

    name: str
    spec: DisturbanceSpec
    scale: float
    rng: np.random.Generator
    components: frozenset[str] = field(init=False)

    def __post_init__(self) -> None:
        self.components = frozenset(disturbance_components(self.name))
        if not (math.isfinite(self.scale) and self.scale >= 0.0):
            raise ArgumentError("disturbance scale", f"must be a number >= 0, got {self.scale}")
        s = self.spec
        self._weights = np.array([s.shoulder_fraction] * 3 + [1.0])
        self._phase = self.rng.uniform(0.0, 2.0 * math.pi, 4)
        self._resist_next = self.rng.exponential(s.resist_interval_s)
        self._resist: tuple[float, float, float, np.ndarray] | None = (
            None  # start, ramp, hold, sign
        )
        self._spasm_next = self.rng.exponential(s.spasm_interval_s)
        self._spasm_until = -1.0
        self._spasm_sign = np.zeros(4)
        self._lagged: np.ndarray | None = None

    def has(self, component: str) -> bool:
        return component in self.components

    def arm_torque_nm(
        self,
        t_s: float,
        arm_velocity_rad_s: np.ndarray,
        elbow_rad: float,
        shoulder_rotation: np.ndarray | None = None,
    ) -> np.ndarray:
        """Torque the person applies at the 4 arm joints at time ``t_s`` [N m] (the shoulder's
        three rotation axes, in the upper arm's frame, and the elbow), given their speeds
        [rad/s], the elbow flexion [rad] and the shoulder's orientation (3, 3) (default:
        identity)."""
        s, k = self.spec, self.scale
        R = np.eye(3) if shoulder_rotation is None else np.asarray(shoulder_rotation)
        v = np.asarray(arm_velocity_rad_s, dtype=float)
        tau = np.zeros(4)
        if self.has("tremor"):
            w = 2.0 * math.pi * s.tremor_frequency_hz
            tau += k * s.tremor_torque_nm * self._weights * np.sin(w * t_s + self._phase)
        if self.has("spasticity"):
            tau -= k * s.spasticity_damping_nms_rad * self._weights * v
            threshold = s.spasticity_threshold_rad + s.spasticity_threshold_slope_s * max(
                0.0, -v[3]
            )
            tau[3] += k * s.spasticity_reflex_stiffness_nm_rad * max(0.0, threshold - elbow_rad)
        if self.has("resist"):
            tau += self._resistance(t_s, v, elbow_rad, R)
        if self.has("spasm"):
            if t_s >= self._spasm_next:
                self._spasm_until = t_s + s.spasm_duration_s
                self._spasm_next = self._spasm_until + self.rng.exponential(s.spasm_interval_s)
                self._spasm_sign = np.append(self.rng.choice([-1.0, 1.0], 3), 1.0)
            if t_s < self._spasm_until:
                tau += k * s.spasm_torque_nm * self._weights * self._spasm_sign
        return tau

    def _resistance(self, t_s: float, v: np.ndarray, elbow_rad: float, R: np.ndarray) -> np.ndarray:
        """The voluntary hold's torque (4,) [N m]: toward the pose at the push's start, capped
        per joint at the trapezoid's level of the (weighted) peak."""
        s = self.spec
        if self._resist is None and t_s >= self._resist_next:
            lo, hi = s.resist_ramp_s
            self._resist = (t_s, float(self.rng.uniform(lo, hi)), R.copy(), elbow_rad)
        if self._resist is None:
            return np.zeros(4)
        start, ramp, R0, elbow0 = self._resist
        tau = t_s - start
        if tau >= 2.0 * ramp + s.resist_hold_s:
            self._resist = None
            self._resist_next = t_s + self.rng.exponential(s.resist_interval_s)
            return np.zeros(4)
        level = min(tau / ramp, 1.0, (2.0 * ramp + s.resist_hold_s - tau) / ramp)
        back = np.append(_log3(R.T @ R0), elbow0 - elbow_rad)  # in the upper arm's frame
        pull = s.resist_stiffness_nm_rad * back - s.resist_damping_nms_rad * v
        cap = self.scale * s.resist_torque_nm * self._weights * level
        return np.clip(pull, -cap, cap)

    def grasp_offset_m(self, t_s: float) -> float:
        """How far the cuff has crept along the forearm at ``t_s`` [m]."""
        if not self.has("slip"):
            return 0.0
        return min(self.scale * self.spec.slip_rate_m_s * t_s, self.scale * self.spec.slip_max_m)

    def robot_target(self, q_rad: np.ndarray, dt_s: float) -> np.ndarray:
        """The robot's joint targets as its actuators see them (6,) [rad]."""
        if not self.has("tracking"):
            return q_rad
        if self._lagged is None:
            self._lagged = np.array(q_rad, dtype=float)
        noise = self.rng.normal(0.0, self.scale * self.spec.tracking_noise_rad, len(q_rad))
        alpha = dt_s / (self.scale * self.spec.tracking_lag_s + dt_s)
        self._lagged = self._lagged + alpha * (q_rad + noise - self._lagged)
        return self._lagged


def _log3(R: np.ndarray) -> np.ndarray:
    """The rotation vector of ``R`` (3,) [rad]."""
    c = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-9:
        return 0.5 * w
    return angle / (2.0 * math.sin(angle)) * w
