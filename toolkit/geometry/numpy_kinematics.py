"""NumPy backend: batched kinematics of both chains over a `KinematicTree`.

Every function works on a batch of ``N`` states ``x = [q_R (6), q_H (4)]`` [rad], shape (N, 10):
world poses of the joints and frames, world-aligned frame Jacobians, damped least-squares IK on
either chain (the human's is the MPPI dynamics' and the handshake projector's), and the contact
residual's norms.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np

from toolkit.geometry.lie import log3, log6_linear
from toolkit.geometry.ops import NUMPY
from toolkit.geometry.tree import FrameSpec, KinematicTree

GRASP_ROBOT_FRAME = "grasp_robot"
GRASP_HUMAN_FRAME = "grasp_human"
# default iterations, orientation weight [m/rad] and damping of each chain's `dls_ik`
HUMAN_IK = MappingProxyType({"iterations": 50, "orientation_weight_m": 0.05, "damping": 1e-4})
ROBOT_IK = MappingProxyType({"iterations": 20, "orientation_weight_m": 0.1, "damping": 1e-6})


def _rows(R: np.ndarray) -> list[list[np.ndarray]]:
    """Components ``R[i][j]`` (N,) of rotations (N, 3, 3)."""
    return [[R[:, i, j] for j in range(3)] for i in range(3)]


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays (cheaper than `np.cross` for small rows)."""
    out = np.empty_like(u)
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


