"""CasADi versions of the grasp kinematics, the contact residual and a differentiable projector.

The installed Pinocchio has no ``pinocchio.casadi`` module, so the expressions are built here by
walking the Pinocchio model: for each joint on the chain of a frame, the constant joint placement
(``model.jointPlacements[j]``, relative to the parent joint) is followed by a rotation about the
joint's axis (Rodrigues), and the frame's constant placement (relative to its parent joint) closes
the chain. All joints of the coupled model are 1-DOF revolute joints.

Every function takes the state ``x = [q_R (6, UR5 joint order), q_H (4)]`` [rad] as its one input,
named ``"x"``:

- ``fk_robot``: ``x -> T_r`` (4x4), world pose of frame ``grasp_robot`` [m].
- ``fk_human``: ``x -> T_h`` (4x4), world pose of frame ``grasp_human`` [m].
- ``residual``: ``x -> e`` (6,), ``log6(T_r^-1 T_h)``, linear part first [m, rad], expressed in
  ``grasp_robot``; equal to `ContactConstraint.residual`.
- ``residual_jacobian``: ``x -> J`` (6, 10), ``de/dx`` (symbolic derivative of ``residual``).
- ``project_dls``: ``x -> x_proj`` (10,), a fixed number of unrolled damped Gauss-Newton steps
  ``x <- x - (J^T J + lam I)^-1 J^T e``. Differentiable end to end. Joint limits are NOT enforced
  (the iteration is unconstrained); the result may leave ``[x_lower, x_upper]``.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from toolkit.model import CoupledModel, joint_axis
from toolkit.scene import Scene
from toolkit.system import CoupledSystem

_SMALL_SIN2 = 1e-6  # below this sin(theta)^2 (theta < pi/2), log3 uses its Taylor series
_SMALL_THETA2 = 1e-4  # below this theta^2, the log6 coefficients use their Taylor series


def _rot_axis(axis: np.ndarray, q: ca.SX) -> ca.SX:
    """Rotation by angle ``q`` [rad] about the unit ``axis``: ``c I + s [a]x + (1 - c) a a^T``."""
    a = ca.DM(axis)
    c, s = ca.cos(q), ca.sin(q)
    return c * ca.DM.eye(3) + s * ca.skew(a) + (1 - c) * ca.mtimes(a, a.T)


def _frame_pose(cm: CoupledModel, frame_id: int, x: ca.SX) -> tuple[ca.SX, ca.SX]:
    """World rotation (3x3) and translation (3x1) [m] of a Pinocchio frame as SX of ``x``."""
    model = cm.model
    q_of_idx = {int(idx): k for k, idx in enumerate(cm.q_index)}
    frame = model.frames[frame_id]
    chain = []
    j = frame.parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    R: ca.SX = ca.SX.eye(3)
    p: ca.SX = ca.SX.zeros(3, 1)
    for j in reversed(chain):
        joint = model.joints[j]
        if joint.nq != 1:
            raise NotImplementedError(f"joint {model.names[j]} has nq={joint.nq}")
        placement = model.jointPlacements[j]
        p = p + ca.mtimes(R, ca.DM(placement.translation))
        R = ca.mtimes(R, ca.DM(placement.rotation))
        R = ca.mtimes(R, _rot_axis(joint_axis(joint), x[q_of_idx[joint.idx_q]]))
    p = p + ca.mtimes(R, ca.DM(frame.placement.translation))
    R = ca.mtimes(R, ca.DM(frame.placement.rotation))
    return R, p


def _homogeneous(R: ca.SX, p: ca.SX) -> ca.SX:
    return ca.vertcat(ca.horzcat(R, p), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


def log3(R: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Rotation vector ``w`` (3x1) [rad] and angle ``theta`` in ``[0, pi]`` of a rotation matrix.

    Three branches, selected with ``if_else`` (the inputs of unused branches are replaced by safe
    values so that neither values nor derivatives become NaN):

    - ``cos(theta) < 0``: the axis from the largest column of the symmetric part
      ``(R + R^T)/2 - cos(theta) I = (1 - cos(theta)) a a^T``, signed by the skew part; accurate up
      to ``theta = pi`` (where the log is ambiguous and any sign is returned).
    - small ``sin(theta)^2``: ``w = v (1 + s^2/6 + 3 s^4/40)`` with ``v`` the skew part's vector.
    - otherwise: ``w = theta / sin(theta) v``.
    """
    v = 0.5 * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    s2 = ca.dot(v, v)  # sin(theta)^2
    c = 0.5 * (ca.trace(R) - 1.0)  # cos(theta)
    theta = ca.atan2(ca.sqrt(s2 + 1e-30), c)
    # cos(theta) >= 0, small angle
    small = s2 < _SMALL_SIN2
    w_taylor = v * (1.0 + s2 / 6.0 + 3.0 * s2 * s2 / 40.0)
    # cos(theta) >= 0, nominal
    s_safe = ca.sqrt(ca.if_else(small, 1.0, s2))
    w_nominal = theta / s_safe * v
    # cos(theta) < 0
    obtuse = c < 0
    B = 0.5 * (R + R.T) - c * ca.SX.eye(3)
    d = ca.diag(B)
    col = ca.if_else(
        ca.logic_and(d[0] >= d[1], d[0] >= d[2]),
        B[:, 0],
        ca.if_else(d[1] >= d[2], B[:, 1], B[:, 2]),
    )
    col = ca.if_else(obtuse, col, ca.DM([1.0, 0.0, 0.0]))
    sign = ca.if_else(ca.dot(col, v) >= 0, 1.0, -1.0)
    w_obtuse = theta * sign * col / ca.sqrt(ca.dot(col, col))
    w = ca.if_else(obtuse, w_obtuse, ca.if_else(small, w_taylor, w_nominal))
    return w, theta


