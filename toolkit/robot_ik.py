"""Closed-form inverse kinematics of the UR5 for a world pose of the ``grasp_robot`` frame.

Wraps ``ur_analytic_ik`` (all 8 branches). Its base frame is Pinocchio's ``base_link`` turned by
pi about z (tested against Pinocchio FK). Since the UR5's joints span +-2 pi, each branch is
shifted by multiples of 2 pi to the angle nearest a seed, so that paths never jump by a full turn.

Near some singular poses the library finds a solution that does not reproduce the pose, drops it
and says so on the process's standard output (C++ ``std::cout``), where it would land inside
``m4c plan --json``. Its calls therefore run with file descriptor 1 pointed at the null device
(`quiet_stdout`, about 3 us a call).
"""

from __future__ import annotations

import ctypes
import functools
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import ur_analytic_ik

from toolkit.model import GRASP_ROBOT_FRAME, CoupledModel

TWO_PI = 2.0 * np.pi
UR5_A2_M = -0.425  # DH link length of the upper arm [m]
UR5_A3_M = -0.39225  # DH link length of the forearm [m]
UR5_D5_M = 0.09465  # DH offset of the second wrist joint [m]
_UR_BASE_TO_PIN_BASE = np.diag([-1.0, -1.0, 1.0, 1.0])  # rotation by pi about z


@functools.cache
def _devnull_fd() -> int:
    """A descriptor of the null device, opened once per process."""
    return os.open(os.devnull, os.O_WRONLY)


_LIBC = ctypes.CDLL(None)
_STDOUT_LOCK = threading.Lock()  # descriptor 1 is the process's: one redirection at a time


@contextmanager
def quiet_stdout() -> Iterator[None]:
    """Send what native code writes to file descriptor 1 to the null device meanwhile.

    C's own stdout buffer is flushed before (so that nothing written earlier is lost) and after
    (so that nothing written meanwhile comes out later). Python's ``sys.stdout`` is not touched;
    nothing in the block may print, and another thread's native output meanwhile is dropped.
    """
    with _STDOUT_LOCK:
        _LIBC.fflush(None)
        saved = os.dup(1)
        try:
            os.dup2(_devnull_fd(), 1)
            yield
        finally:
            _LIBC.fflush(None)
            os.dup2(saved, 1)
            os.close(saved)


def branch_flags(q_R: np.ndarray) -> np.ndarray:
    """Configuration flags (shoulder, elbow, wrist) in {-1, 0, +1} of robot angles (..., 6).

    The 8 inverse-kinematics branches of a pose have 8 distinct flag triples; along a continuous
    path the flags change only through a singular configuration (a flag of 0): shoulder over the
    base axis, arm stretched (elbow at 0), or wrist axes aligned (``sin q5 = 0``).
    """
    q = np.asarray(q_R, dtype=float)
    q23 = q[..., 1] + q[..., 2]
    # horizontal reach of the second wrist joint along the arm's plane: its sign is the shoulder
    reach = (
        UR5_A2_M * np.cos(q[..., 1]) + UR5_A3_M * np.cos(q23) + UR5_D5_M * np.sin(q23 + q[..., 3])
    )
    return np.stack([np.sign(reach), np.sign(q[..., 2]), np.sign(np.sin(q[..., 4]))], axis=-1)


@dataclass(frozen=True)
class RobotIKSolution:
    """The branch nearest a seed: joint angles (6) [rad] and its distance to the seed (max-abs)."""

    q: np.ndarray
    distance_rad: float


