"""What the monitor measures over a task: the executed states, their residuals, the extremes,
the first violation, and the grasp force per tick (for its transient and quasi-static peaks)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from toolkit import JOINT_NAMES, CoupledSystem
from toolkit.batched_validity import batched_validity
from toolkit.model import ROBOT_LINKS

CLEARANCE_PERIOD_S = 0.5  # the near pairs and the smallest distance this often, exact [s]
NEAR_M = 0.03  # a pair this close at the last full pass is measured at every tick [m]
QUASI_STATIC_S = 0.5  # a force held this long is quasi-static; shorter peaks are transients [s]
# a robot that moved less than this (any joint) since its own pairs were measured keeps their
# distances (the robot's links against each other and the fixed obstacles: within ~0.1 mm)
ROBOT_STILL_RAD = 1e-4


class Record:
    """What the monitor has measured so far."""

    def __init__(self, system: CoupledSystem, steps_per_tick: int) -> None:
        self.system = system
        self.states: list[np.ndarray] = []
        self.times: list[float] = []
        self.model_residuals: list[tuple[float, float]] = []
        self.gaps: list[tuple[float, float]] = []
        self.rom = self.speed = 0.0
        self.clearance = self.last_clearance = math.inf
        self.outside = 0
        self.person_contacts = 0  # ticks with the arm pressed against the surroundings
        self.violation = ""
        self.force_min: list[float] = []  # per tick: smallest and largest force of its steps
        self.force_max: list[float] = []
        self.tick_forces: list[float] = []  # per state: its tick's largest force (NaN: none)
        self._tick_forces: list[float] = []
        self._next_full = -math.inf
        self._near = np.empty(0, dtype=int)
        self._near_d = np.empty(0)  # their distances at the last tick [m]
        self._robot_at = np.full(6, np.nan)  # the robot's joints when its pairs were measured
        names = {o.name for o in system.scene.obstacles}
        self._robot_only = np.array(
            [
                not (p.first.startswith("human_") or p.second.startswith("human_"))
                and {p.first, p.second} <= names | set(ROBOT_LINKS)
                for p in system.model.pairs
            ]
        )
        self.steps_per_tick = steps_per_tick

    def force(self, f: float) -> None:
        self._tick_forces.append(f)

    def tick(
        self,
        t: float,
        x: np.ndarray,
        gap: tuple[float, float],
        system: CoupledSystem,
        shoulder_range_error_rad: float = 0.0,
        robot_gives_way: bool = False,
    ) -> None:
        """Check ``x`` at ``t`` with the simulated grasp ``gap`` (m, rad) on ``system`` (the
        planning model in use: the estimated grasp). The shoulder's range-of-motion excess is
        ``shoulder_range_error_rad``: the rotation to the nearest in-range orientation (free of
        the angles' singularity); the elbow's and the robot's are read off ``x``. While the robot
        gives way or holds still (``robot_gives_way``), the person's arm pressed against the body
        or the furniture is the person's doing: it is counted, not a violation."""
        m, tol = system.model, system.scene.tolerances
        spec = system.scene.execution
        self.states.append(x)
        self.times.append(t)
        err = system.constraint.error(x)
        self.model_residuals.append((err.pos_m, err.rot_rad))
        self.gaps.append(gap)
        stepped = bool(self._tick_forces)
        if stepped:
            self.force_min.append(min(self._tick_forces))
            self.force_max.append(max(self._tick_forces))
            self._tick_forces = []
        self.tick_forces.append(self.force_max[-1] if stepped else math.nan)
        over = np.maximum(m.x_lower - x, x - m.x_upper)
        over[6:9] = shoulder_range_error_rad
        self.rom = max(self.rom, float(over[6:].max()))
        over[6:] -= spec.rom_tolerance_rad
        if over.max() > 0:
            self.outside += 1
            self._violate(t, f"{JOINT_NAMES[int(np.argmax(over))]} outside its range")
        pair = m.first_collision(x)  # exact, every tick
        if pair is not None and robot_gives_way and _arm_against_surroundings(system, pair):
            self.person_contacts += 1
        elif pair is not None:
            self._violate(t, f"collision {pair}")
        # exact mesh distances cost ~30 ms for all pairs: every `CLEARANCE_PERIOD_S` those of the
        # pairs the bounds cannot place beyond `NEAR_M` (and the smallest of all), in between
        # the pairs that were near at the last pass
        if t >= self._next_full:
            near = batched_validity(system).near_pairs(x, NEAR_M)
            self._near, self._near_d = near.pair_indices, near.distances_m.copy()  # updated below
            d = np.array([near.min_distance_m])
            self._robot_at = x[:6].copy()
            self._next_full = t + CLEARANCE_PERIOD_S
        elif self._near.size:
            still = np.abs(x[:6] - self._robot_at).max() < ROBOT_STILL_RAD
            redo = ~self._robot_only[self._near] if still else np.ones(self._near.size, bool)
            if redo.any():
                self._near_d[redo] = m.distances(x, self._near[redo])
            if not still:
                self._robot_at = x[:6].copy()
            d = self._near_d
        else:
            d = np.array([math.inf])
        self.last_clearance = float(d.min())
        self.clearance = min(self.clearance, self.last_clearance)
        if gap[0] > tol.contact_pos_m or gap[1] > tol.contact_rot_rad:
            self._violate(t, f"grasp gap {gap[0]:.2e} m, {gap[1]:.2e} rad")

    def clearance_of(self, x: np.ndarray, system: CoupledSystem) -> float:
        """The smallest clearance of state ``x`` over the pairs that were near at the last
        full pass [m] (what the planned state's clearance is compared with)."""
        if not self._near.size:
            return math.inf
        return float(system.model.distances(x, self._near).min())

    def _violate(self, t: float, text: str) -> None:
        if not self.violation:
            self.violation = f"t = {t:.2f} s: {text}"

    def quasi_static_force(self, tick_s: float) -> float:
        """The largest force held for at least `QUASI_STATIC_S` [N]."""
        n = max(1, math.ceil(QUASI_STATIC_S / tick_s))
        lows = np.array(self.force_min)
        if len(lows) < n:
            return float(lows.min()) if len(lows) else 0.0
        return float(np.lib.stride_tricks.sliding_window_view(lows, n).min(axis=1).max())


def _arm_against_surroundings(system: CoupledSystem, pair: Any) -> bool:
    """Whether a collision is the person's arm against the body or the furniture."""
    kinds = {o.name: o.kind for o in system.scene.obstacles}
    names = (pair.first, pair.second)
    arm = any(n.startswith("human_") for n in names)
    return arm and any(kinds.get(n) in ("body", "furniture") for n in names)
