"""CasADi versions of the grasp kinematics, the contact residual and a differentiable projector.

The installed Pinocchio has no ``pinocchio.casadi`` module, so the expressions are built by the
CasADi geometry backend (`toolkit.geometry.casadi_kinematics`) from the model's kinematic tree.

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

from toolkit.geometry.casadi_kinematics import frame_pose, log6
from toolkit.model import CoupledModel
from toolkit.scene import Scene
from toolkit.system import CoupledSystem


def _homogeneous(R: ca.SX, p: ca.SX) -> ca.SX:
    return ca.vertcat(ca.horzcat(R, p), ca.DM([[0.0, 0.0, 0.0, 1.0]]))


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
    tree = cm.tree
    n = len(tree.x_lower)
    x = ca.SX.sym("x", n)
    R_r, p_r = frame_pose(tree, tree.frames["grasp_robot"], x)
    R_h, p_h = frame_pose(tree, tree.frames["grasp_human"], x)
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
