"""NumPy batched kinematics of both chains, built from the coupled Pinocchio model.

The model is walked once, as `toolkit.casadi_functions` does symbolically: each joint's constant
placement relative to its parent joint (``model.jointPlacements[j]``) is followed by a rotation
about the joint's axis (Rodrigues); a frame's constant placement (relative to its parent joint)
closes its chain. Every function then works on a batch of ``N`` states at once:

- `BatchedKinematics.joint_transforms`: world poses of the model's joints, ``(N, njoints, 3, 3)``
  rotations and ``(N, njoints, 3)`` positions [m].
- `BatchedKinematics.transform_grasp_robot_to_world` / ``..._human_to_world``: ``(N, 4, 4)``.
- `BatchedKinematics.human_ik`: damped least squares on the 4 arm joints toward target poses of
  ``grasp_human``, position weighted over orientation like `HandshakeProjector.human_ik`, clipped
  to the range of motion after every step.
- `BatchedKinematics.robot_ik`: the same on the 6 robot joints toward targets of ``grasp_robot``,
  clipped to the robot's limits (a local re-solve, not the closed form).
- `BatchedKinematics.contact_error`: position [m] and orientation [rad] norms of
  ``log6(T_r^-1 T_h)``, equal to `ContactConstraint.error`.

States are ``x = [q_R (6), q_H (4)]`` [rad], shape ``(N, 10)``. All joints are 1-DOF revolute.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolkit.model import CoupledModel, joint_axis

_SMALL_SIN = 1e-4  # below this sin(theta) (theta < pi/2), log3 uses its Taylor series
_SMALL_THETA2 = 1e-4  # below this theta^2, the log6 coefficients use their Taylor series
ROBOT = slice(0, 6)
HUMAN = slice(6, 10)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays (cheaper than `np.cross` for small rows)."""
    out = np.empty_like(u)
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def log3(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation vectors ``w`` (N, 3) [rad] and angles ``theta`` (N,) in ``[0, pi]`` of (N, 3, 3).

    Three regimes: ``cos(theta) < 0`` takes the axis from the largest column of the symmetric part
    (accurate up to ``pi``); a small ``sin(theta)`` uses the Taylor series; otherwise
    ``w = theta / sin(theta) v`` with ``v`` the skew part's vector.
    """
    v = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1
    )
    s = np.linalg.norm(v, axis=-1)  # sin(theta)
    c = np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0)  # cos(theta)
    theta = np.arctan2(s, c)
    small = s < _SMALL_SIN
    scale = np.where(small, 1.0 + s * s / 6.0 + 3.0 * s**4 / 40.0, theta / np.where(small, 1.0, s))
    w = v * scale[:, None]
    obtuse = c < 0.0
    if np.any(obtuse):
        Ro, co, vo, to = R[obtuse], c[obtuse], v[obtuse], theta[obtuse]
        B = 0.5 * (Ro + np.swapaxes(Ro, 1, 2)) - co[:, None, None] * np.eye(3)
        k = np.argmax(np.diagonal(B, axis1=1, axis2=2), axis=1)
        col = B[np.arange(len(k)), :, k]
        col = col / np.linalg.norm(col, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ni,ni->n", col, vo) >= 0.0, 1.0, -1.0)
        w[obtuse] = (to * sign)[:, None] * col
    return w, theta


def log6_linear(w: np.ndarray, theta: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Linear part (N, 3) of the SE(3) log of ``(exp(w), p)``, like ``pin.log6(M).linear``."""
    t2 = theta * theta
    small = t2 < _SMALL_THETA2
    th = np.where(small, 1.0, theta)
    half_cot = 0.5 / np.tan(0.5 * th)
    alpha = np.where(small, 1.0 - t2 / 12.0 - t2 * t2 / 720.0, th * half_cot)
    beta = np.where(small, 1.0 / 12.0 + t2 / 720.0, 1.0 / (th * th) - half_cot / th)
    wp = np.einsum("ni,ni->n", w, p)
    return alpha[:, None] * p - 0.5 * _cross(w, p) + (beta * wp)[:, None] * w


@dataclass(frozen=True)
class _Joint:
    """One revolute joint of the model, as the batched walk needs it."""

    id: int  # Pinocchio joint id
    parent: int  # Pinocchio id of the parent joint (0: the world)
    column: int  # column of its angle in the state x
    R_place: np.ndarray  # (3, 3) rotation of the placement in the parent joint
    p_place: np.ndarray  # (3,) translation of the placement in the parent joint [m]
    axis: np.ndarray  # (3,) unit axis in the joint's frame
    axis_outer: np.ndarray  # (3, 3) a a^T
    axis_skew: np.ndarray  # (3, 3) [a]x


@dataclass(frozen=True)
class _Frame:
    """A frame: its parent joint, constant placement and the chain of joints from the world."""

    joint: int
    R_place: np.ndarray
    p_place: np.ndarray
    chain: tuple[int, ...]  # Pinocchio joint ids, root first
    stack: np.ndarray  # (3, 4) [R_place | p_place]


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


class BatchedKinematics:
    """Forward kinematics, grasp-frame Jacobians, local IK and the contact residual for batches.

    Args:
        model: The coupled model; only its Pinocchio kinematic tree and limits are read.
    """

    def __init__(self, model: CoupledModel) -> None:
        self.model = model
        pm = model.model
        column_of_idx_q = {int(idx): k for k, idx in enumerate(model.q_index)}
        self.njoints = pm.njoints
        joints: list[_Joint] = []
        for j in range(1, pm.njoints):
            jm = pm.joints[j]
            if jm.nq != 1:
                raise NotImplementedError(f"joint {pm.names[j]} has nq={jm.nq}")
            a = joint_axis(jm)
            pl = pm.jointPlacements[j]
            joints.append(
                _Joint(
                    j,
                    int(pm.parents[j]),
                    column_of_idx_q[int(jm.idx_q)],
                    np.array(pl.rotation),
                    np.array(pl.translation),
                    a,
                    np.outer(a, a),
                    _skew(a),
                )
            )
        self.joints = tuple(joints)
        # per joint: [R_place | R_place [a]x | R_place a | p_place] (3, 8)
        self._stack = {
            jt.id: np.hstack(
                [
                    jt.R_place,
                    jt.R_place @ jt.axis_skew,
                    (jt.R_place @ jt.axis)[:, None],
                    jt.p_place[:, None],
                ]
            )
            for jt in joints
        }
        self._ancestors: dict[tuple[int, ...], set[int]] = {}
        self._joint_by_id = {jt.id: jt for jt in joints}
        self.robot_joint_ids = tuple(jt.id for jt in joints if jt.column < 6)
        self.human_joint_ids = tuple(jt.id for jt in joints if jt.column >= 6)
        self.grasp_robot = self._frame(model.frame_grasp_robot)
        self.grasp_human = self._frame(model.frame_grasp_human)
        self.x_lower = model.x_lower.copy()
        self.x_upper = model.x_upper.copy()

    def _frame(self, frame_id: int) -> _Frame:
        pm = self.model.model
        f = pm.frames[frame_id]
        chain = []
        j = int(f.parentJoint)
        while j > 0:
            chain.append(j)
            j = int(pm.parents[j])
        return _Frame(
            int(f.parentJoint),
            np.array(f.placement.rotation),
            np.array(f.placement.translation),
            tuple(reversed(chain)),
            np.hstack([np.array(f.placement.rotation), np.array(f.placement.translation)[:, None]]),
        )

    # -- forward kinematics ----------------------------------------------------------------------
    def joint_transforms(
        self, x: np.ndarray, joint_ids: tuple[int, ...] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (N, njoints, 3, 3) and positions (N, njoints, 3) [m] of the joints.

        Index 0 is the world (identity). ``joint_ids`` restricts the walk to those joints and
        their ancestors (the others are left as zeros); by default every joint is computed.
        """
        poses = self._walk(np.atleast_2d(np.asarray(x, dtype=float)), joint_ids)
        n = len(np.atleast_2d(x))
        R = np.zeros((n, self.njoints, 3, 3))
        p = np.zeros((n, self.njoints, 3))
        R[:, 0] = np.eye(3)
        for j, (Rj, pj) in poses.items():
            R[:, j], p[:, j] = Rj, pj
        return R, p

    def _walk(
        self, x: np.ndarray, joint_ids: tuple[int, ...] | None
    ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """``{joint id: (R (N, 3, 3), p (N, 3))}`` for the requested joints and their ancestors.

        ``R_j = M (c I + s [a]x + (1 - c) a a^T) = c M + s M[a]x + (1 - c) (M a) a^T`` with
        ``M = R_parent R_place``: one matrix product per joint on the stacked rows.
        """
        if joint_ids is None:
            wanted = None
        else:
            key = tuple(joint_ids)
            wanted = self._ancestors.get(key)
            if wanted is None:
                wanted = set()
                for j in joint_ids:
                    while j > 0:
                        wanted.add(j)
                        j = self._joint_by_id[j].parent
                self._ancestors[key] = wanted
        n = x.shape[0]
        out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for jt in self.joints:  # parents precede children in Pinocchio
            if wanted is not None and jt.id not in wanted:
                continue
            q = x[:, jt.column]
            c, s = np.cos(q), np.sin(q)
            if jt.parent == 0:
                G = np.broadcast_to(self._stack[jt.id], (n, 3, 8))
                p = np.broadcast_to(jt.p_place, (n, 3))
            else:
                Rp, pp = out[jt.parent]
                G = (Rp.reshape(-1, 3) @ self._stack[jt.id]).reshape(n, 3, 8)
                p = pp + G[:, :, 7]
            R = (
                c[:, None, None] * G[:, :, 0:3]
                + s[:, None, None] * G[:, :, 3:6]
                + ((1.0 - c)[:, None] * G[:, :, 6])[:, :, None] * jt.axis[None, None, :]
            )
            out[jt.id] = (R, p)
        return out

    def _frame_pose(self, x: np.ndarray, frame: _Frame) -> tuple[np.ndarray, np.ndarray]:
        poses = self._walk(np.atleast_2d(np.asarray(x, dtype=float)), (frame.joint,))
        return _place(*poses[frame.joint], frame)

    def grasp_robot_pose(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (N, 3, 3) and position (N, 3) [m] of ``grasp_robot``."""
        return self._frame_pose(x, self.grasp_robot)

    def grasp_human_pose(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World rotation (N, 3, 3) and position (N, 3) [m] of ``grasp_human``."""
        return self._frame_pose(x, self.grasp_human)

    def transform_grasp_robot_to_world(self, x: np.ndarray) -> np.ndarray:
        """World poses (N, 4, 4) of ``grasp_robot``."""
        return _homogeneous(*self.grasp_robot_pose(x))

    def transform_grasp_human_to_world(self, x: np.ndarray) -> np.ndarray:
        """World poses (N, 4, 4) of ``grasp_human``."""
        return _homogeneous(*self.grasp_human_pose(x))

    def frame_jacobian(
        self, x: np.ndarray, frame: _Frame
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World pose and world-aligned Jacobian (N, 6, len(chain)) of a frame (linear first).

        Column k belongs to ``frame.chain[k]``: linear part ``a_k x (p_frame - o_k)``, angular
        part ``a_k`` (world axis ``a_k`` and origin ``o_k`` of the joint).
        """
        poses = self._walk(np.atleast_2d(np.asarray(x, dtype=float)), (frame.joint,))
        Rf, pf = _place(*poses[frame.joint], frame)
        cols = []
        for j in frame.chain:
            Rk, pk = poses[j]
            a = (Rk.reshape(-1, 3) @ self._joint_by_id[j].axis).reshape(-1, 3)
            cols.append(np.concatenate([_cross(a, pf - pk), a], axis=-1))
        return Rf, pf, np.stack(cols, axis=-1)

    # -- local inverse kinematics ----------------------------------------------------------------
    def _dls(
        self,
        x: np.ndarray,
        frame: _Frame,
        R_target: np.ndarray,
        p_target: np.ndarray,
        iterations: int,
        orientation_weight_m: float,
        damping: float,
        tol_pos_m: float,
        tol_rot_rad: float,
        evaluate_last: bool = True,
        step_tol_rad: float = 0.0,
    ) -> IKResult:
        x = np.array(np.atleast_2d(x), dtype=float)
        cols = np.array([self._joint_by_id[j].column for j in frame.chain])
        lo, hi = self.x_lower[cols], self.x_upper[cols]
        w = np.array([1.0, 1.0, 1.0, *(3 * [orientation_weight_m])])  # [1, m/rad]
        eye = damping * np.eye(len(cols))
        it = 0
        last_step = np.inf
        while True:
            Rf, pf, J = self.frame_jacobian(x, frame)
            e_p = p_target - pf
            e_r, theta = log3(R_target @ np.swapaxes(Rf, 1, 2))
            pos = np.linalg.norm(e_p, axis=-1)
            converged = np.all(pos <= tol_pos_m) and np.all(theta <= tol_rot_rad)
            if it == iterations or converged or last_step < step_tol_rad:
                return IKResult(x[:, cols].copy(), pos, theta, it, Rf, pf)
            Jw = w[None, :, None] * J
            ew = w * np.concatenate([e_p, e_r], axis=-1)
            A = np.swapaxes(Jw, 1, 2) @ Jw + eye
            b = np.einsum("nki,nk->ni", Jw, ew)
            dq = np.linalg.solve(A, b[..., None])[..., 0]
            new = np.clip(x[:, cols] + dq, lo, hi)
            last_step = float(np.abs(new - x[:, cols]).max())
            x[:, cols] = new
            it += 1
            if it == iterations and not evaluate_last:  # errors and pose from before this step
                return IKResult(x[:, cols].copy(), pos, theta, it, Rf, pf)

    def human_ik(
        self,
        x: np.ndarray,
        R_target: np.ndarray,
        p_target: np.ndarray,
        iterations: int = 50,
        orientation_weight_m: float = 0.05,
        damping: float = 1e-4,
        tol_pos_m: float = 1e-9,
        tol_rot_rad: float = 1e-9,
        step_tol_rad: float = 0.0,
    ) -> IKResult:
        """Arm angles whose ``grasp_human`` best matches the targets, within the range of motion.

        Damped least squares on ``q_H`` from ``x[:, 6:]`` (the robot angles are ignored): the
        error is ``[p_t - p, w_o log3(R_t R^T)]`` in world axes with the orientation weighted by
        ``orientation_weight_m`` [m/rad] (position first, as `HandshakeProjector.human_ik`); every
        step is clipped to the range of motion. Stops after ``iterations``, when every state of
        the batch is within both tolerances, or when the last step moved no angle by more than
        ``step_tol_rad`` (a target the arm cannot reach exactly).

        Args:
            x: States (N, 10) [rad]; ``x[:, 6:]`` is the initial guess.
            R_target, p_target: Target rotations (N, 3, 3) and positions (N, 3) [m].
        """
        return self._dls(
            x,
            self.grasp_human,
            R_target,
            p_target,
            iterations,
            orientation_weight_m,
            damping,
            tol_pos_m,
            tol_rot_rad,
            step_tol_rad=step_tol_rad,
        )

    def robot_ik(
        self,
        x: np.ndarray,
        R_target: np.ndarray,
        p_target: np.ndarray,
        iterations: int = 20,
        orientation_weight_m: float = 0.1,
        damping: float = 1e-6,
        tol_pos_m: float = 1e-9,
        tol_rot_rad: float = 1e-9,
        evaluate_last: bool = True,
    ) -> IKResult:
        """Robot angles whose ``grasp_robot`` matches the targets, near ``x[:, :6]``, in limits.

        The same damped least squares as `human_ik`, on the 6 robot joints: a local re-solve
        (it stays on the branch of the initial guess), not the closed form of `RobotIK`. With
        ``evaluate_last=False`` the kinematics are not evaluated after the last step (the errors,
        ``R`` and ``p`` returned are those before it), which saves one pass in rollouts.
        """
        return self._dls(
            x,
            self.grasp_robot,
            R_target,
            p_target,
            iterations,
            orientation_weight_m,
            damping,
            tol_pos_m,
            tol_rot_rad,
            evaluate_last,
        )

    # -- contact residual ------------------------------------------------------------------------
    def contact_error(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Norms of the linear [m] and angular [rad] parts of ``log6(T_r^-1 T_h)``, each (N,)."""
        poses = self._walk(
            np.atleast_2d(np.asarray(x, dtype=float)),
            (self.grasp_robot.joint, self.grasp_human.joint),
        )
        (Rr, pr), (Rh, ph) = (
            _place(*poses[f.joint], f) for f in (self.grasp_robot, self.grasp_human)
        )
        RrT = np.swapaxes(Rr, 1, 2)
        w, theta = log3(RrT @ Rh)
        lin = log6_linear(w, theta, np.einsum("nij,nj->ni", RrT, ph - pr))
        return np.linalg.norm(lin, axis=-1), theta


def _place(Rj: np.ndarray, pj: np.ndarray, frame: _Frame) -> tuple[np.ndarray, np.ndarray]:
    """World pose of ``frame`` from the world pose of its parent joint."""
    n = Rj.shape[0]
    G = (Rj.reshape(-1, 3) @ frame.stack).reshape(n, 3, 4)
    return G[:, :, :3], pj + G[:, :, 3]


def _homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.zeros((R.shape[0], 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T