def rotation_log(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation vectors (N, 3) [rad] and angles (N,) of rotations (N, 3, 3) (`lie.log3`)."""
    w, theta = log3(_rows(R), NUMPY)
    return np.stack(w, axis=-1), theta


@dataclass(frozen=True)
class IKResult:
    """Outcome of a batched inverse-kinematics solve.

    Attributes:
        q: Joint angles (N, n) [rad], within the limits.
        pos_error_m: Final position error norms (N,) [m].
        rot_error_rad: Final orientation error norms (N,) [rad].
        iterations: Iterations run (the same for the whole batch).
        R, p: World rotation (N, 3, 3) and position (N, 3) [m] of the frame at ``q``.
    """

    q: np.ndarray
    pos_error_m: np.ndarray
    rot_error_rad: np.ndarray
    iterations: int
    R: np.ndarray
    p: np.ndarray


class DLSEvaluation(NamedTuple):
    """One evaluation of a damped least-squares IK at a batch of joint angles: error norms
    ``pos_m`` (N,) [m] and ``rot_rad`` (N,) [rad], the 6-vector ``error`` (N, 6) (linear first)
    and its Jacobian (N, 6, n) with respect to the angles, and the frame's ``pose`` (any)."""

    pos_m: np.ndarray
    rot_rad: np.ndarray
    error: np.ndarray
    jacobian: np.ndarray
    pose: Any


def damped_least_squares(
    evaluate: Callable[[np.ndarray], DLSEvaluation],
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    iterations: int,
    orientation_weight_m: float,
    damping: float,
    tol_pos_m: float,
    tol_rot_rad: float,
    step_tol_rad: float,
    evaluate_last: bool = True,
) -> tuple[np.ndarray, DLSEvaluation, int]:
    """The damped least-squares iteration every IK here runs, on a batch of angles ``q`` (N, n).

    Each step solves ``(Jw^T Jw + damping I) dq = Jw^T ew`` with the orientation rows of the
    error and Jacobian weighted by ``orientation_weight_m`` [m/rad], and clips ``q + dq`` to
    ``[lower, upper]``. Stops after ``iterations`` steps, when every state of the batch is within
    both tolerances, or when the last step moved no angle by more than ``step_tol_rad``. With
    ``evaluate_last=False`` the angles are not evaluated after the last step (the evaluation
    returned is the one before it). Returns the angles, the last evaluation and the steps run.
    """
    q = np.array(q, dtype=float)
    w = np.array([1.0, 1.0, 1.0, *(3 * [orientation_weight_m])])  # [1, m/rad]
    eye = damping * np.eye(q.shape[1])
    it = 0
    last_step = np.inf
    while True:
        ev = evaluate(q)
        converged = np.all(ev.pos_m <= tol_pos_m) and np.all(ev.rot_rad <= tol_rot_rad)
        if it == iterations or converged or last_step < step_tol_rad:
            return q, ev, it
        Jw = w[None, :, None] * ev.jacobian
        ew = w * ev.error
        A = np.swapaxes(Jw, 1, 2) @ Jw + eye
        b = np.einsum("nki,nk->ni", Jw, ew)
        new = np.clip(q + np.linalg.solve(A, b[..., None])[..., 0], lower, upper)
        last_step = float(np.abs(new - q).max())
        q = new
        it += 1
        if it == iterations and not evaluate_last:
            return q, ev, it


class TreeKinematics:
    """Batched forward kinematics of any `KinematicTree` of one-angle joints (the coupled
    model's, or a second robot's: `toolkit.bathing.WiperModel`)."""

    def __init__(self, tree: KinematicTree) -> None:
        self.tree = tree
        self.x_lower, self.x_upper = tree.x_lower, tree.x_upper
        # per joint: [R_place | R_place [a]x | R_place a | p_place] (3, 8)
        self._stack = {}
        for k, (M, a) in enumerate(zip(tree.placements, tree.axes, strict=True)):
            skew = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            R = M[:3, :3]
            self._stack[k + 1] = np.hstack([R, R @ skew, (R @ a)[:, None], M[:3, 3:4]])
        self._wanted: dict[tuple[int, ...], frozenset[int]] = {}

    def walk(
        self, x: np.ndarray, joints: tuple[int, ...] | None = None
    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """``{joint id: (R (N, 3, 3), p (N, 3) [m])}``, world poses of ``joints`` (default: all)
        and their ancestors.

        ``R_j = c M + s M [a]x + (1 - c) (M a) a^T`` with ``M = R_parent R_place``: one matrix
        product per joint on the stacked rows.
        """
        x = np.atleast_2d(np.asarray(x, dtype=float))
        tree = self.tree
        wanted = None
        if joints is not None:
            key = tuple(joints)
            wanted = self._wanted.get(key)
            if wanted is None:
                wanted = self._wanted[key] = tree.ancestors(key)
        n = x.shape[0]
        out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for k, parent in enumerate(tree.parents):  # parents precede children
            j = k + 1
            if wanted is not None and j not in wanted:
                continue
            q = x[:, tree.columns[k]]
            c, s = np.cos(q), np.sin(q)
            if parent == 0:
                G = np.broadcast_to(self._stack[j], (n, 3, 8))
                p = np.broadcast_to(self._stack[j][:, 7], (n, 3))
            else:
                Rp, pp = out[parent]
                G = (Rp.reshape(-1, 3) @ self._stack[j]).reshape(n, 3, 8)
                p = pp + G[:, :, 7]
            R = (
                c[:, None, None] * G[:, :, 0:3]
                + s[:, None, None] * G[:, :, 3:6]
                + ((1.0 - c)[:, None] * G[:, :, 6])[:, :, None] * tree.axes[k][None, None, :]
            )
            out[j] = (R, p)
        return out

    def joint_transforms(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (N, J + 1, 3, 3) and positions (N, J + 1, 3) [m] of every joint,
        indexed by Pinocchio joint id (0: the world)."""
        poses = self.walk(x)
        n = np.atleast_2d(x).shape[0]
        R = np.zeros((n, self.tree.njoints + 1, 3, 3))
        p = np.zeros((n, self.tree.njoints + 1, 3))
        R[:, 0] = np.eye(3)
        for j, (Rj, pj) in poses.items():
            R[:, j], p[:, j] = Rj, pj
        return R, p


class NumpyKinematics(TreeKinematics):
    """Batched forward kinematics, frame Jacobians, local IK and the contact residual."""

    def __init__(self, tree: KinematicTree) -> None:
        super().__init__(tree)
        self.grasp_robot = tree.frames[GRASP_ROBOT_FRAME]
        self.grasp_human = tree.frames[GRASP_HUMAN_FRAME]

    def frame_pose(
        self, x: np.ndarray, frame: FrameSpec, poses: dict[int, Any] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (N, 3, 3) and position (N, 3) [m] of a frame."""
        n = np.atleast_2d(x).shape[0]
        if frame.joint == 0:
            M = frame.placement
            return np.broadcast_to(M[:3, :3], (n, 3, 3)), np.broadcast_to(M[:3, 3], (n, 3))
        poses = self.walk(x, (frame.joint,)) if poses is None else poses
        Rj, pj = poses[frame.joint]
        G = (Rj.reshape(-1, 3) @ frame.placement[:3]).reshape(n, 3, 4)
        return G[:, :, :3], pj + G[:, :, 3]

    def grasp_robot_pose(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (N, 3, 3) and position (N, 3) [m] of ``grasp_robot``."""
        return self.frame_pose(x, self.grasp_robot)

    def grasp_human_pose(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (N, 3, 3) and position (N, 3) [m] of ``grasp_human``."""
        return self.frame_pose(x, self.grasp_human)

    def transform_frame_to_world(self, x: np.ndarray, frame: FrameSpec) -> np.ndarray:
        """World poses (N, 4, 4) of a frame."""
        R, p = self.frame_pose(x, frame)
        T = np.zeros((R.shape[0], 4, 4))
        T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, p, 1.0
        return T

    def frame_jacobian(
        self, x: np.ndarray, frame: FrameSpec
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World pose and world-aligned Jacobian (N, 6, len(chain)) of a frame (linear first).

        Column k belongs to ``frame.chain[k]``: linear part ``a_k x (p_frame - o_k)``, angular
        part ``a_k`` (world axis ``a_k`` and origin ``o_k`` of the joint).
        """
        poses = self.walk(x, (frame.joint,))
        Rf, pf = self.frame_pose(x, frame, poses)
        cols = []
        for j in frame.chain:
            Rk, pk = poses[j]
            a = (Rk.reshape(-1, 3) @ self.tree.axes[j - 1]).reshape(-1, 3)
            cols.append(np.concatenate([_cross(a, pf - pk), a], axis=-1))
        return Rf, pf, np.stack(cols, axis=-1)

    def dls_ik(
        self,
        x: np.ndarray,
        frame: FrameSpec,
        R_target: np.ndarray,
        p_target: np.ndarray,
        *,
        iterations: int,
        orientation_weight_m: float,
        damping: float,
        tol_pos_m: float = 1e-9,
        tol_rot_rad: float = 1e-9,
        step_tol_rad: float = 0.0,
        evaluate_last: bool = True,
    ) -> IKResult:
        """Angles of the joints on ``frame``'s chain whose frame best matches the targets.

        Damped least squares from ``x`` (N, 10) (the other angles are kept): the error is
        ``[p_t - p, w_o log3(R_t R^T)]`` in world axes, the orientation weighted by
        ``orientation_weight_m`` [m/rad]; every step is clipped to the joint limits. Stops after
        ``iterations``, when every state of the batch is within both tolerances, or when the last
        step moved no angle by more than ``step_tol_rad`` (a target the chain cannot reach). With
        ``evaluate_last=False`` the kinematics are not evaluated after the last step (the errors,
        ``R`` and ``p`` returned are those before it), which saves one pass in rollouts.

        Args:
            R_target, p_target: Target rotations (N, 3, 3) and positions (N, 3) [m].
        """
        x = np.array(np.atleast_2d(x), dtype=float)
        cols = np.array([self.tree.column(j) for j in frame.chain])

        def evaluate(q: np.ndarray) -> DLSEvaluation:
            x[:, cols] = q
            Rf, pf, J = self.frame_jacobian(x, frame)
            e_p = p_target - pf
            e_r, theta = rotation_log(R_target @ np.swapaxes(Rf, 1, 2))
            error = np.concatenate([e_p, e_r], axis=-1)
            return DLSEvaluation(np.linalg.norm(e_p, axis=-1), theta, error, J, (Rf, pf))

        q, last, it = damped_least_squares(
            evaluate,
            x[:, cols],
            self.x_lower[cols],
            self.x_upper[cols],
            iterations=iterations,
            orientation_weight_m=orientation_weight_m,
            damping=damping,
            tol_pos_m=tol_pos_m,
            tol_rot_rad=tol_rot_rad,
            step_tol_rad=step_tol_rad,
            evaluate_last=evaluate_last,
        )
        return IKResult(q, last.pos_m, last.rot_rad, it, *last.pose)

    def human_ik(
        self, x: np.ndarray, R_target: np.ndarray, p_target: np.ndarray, **options: Any
    ) -> IKResult:
        """`dls_ik` of the arm's 4 joints toward targets of ``grasp_human`` (within the range of
        motion; the robot angles are ignored); ``options`` override `HUMAN_IK`."""
        return self.dls_ik(x, self.grasp_human, R_target, p_target, **{**HUMAN_IK, **options})

    def robot_ik(
        self, x: np.ndarray, R_target: np.ndarray, p_target: np.ndarray, **options: Any
    ) -> IKResult:
        """`dls_ik` of the robot's 6 joints toward targets of ``grasp_robot``, near ``x[:, :6]``:
        a local re-solve on the initial guess's branch, not the closed form; ``options``
        override `ROBOT_IK`."""
        return self.dls_ik(x, self.grasp_robot, R_target, p_target, **{**ROBOT_IK, **options})

    def contact_error(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Norms of the linear [m] and angular [rad] parts of ``log6(T_r^-1 T_h)``, each (N,)."""
        poses = self.walk(x, (self.grasp_robot.joint, self.grasp_human.joint))
        Rr, pr = self.frame_pose(x, self.grasp_robot, poses)
        Rh, ph = self.frame_pose(x, self.grasp_human, poses)
        RrT = np.swapaxes(Rr, 1, 2)
        w, theta = log3(_rows(RrT @ Rh), NUMPY)
        p = np.einsum("nij,nj->ni", RrT, ph - pr)
        lin = log6_linear(w, theta, (p[:, 0], p[:, 1], p[:, 2]), NUMPY)
        return np.sqrt(lin[0] ** 2 + lin[1] ** 2 + lin[2] ** 2), theta