class RobotIK:
    """All UR5 inverse-kinematics branches for a ``grasp_robot`` pose in the world."""

    def __init__(self, model: CoupledModel) -> None:
        q0 = model.q_from_x(np.zeros(10))
        pin.framesForwardKinematics(model.model, model.data, q0)
        T_world_base = model.data.oMf[model.model.getFrameId("base_link")].homogeneous
        T_world_tool = model.data.oMf[model.frame_tool].homogeneous
        T_world_grasp = model.data.oMf[model.model.getFrameId(GRASP_ROBOT_FRAME)].homogeneous
        T_grasp_tool = np.linalg.inv(T_world_grasp) @ T_world_tool
        self._set_frames(T_world_base, T_grasp_tool, model.x_lower[:6], model.x_upper[:6])

    def _set_frames(
        self,
        T_world_base: np.ndarray,
        T_grasp_tool: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> None:
        self._T_base_world = np.linalg.inv(np.asarray(T_world_base, dtype=float))
        self._T_grasp_tool = np.asarray(T_grasp_tool, dtype=float)
        self.lower = np.array(lower, dtype=float)
        self.upper = np.array(upper, dtype=float)

    @classmethod
    def from_frames(
        cls,
        T_world_base: np.ndarray,
        T_grasp_tool: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> RobotIK:
        """The IK of a UR5 whose ``base_link`` is at ``T_world_base`` (4x4), for the pose of a
        frame that ``tool0`` is at ``T_grasp_tool`` (4x4) from, within joint limits ``lower`` ..
        ``upper`` (6) [rad] (a second robot, not the scene's)."""
        ik = cls.__new__(cls)  # no scene model to read the frames from
        ik._set_frames(T_world_base, T_grasp_tool, lower, upper)
        return ik

    def _lib_pose(self, T_world_grasp: np.ndarray) -> np.ndarray:
        """The tool pose in ``ur_analytic_ik``'s base frame (4x4, contiguous) for a world pose of
        the grasp frame."""
        T_base_tool = self._T_base_world @ T_world_grasp @ self._T_grasp_tool
        return np.ascontiguousarray(_UR_BASE_TO_PIN_BASE @ T_base_tool)

    def branches(self, T_world_grasp: np.ndarray) -> np.ndarray:
        """All branches (k, 6) [rad], angles in (-pi, pi]; k = 0 when the pose is out of reach."""
        T_lib = self._lib_pose(T_world_grasp)
        with quiet_stdout():
            sols = ur_analytic_ik.ur5.inverse_kinematics(T_lib)
        return _finite_branches(sols)

    def nearest_each(
        self, T_world_grasps: list[np.ndarray] | np.ndarray, seed: np.ndarray
    ) -> list[RobotIKSolution | None]:
        """`nearest` of each pose (4x4) for one ``seed``, the same solutions, with one
        redirection of standard output and one unwrapping for all of them."""
        if not len(T_world_grasps):
            return []
        # the same products as `_lib_pose`, on the stacked poses (the same bits)
        libs = _UR_BASE_TO_PIN_BASE @ (
            self._T_base_world @ np.asarray(T_world_grasps, dtype=float) @ self._T_grasp_tool
        )
        with quiet_stdout():
            sols = [ur_analytic_ik.ur5.inverse_kinematics(T) for T in libs]
        blocks = [_finite_branches(b) for b in sols]
        q = self.unwrap_to_seed(np.concatenate(blocks), seed)
        ends = np.cumsum([len(b) for b in blocks])[:-1]
        return [self._nearest_of(part, seed) for part in np.split(q, ends)]

    def unwrap_to_seed(self, branches: np.ndarray, seed: np.ndarray) -> np.ndarray:
        """Shift each angle by multiples of 2 pi toward ``seed``, staying within the limits."""
        q = branches + TWO_PI * np.round((seed - branches) / TWO_PI)
        q = np.where(q > self.upper, q - TWO_PI, q)
        q = np.where(q < self.lower, q + TWO_PI, q)
        return q

    def same_branch(self, T_world_grasp: np.ndarray, reference: np.ndarray) -> np.ndarray | None:
        """The branch with the configuration flags of ``reference``, unwrapped to the angles
        nearest it; None if that branch does not reach the pose or leaves the limits."""
        b = self.branches(T_world_grasp)
        if b.shape[0] == 0:
            return None
        match = np.all(branch_flags(b) == branch_flags(reference), axis=1)
        if not match.any():
            return None
        q = self.unwrap_to_seed(b[match][:1], reference)[0]
        if np.any(q < self.lower) or np.any(q > self.upper):
            return None
        return q

    def nearest(
        self, T_world_grasp: np.ndarray, seed: np.ndarray, branches: np.ndarray | None = None
    ) -> RobotIKSolution | None:
        """The in-limit branch nearest ``seed`` (max-abs joint distance), or None if none exists.

        ``branches`` may pass the result of `branches` for this pose, to avoid solving twice.
        """
        b = self.branches(T_world_grasp) if branches is None else branches
        if b.shape[0] == 0:
            return None
        return self._nearest_of(self.unwrap_to_seed(b, seed), seed)

    def _nearest_of(self, q: np.ndarray, seed: np.ndarray) -> RobotIKSolution | None:
        """Of branches ``q`` (k, 6) unwrapped to ``seed``, the in-limit one nearest it."""
        q = q[np.all((q >= self.lower) & (q <= self.upper), axis=1)]
        if not len(q):
            return None
        d = np.abs(q - seed).max(axis=1)
        k = int(np.argmin(d))
        return RobotIKSolution(q[k].copy(), float(d[k]))


def _finite_branches(sols: list) -> np.ndarray:
    """``ur_analytic_ik``'s solutions as (k, 6) [rad], those with a NaN or infinity left out."""
    if not len(sols):
        return np.empty((0, 6))
    out = np.asarray(sols, dtype=float).reshape(-1, 6)
    return out[np.all(np.isfinite(out), axis=1)]