def log6(R: ca.SX, p: ca.SX) -> ca.SX:
    """SE(3) log of ``(R, p)`` as a (6,) vector ``[v, w]``, linear part first, like ``pin.log6``."""
    w, theta = log3(R)
    t2 = ca.dot(w, w)  # theta^2
    small = t2 < _SMALL_THETA2
    th = ca.if_else(small, 1.0, theta)
    half_cot = 0.5 / ca.tan(0.5 * th)  # sin(t) / (2 (1 - cos(t))) = cot(t/2) / 2
    alpha = ca.if_else(small, 1.0 - t2 / 12.0 - t2 * t2 / 720.0, th * half_cot)
    beta = ca.if_else(small, 1.0 / 12.0 + t2 / 720.0, 1.0 / (th * th) - half_cot / th)
    lin = alpha * p - 0.5 * ca.cross(w, p) + beta * ca.dot(w, p) * w
    return ca.vertcat(lin, w)


def _coupled_model(
    system_or_scene: CoupledSystem | CoupledModel | Scene | str | Path,
) -> CoupledModel:
    if isinstance(system_or_scene, CoupledSystem):
        return system_or_scene.model
    if isinstance(system_or_scene, CoupledModel):
        return system_or_scene
    return CoupledSystem(system_or_scene).model


def casadi_functions(
    system_or_scene: CoupledSystem | CoupledModel | Scene | str | Path,
    dls_steps: int = 10,
    lam: float = 1e-6,
) -> dict[str, ca.Function]:
    """CasADi functions of the coupled system's grasp kinematics (see the module docstring).

    Args:
        system_or_scene: A `CoupledSystem` (or its `CoupledModel`), a `Scene`, or a scene name or
            TOML path (a `CoupledSystem` is then built; unknown names raise `UnknownNameError`).
        dls_steps: Number of unrolled damped Gauss-Newton steps in ``project_dls``.
        lam: Damping ``lam`` [dimensionless, added to ``J^T J``] of ``project_dls``.

    Returns:
        ``{"fk_robot", "fk_human", "residual", "residual_jacobian", "project_dls"}`` to
        `casadi.Function`, each with the one input ``"x"`` (10,) [rad].
    """
    cm = _coupled_model(system_or_scene)
    n = len(cm.q_index)
    x = ca.SX.sym("x", n)
    R_r, p_r = _frame_pose(cm, cm.frame_grasp_robot, x)
    R_h, p_h = _frame_pose(cm, cm.frame_grasp_human, x)
    # T_r^-1 T_h = (R_r^T R_h, R_r^T (p_h - p_r))
    e = log6(ca.mtimes(R_r.T, R_h), ca.mtimes(R_r.T, p_h - p_r))
    J = ca.jacobian(e, x)
    f_res = ca.Function("residual", [x], [e], ["x"], ["e"])
    f_jac = ca.Function("residual_jacobian", [x], [J], ["x"], ["J"])
    xm = ca.MX.sym("x", n)
    xk = xm
    for _ in range(dls_steps):
        ek, Jk = f_res(xk), f_jac(xk)
        xk = xk - ca.solve(ca.mtimes(Jk.T, Jk) + lam * ca.MX.eye(n), ca.mtimes(Jk.T, ek))
    return {
        "fk_robot": ca.Function("fk_robot", [x], [_homogeneous(R_r, p_r)], ["x"], ["T"]),
        "fk_human": ca.Function("fk_human", [x], [_homogeneous(R_h, p_h)], ["x"], ["T"]),
        "residual": f_res,
        "residual_jacobian": f_jac,
        "project_dls": ca.Function("project_dls", [xm], [xk], ["x"], ["x_proj"]),
    }
