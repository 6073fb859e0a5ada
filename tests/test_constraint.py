"""The contact residual log6(T_r^-1 T_h) and its analytic Jacobian."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from toolkit import JOINT_NAMES, ContactConstraint, CoupledSystem, export_urdf

EPS = 1e-6
N_STATES = 10


@pytest.fixture(params=["supine", "seated"])
def system(request: pytest.FixtureRequest) -> CoupledSystem:
    return request.getfixturevalue(request.param)


def _states(system: CoupledSystem, n: int, seed: int) -> np.ndarray:
    """Random in-limit states whose residual rotation stays clear of pi (where log6 is singular)."""
    m, c = system.model, system.constraint
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < n:
        x = rng.uniform(m.x_lower, m.x_upper)
        if np.linalg.norm(c.residual(x)[3:]) < np.pi - 0.2:
            out.append(x)
    return np.array(out)


def test_residual_zero_at_rest(system: CoupledSystem) -> None:
    c = system.constraint
    x = system.rest_state()
    assert c.residual(x).shape == (6,)
    assert np.linalg.norm(c.residual(x)) < 1e-9
    err = c.error(x)
    assert err.pos_m < 1e-9 and err.rot_rad < 1e-9


def test_jacobian_matches_finite_differences(system: CoupledSystem) -> None:
    c = system.constraint
    states = np.vstack([system.rest_state()[None, :], _states(system, N_STATES, seed=0)])
    for x in states:
        J = c.jacobian(x)
        assert J.shape == (6, 10)
        J_fd = np.empty((6, 10))
        for k in range(10):
            dx = np.zeros(10)
            dx[k] = EPS
            J_fd[:, k] = (c.residual(x + dx) - c.residual(x - dx)) / (2 * EPS)
        np.testing.assert_allclose(J, J_fd, atol=1e-6, rtol=0)
        e, J2 = c.residual_and_jacobian(x)
        np.testing.assert_array_equal(J2, J)
        np.testing.assert_allclose(e, c.residual(x), atol=1e-15)


def test_residual_matches_exported_urdf(system: CoupledSystem, tmp_path: Path) -> None:
    model = pin.buildModelFromUrdf(str(export_urdf(system.scene, tmp_path / "sys.urdf")))
    data = model.createData()
    fr, fh = model.getFrameId("grasp_robot"), model.getFrameId("grasp_human")
    c = ContactConstraint(system.model)
    for x in np.vstack([system.rest_state()[None, :], _states(system, N_STATES, seed=1)]):
        q = np.zeros(model.nq)
        for name, value in zip(JOINT_NAMES, x, strict=True):
            q[model.joints[model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(model, data, q)
        T_r, T_h = data.oMf[fr], data.oMf[fh]
        expected = pin.log6(T_r.inverse() * T_h).vector
        np.testing.assert_allclose(c.residual(x), expected, atol=1e-12)
        err = c.error(x)
        assert err.pos_m == pytest.approx(np.linalg.norm(expected[:3]), abs=1e-12)
        assert err.rot_rad == pytest.approx(np.linalg.norm(expected[3:]), abs=1e-12)
