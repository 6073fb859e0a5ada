"""The shoulder as one ball joint, and its three clinical angles.

The planning model's shoulder is three hinges (flexion, abduction, external rotation) with
coinciding axes origins: Euler angles, singular at 90 degrees of abduction, where flexion and
external rotation turn about the same axis. A real shoulder has no such singularity, so the
physics model makes it one ball joint; the executor reads its orientation back as the three
angles nearest a reference (the timed plan's), by damped least squares.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from toolkit.geometry.tree import KinematicTree

SHOULDER_COLUMNS = (6, 7, 8)
REGULARIZATION = 0.01  # [rad of orientation per rad of angle] see `ShoulderAngles.angles`
_ITERATIONS = 30


class ShoulderAngles:
    """Rotation of the upper arm in the torso (flexion joint's) frame from the three angles, and
    back.

    Args:
        tree: The planning model's kinematic tree (the shoulder hinges' axes and placements).
    """

    def __init__(self, tree: KinematicTree) -> None:
        joints = [tree.columns.index(c) for c in SHOULDER_COLUMNS]
        # relative to the flexion joint's frame (the torso's, whose own rotation the first
        # placement carries)
        self._fixed = [np.eye(3)] + [np.asarray(tree.placements[j][:3, :3]) for j in joints[1:]]
        self._axes = [np.asarray(tree.axes[j]) for j in joints]

    def rotation(self, angles_rad: np.ndarray) -> np.ndarray:
        """The upper arm's orientation in the torso frame (3, 3)."""
        R = np.eye(3)
        for fixed, axis, q in zip(self._fixed, self._axes, angles_rad, strict=True):
            R = R @ fixed @ pin.exp3(axis * q)
        return R

    def quaternion(self, angles_rad: np.ndarray) -> np.ndarray:
        """The same as a MuJoCo quaternion (w, x, y, z)."""
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.rotation(angles_rad).reshape(-1))
        return quat

    def angles(self, quat: np.ndarray, reference_rad: np.ndarray) -> np.ndarray:
        """The three angles (3,) [rad] of the orientation ``quat``, nearest ``reference_rad``.

        Near the singularity an orientation a milliradian away can need flexion and rotation a
        tenth of a radian apart; so the angles minimise the orientation error plus
        `REGULARIZATION` squared times their squared distance from the reference (Tikhonov):
        along the singular direction they stay with the reference, elsewhere they are exact to
        well below a milliradian.
        """
        target = np.empty(9)
        mujoco.mju_quat2Mat(target, np.asarray(quat, dtype=float))
        target = target.reshape(3, 3)
        ref = np.array(reference_rad, dtype=float)
        q = ref.copy()
        lam2 = REGULARIZATION**2
        for _ in range(_ITERATIONS):
            R = self.rotation(q)
            err = pin.log3(R.T @ target)
            J = np.empty((3, 3))  # body-frame Jacobian of the orientation
            for k in range(3):
                dq = np.zeros(3)
                dq[k] = 1e-7
                J[:, k] = pin.log3(R.T @ self.rotation(q + dq)) / 1e-7
            step = np.linalg.solve(J.T @ J + lam2 * np.eye(3), J.T @ err - lam2 * (q - ref))
            q = q + step
            if np.abs(step).max() < 1e-10:
                break
        return q
