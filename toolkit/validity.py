"""State validity: robot limits, range of motion, contact residual, collisions, and why.

A state outside the limits is a reason (``robot_limits``, ``human_rom``), not an error; a state of
the wrong shape or with NaN or infinite values raises `StateError` (see
`toolkit.constraint.finite_state`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolkit.constraint import ContactConstraint, finite_state
from toolkit.gimbal import ABDUCTION, FLEXION, ROTATION, gimbal_room_rad, lacking_gimbal_room
from toolkit.limits import first_joint_outside
from toolkit.model import JOINT_NAMES, ROBOT_JOINT_NAMES, CoupledModel
from toolkit.scene import Tolerances

REASONS: tuple[str, ...] = ("ok", "robot_limits", "human_rom", "contact_residual", "collision")
ROBOT_JOINTS = len(ROBOT_JOINT_NAMES)  # the state's first columns are the robot's


def limits_reason(joint: int) -> str:
    """The reason for joint ``joint`` outside its limits: the robot's, or the arm's range."""
    return "robot_limits" if joint < ROBOT_JOINTS else "human_rom"


@dataclass(frozen=True)
class ValidityResult:
    """Whether a state is valid and, if not, why.

    Attributes:
        valid: True when every test passed.
        reason: One of `REASONS` (the first failing test).
        detail: Human-readable context: the joint, the residual or the colliding pair.
        contact_pos_m: Contact position error [m] (NaN if a limit test failed first).
        contact_rot_rad: Contact orientation error [rad] (NaN if a limit test failed first).
    """

    valid: bool
    reason: str
    detail: str = ""
    contact_pos_m: float = float("nan")
    contact_rot_rad: float = float("nan")

    def __bool__(self) -> bool:
        return self.valid


class ValidityChecker:
    """Checks states against limits, range of motion, contact tolerance and collisions."""

    def __init__(
        self, model: CoupledModel, constraint: ContactConstraint, tolerances: Tolerances
    ) -> None:
        self.model = model
        self.constraint = constraint
        self.tolerances = tolerances

    def within_limits(self, x: object) -> ValidityResult | None:
        """A failing result if a joint is outside its limits, else None."""
        return self._outside_limits(finite_state(self.model, x))

    def _outside_limits(self, x: np.ndarray) -> ValidityResult | None:
        m = self.model
        i = first_joint_outside(x, m.x_lower, m.x_upper)
        if i < 0:
            margin = self.tolerances.gimbal_margin_rad
            if not lacking_gimbal_room(x, m.x_lower, m.x_upper, margin):
                return None
            need = float(gimbal_room_rad(x[ABDUCTION], margin))
            room = {j: min(x[j] - m.x_lower[j], m.x_upper[j] - x[j]) for j in (FLEXION, ROTATION)}
            j = min(room, key=room.get)
            return ValidityResult(
                False,
                "human_rom",
                f"{JOINT_NAMES[j]} = {x[j]:.4f} rad within {need:.4f} rad of its range at "
                f"{JOINT_NAMES[ABDUCTION]} = {x[ABDUCTION]:.4f} rad (the shoulder's gimbal: "
                f"{margin:g} rad of orientation needs that room)",
            )
        return ValidityResult(
            False,
            limits_reason(i),
            f"{JOINT_NAMES[i]} = {x[i]:.4f} rad outside [{m.x_lower[i]:.4f}, {m.x_upper[i]:.4f}]",
        )

    def is_valid(self, x: object) -> ValidityResult:
        """Run every test on ``x``; `StateError` if it is not of shape (10,) or not finite."""
        x = finite_state(self.model, x)
        limits = self._outside_limits(x)
        if limits is not None:
            return limits
        err = self.constraint.error(x)
        tol = self.tolerances
        if err.pos_m > tol.contact_pos_m or err.rot_rad > tol.contact_rot_rad:
            return ValidityResult(
                False,
                "contact_residual",
                f"{err.pos_m:.2e} m, {err.rot_rad:.2e} rad",
                err.pos_m,
                err.rot_rad,
            )
        pair = self.model.first_collision(x)
        if pair is not None:
            return ValidityResult(False, "collision", str(pair), err.pos_m, err.rot_rad)
        return ValidityResult(True, "ok", "", err.pos_m, err.rot_rad)


class MemoizedValidity:
    """`ValidityChecker.is_valid` remembered per exact state (bit-for-bit), for one query.

    A planner checks each waypoint as it creates it and the certification checks the final path
    again; the same deterministic test on the same bits need not run twice. Any state that differs
    in a single bit (a shifted or re-projected waypoint) is checked afresh.
    """

    def __init__(self, checker: ValidityChecker, max_entries: int = 200_000) -> None:
        self.checker = checker
        self.max_entries = max_entries
        self._memo: dict[bytes, ValidityResult] = {}
        self.hits = 0

    def is_valid(self, x: object) -> ValidityResult:
        """`ValidityChecker.is_valid`, looked up first; `StateError` for a malformed state."""
        key = finite_state(self.checker.model, x).tobytes()
        found = self._memo.get(key)
        if found is not None:
            self.hits += 1
            return found
        result = self.checker.is_valid(x)
        if len(self._memo) < self.max_entries:
            self._memo[key] = result
        return result

    def remember(self, x: np.ndarray, contact_pos_m: float, contact_rot_rad: float) -> None:
        """Remember ``x`` (a finite (10,) state) as valid, with its contact errors, as the batched
        test found it (`toolkit.batched_validity`, whose verdicts are the one-state test's;
        its contact errors may differ from the one-state ones by rounding)."""
        key = finite_state(self.checker.model, x).tobytes()
        if key not in self._memo and len(self._memo) < self.max_entries:
            self._memo[key] = ValidityResult(True, "ok", "", contact_pos_m, contact_rot_rad)
