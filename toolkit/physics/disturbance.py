"""Named, seeded disturbances of an execution, with their magnitudes from the scene.

- ``none``: nothing.
- ``tremor``: a periodic torque at each arm joint (the scene's amplitude and frequency, a random
  phase per joint).
- ``resist``: pulses in which the person pushes back against the motion: at random times (mean
  interval from the scene) each arm joint gets a torque against its current velocity for one
  pulse length.
- ``slip``: the grasp creeps along the forearm at the scene's rate, up to its maximum (within the
  contact tolerance): the weld's relative pose moves.
- ``tracking``: the robot's joint targets lag (first-order, the scene's time constant) and carry
  Gaussian noise.

A magnitude given on the command line (``scale``) multiplies the scene's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolkit.errors import ArgumentError, UnknownNameError
from toolkit.execution_spec import DEFAULT_DISTURBANCE, DISTURBANCES, DisturbanceSpec

__all__ = ["DEFAULT_DISTURBANCE", "DISTURBANCES", "Disturbance"]


@dataclass
class Disturbance:
    """One disturbance's state over a run (mutable: it evolves with time).

    Attributes:
        name: One of `DISTURBANCES`.
        spec: The scene's magnitudes.
        scale: Multiplies every magnitude (>= 0).
        rng: The disturbance's own generator.
    """

    name: str
    spec: DisturbanceSpec
    scale: float
    rng: np.random.Generator

    def __post_init__(self) -> None:
        if self.name not in DISTURBANCES:
            raise UnknownNameError("disturbance", self.name, DISTURBANCES)
        if not (math.isfinite(self.scale) and self.scale >= 0.0):
            raise ArgumentError("disturbance scale", f"must be a number >= 0, got {self.scale}")
        self._phase = self.rng.uniform(0.0, 2.0 * math.pi, 4)
        self._pulse_until = -1.0
        self._next_pulse = self.rng.exponential(self.spec.resist_interval_s)
        self._lagged: np.ndarray | None = None

    def arm_torque_nm(self, t_s: float, arm_velocity_rad_s: np.ndarray) -> np.ndarray:
        """Torque applied at the 4 arm joints at time ``t_s`` [N m]."""
        s = self.spec
        if self.name == "tremor":
            w = 2.0 * math.pi * s.tremor_frequency_hz
            return self.scale * s.tremor_torque_nm * np.sin(w * t_s + self._phase)
        if self.name == "resist":
            if t_s >= self._next_pulse:
                self._pulse_until = t_s + s.resist_pulse_s
                self._next_pulse = self._pulse_until + self.rng.exponential(s.resist_interval_s)
            if t_s < self._pulse_until:
                return -self.scale * s.resist_torque_nm * np.tanh(arm_velocity_rad_s / 0.05)
        return np.zeros(4)

    def grasp_offset_m(self, t_s: float) -> float:
        """How far the grasp has crept along the forearm at ``t_s`` [m]."""
        if self.name != "slip":
            return 0.0
        return min(self.scale * self.spec.slip_rate_m_s * t_s, self.scale * self.spec.slip_max_m)

    def robot_target(self, q_rad: np.ndarray, dt_s: float) -> np.ndarray:
        """The robot's joint targets as its actuators see them (6,) [rad]."""
        if self.name != "tracking":
            return q_rad
        if self._lagged is None:
            self._lagged = np.array(q_rad, dtype=float)
        alpha = dt_s / (self.scale * self.spec.tracking_lag_s + dt_s)
        self._lagged = self._lagged + alpha * (q_rad - self._lagged)
        noise = self.rng.normal(0.0, self.scale * self.spec.tracking_noise_rad, len(q_rad))
        return self._lagged + noise
