"""The closed-loop contact constraint between the robot's and the person's grasp frames.

With ``T_r(x)`` the world pose of ``grasp_robot`` and ``T_h(x)`` that of ``grasp_human``, the
residual is ``e(x) = log6(T_r^-1 T_h)`` (linear part first, expressed in ``grasp_robot``); it is
zero exactly on the contact manifold. Its Jacobian follows from the local frame Jacobians:
``de/dx = Jlog6(M) (J_h - Ad(M^-1) J_r)`` with ``M = T_r^-1 T_h``.

Every public method takes a state of shape (10,) with finite values and raises `StateError`
otherwise (see `finite_state`); any finite state gives a finite residual and Jacobian, inside the
joint limits or not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from toolkit.model import JOINT_NAMES, CoupledModel

_STATE_SHAPE = (len(JOINT_NAMES),)


def finite_state(model: CoupledModel, x: object, name: str = "x") -> np.ndarray:
    """``x`` as a float array of shape (10,) with finite values, or `StateError` naming ``name``.

    The same test as ``model.check_state(x, name, limits=False)``, which gives the error; a
    well-formed state takes a shortcut (its dot product with itself is finite, or else the full
    test runs), since the constraint, the projectors and the validity test take one per call.
    """
    try:
        arr = np.asarray(x, dtype=float)
        if arr.shape == _STATE_SHAPE and math.isfinite(arr @ arr):
            return arr
    except (TypeError, ValueError):
        pass
    return model.check_state(x, name, limits=False)


@dataclass(frozen=True)
class ContactError:
    """Position [m] and orientation [rad] norms of the contact residual."""

    pos_m: float
    rot_rad: float


class ContactConstraint:
    """Residual ``(6,)`` and Jacobian ``(6, 10)`` of the grasp loop closure."""

    dim = 6

    def __init__(self, model: CoupledModel) -> None:
        self.model = model
        self._v_index = model.v_index

    def relative_transform(self, x: object) -> pin.SE3:
        """``T_r^-1 T_h``: the human grasp frame seen from the robot's."""
        m = self.model
        m.forward(finite_state(m, x))
        return m.data.oMf[m.frame_grasp_robot].actInv(m.data.oMf[m.frame_grasp_human])

    def residual(self, x: object) -> np.ndarray:
        """``log6(T_r^-1 T_h)`` as a (6,) array, linear part first [m, rad]."""
        return pin.log6(self.relative_transform(x)).vector.copy()

    def error(self, x: object) -> ContactError:
        """Position and orientation error norms at ``x``."""
        r = self.residual(x)
        return ContactError(float(np.linalg.norm(r[:3])), float(np.linalg.norm(r[3:])))

    def jacobian(self, x: object) -> np.ndarray:
        """Derivative of `residual` with respect to the state, (6, 10)."""
        m = self.model
        q = m.q_from_x(finite_state(m, x))
        pin.computeJointJacobians(m.model, m.data, q)
        pin.updateFramePlacements(m.model, m.data)
        T_r = m.data.oMf[m.frame_grasp_robot]
        M = T_r.actInv(m.data.oMf[m.frame_grasp_human])
        J_r = pin.getFrameJacobian(m.model, m.data, m.frame_grasp_robot, pin.LOCAL)
        J_h = pin.getFrameJacobian(m.model, m.data, m.frame_grasp_human, pin.LOCAL)
        J = pin.Jlog6(M) @ (J_h - M.inverse().action @ J_r)
        return J[:, self._v_index]

    def residual_and_jacobian(self, x: object) -> tuple[np.ndarray, np.ndarray]:
        """Both at once (one kinematics pass)."""
        J = self.jacobian(x)
        m = self.model
        M = m.data.oMf[m.frame_grasp_robot].actInv(m.data.oMf[m.frame_grasp_human])
        return pin.log6(M).vector.copy(), J
