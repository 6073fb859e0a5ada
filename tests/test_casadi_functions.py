"""CasADi kinematics, residual, Jacobian and unrolled DLS projector against Pinocchio."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from toolkit import CoupledSystem, UnknownNameError, casadi_functions
from toolkit.geometry.casadi_kinematics import log6

N_STATES = 20
KEYS = {"fk_robot", "fk_human", "residual", "residual_jacobian", "project_dls"}


@pytest.fixture(scope="module")
def supine() -> CoupledSystem:
    return CoupledSystem("supine")


@pytest.fixture(scope="module")
def funcs(supine: CoupledSystem) -> dict[str, ca.Function]:
    return casadi_functions(supine)


def _states(system: CoupledSystem, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = system.model
    return rng.uniform(m.x_lower, m.x_upper, size=(N_STATES, len(m.x_lower)))


def _eval(f: ca.Function, x: np.ndarray) -> np.ndarray:
    return np.array(f(x))


def test_keys_and_names(funcs: dict[str, ca.Function]) -> None:
    assert set(funcs) == KEYS
    for key, f in funcs.items():
        assert f.name() == key
        assert f.name_in() == ["x"]
        assert f.size1_in(0) == 10


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_fk_matches_pinocchio(scene: str, supine: CoupledSystem) -> None:
    system = supine if scene == "supine" else CoupledSystem(scene)
    f = casadi_functions(system)
    m = system.model
    for x in _states(system):
        T_r = _eval(f["fk_robot"], x)
        T_h = _eval(f["fk_human"], x)
        np.testing.assert_allclose(T_r, m.transform_grasp_robot_to_world(x).homogeneous, atol=1e-9)
        np.testing.assert_allclose(T_h, m.transform_grasp_human_to_world(x).homogeneous, atol=1e-9)


def test_residual_and_jacobian_match_constraint(
    supine: CoupledSystem, funcs: dict[str, ca.Function]
) -> None:
    c = supine.constraint
    for x in _states(supine, seed=1):
        e = _eval(funcs["residual"], x).ravel()
        J = _eval(funcs["residual_jacobian"], x)
        assert J.shape == (6, 10)
        np.testing.assert_allclose(e, c.residual(x), atol=1e-9)
        np.testing.assert_allclose(J, c.jacobian(x), atol=1e-8)


def test_jacobian_finite_on_manifold(supine: CoupledSystem, funcs: dict[str, ca.Function]) -> None:
    x = supine.rest_state()  # relative rotation ~ identity: the Taylor branches are used
    J = _eval(funcs["residual_jacobian"], x)
    np.testing.assert_allclose(J, supine.constraint.jacobian(x), atol=1e-8)


def test_log6_branches_match_pinocchio() -> None:
    R = ca.SX.sym("R", 3, 3)
    p = ca.SX.sym("p", 3)
    expr = log6(R, p)
    f = ca.Function("log6", [R, p], [expr])
    df = ca.Function("dlog6", [R, p], [ca.jacobian(expr, ca.vertcat(ca.vec(R), p))])
    rng = np.random.default_rng(2)
    for theta in (0.0, 1e-9, 1e-4, 0.01, 1.0, np.pi / 2, 2.5, np.pi - 1e-4, np.pi):
        for _ in range(3):
            axis = rng.normal(size=3)
            M = pin.SE3(pin.exp3(theta * axis / np.linalg.norm(axis)), rng.normal(size=3))
            v = np.array(f(M.rotation, M.translation)).ravel()
            assert np.all(np.isfinite(v))
            assert np.all(np.isfinite(np.array(df(M.rotation, M.translation))))
            if theta < np.pi:  # at exactly pi the sign of the axis is arbitrary
                np.testing.assert_allclose(v, pin.log6(M).vector, atol=1e-10)


def test_project_dls_converges_and_is_differentiable(
    supine: CoupledSystem, funcs: dict[str, ca.Function]
) -> None:
    rng = np.random.default_rng(3)
    c = supine.constraint
    x0 = supine.rest_state() + rng.uniform(-0.02, 0.02, size=10)
    r0 = np.linalg.norm(c.residual(x0))
    assert r0 > 1e-3
    xp = _eval(funcs["project_dls"], x0).ravel()
    assert np.linalg.norm(c.residual(xp)) < 1e-8
    X = ca.MX.sym("x", 10)
    jac = ca.Function("d_project", [X], [ca.jacobian(funcs["project_dls"](X), X)])
    D = np.array(jac(x0))
    assert D.shape == (10, 10)
    assert np.all(np.isfinite(D))


def test_accepts_scene_name_and_rejects_unknown() -> None:
    f = casadi_functions("supine", dls_steps=2)
    assert set(f) == KEYS
    with pytest.raises(UnknownNameError):
        casadi_functions("no_such_scene")
