"""Closed-form UR5 inverse kinematics of the grasp frame, checked against Pinocchio FK."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from toolkit import CoupledSystem
from toolkit.robot_ik import TWO_PI

N_CONFIGS = 30


@pytest.fixture(params=["supine", "seated"])
def system(request: pytest.FixtureRequest) -> CoupledSystem:
    return request.getfixturevalue(request.param)


def _fk(system: CoupledSystem, q_R: np.ndarray) -> pin.SE3:
    """World pose of ``grasp_robot`` by plain Pinocchio FK on the system model."""
    m = system.model
    q = m.q_from_x(np.concatenate([q_R, np.zeros(4)]))
    data = m.model.createData()
    pin.framesForwardKinematics(m.model, data, q)
    return pin.SE3(data.oMf[m.model.getFrameId("grasp_robot")])


def _configs(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, size=(N_CONFIGS, 6))


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * a))


def test_branches_reproduce_pose_and_contain_original(system: CoupledSystem) -> None:
    for q in _configs(seed=0):
        T = _fk(system, q)
        branches = system.ik.branches(T.homogeneous)
        assert 1 <= branches.shape[0] <= 8
        assert np.all(branches > -np.pi - 1e-12) and np.all(branches <= np.pi + 1e-12)
        for b in branches:
            err = pin.log6(_fk(system, b).actInv(T)).vector
            assert np.linalg.norm(err) < 1e-9
        gap = np.abs(_wrap(branches - q)).max(axis=1).min()
        assert gap < 1e-7


def test_out_of_reach_has_no_branch(system: CoupledSystem) -> None:
    T = _fk(system, np.zeros(6)).homogeneous.copy()
    T[:3, 3] += [5.0, 0.0, 0.0]
    assert system.ik.branches(T).shape == (0, 6)
    assert system.ik.nearest(T, np.zeros(6)) is None


def test_nearest_returns_seed_branch(system: CoupledSystem) -> None:
    ik = system.ik
    for q in _configs(seed=1)[:10]:
        T = _fk(system, q).homogeneous
        sol = ik.nearest(T, q)
        assert sol is not None
        np.testing.assert_allclose(sol.q, q, atol=1e-7)
        assert sol.distance_rad == pytest.approx(np.abs(sol.q - q).max())
        assert np.all(sol.q >= ik.lower) and np.all(sol.q <= ik.upper)
        # unwrap: the seed shifted by a full turn (where the limits allow) gives the shifted angles
        shift = np.where(q < 0, TWO_PI, -TWO_PI)
        shift[2] = 0.0  # elbow_joint is limited to +-pi
        shifted = q + shift
        assert np.all(shifted >= ik.lower) and np.all(shifted <= ik.upper)
        sol = ik.nearest(T, shifted)
        assert sol is not None
        np.testing.assert_allclose(sol.q, shifted, atol=1e-7)


def test_nearest_is_nearest_in_limit_branch(system: CoupledSystem) -> None:
    ik = system.ik
    rng = np.random.default_rng(2)
    shifts = TWO_PI * np.arange(-2, 3)
    for q in _configs(seed=2)[:10]:
        T = _fk(system, q).homogeneous
        seed = rng.uniform(ik.lower, ik.upper)
        sol = ik.nearest(T, seed)
        assert sol is not None
        assert np.all(sol.q >= ik.lower) and np.all(sol.q <= ik.upper)
        assert np.linalg.norm(pin.log6(_fk(system, sol.q).actInv(pin.SE3(T))).vector) < 1e-9
        # brute force over every in-limit full-turn shift of every branch, joint by joint
        best = np.inf
        for b in ik.branches(T):
            cand = b[:, None] + shifts[None, :]  # (6, 5)
            inside = (cand >= ik.lower[:, None]) & (cand <= ik.upper[:, None])
            dist = np.where(inside, np.abs(cand - seed[:, None]), np.inf).min(axis=1)
            best = min(best, float(dist.max()))
        assert sol.distance_rad == pytest.approx(best, abs=1e-12)


def test_nearest_each_is_nearest_of_each_pose(system: CoupledSystem) -> None:
    """The batch gives, pose by pose, what `nearest` gives alone (out-of-reach poses: None)."""
    ik = system.ik
    poses = [_fk(system, q).homogeneous for q in _configs(seed=3)[:12]]
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.0]  # out of the UR5's reach
    poses.insert(4, far)
    seed = np.random.default_rng(3).uniform(ik.lower, ik.upper)
    got = ik.nearest_each(poses, seed)
    assert len(got) == len(poses) and got[4] is None
    for T, sol in zip(poses, got, strict=True):
        ref = ik.nearest(T, seed)
        assert (sol is None) == (ref is None)
        if ref is not None:
            np.testing.assert_array_equal(sol.q, ref.q)
            assert sol.distance_rad == ref.distance_rad
    assert ik.nearest_each([far], seed) == [None]


# A tool pose in ur_analytic_ik's base frame (met by a lattice search, supine goal seed 4) for
# which the library drops a solution that does not reproduce it and prints a warning on stdout.
WARNING_POSE = np.array(
    [
        [0.91649414905081, -0.200024045276832, 0.3464518091549297, 0.009640239304035875],
        [-0.40004809055366325, -0.45824707452540514, 0.793707215497803, 0.294927566887084],
        [-3.1452488370460553e-16, -0.8660254037844385, -0.5000000000000003, 0.16500000000000004],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def test_the_librarys_warnings_stay_off_stdout(supine, capfd):
    """`branches` returns what the library returns for that pose, each branch reproducing the
    pose by Pinocchio FK, and nothing reaches file descriptor 1 (where `m4c plan --json`
    prints); Python's own stdout still works afterwards."""
    import ur_analytic_ik

    from toolkit import robot_ik

    ik = supine.ik
    raw = ur_analytic_ik.ur5.inverse_kinematics(WARNING_POSE)
    # the library itself prints (if a new version stops, `quiet_stdout` can go)
    assert "incorrect IK solution" in capfd.readouterr().out
    T_base_tool = robot_ik._UR_BASE_TO_PIN_BASE @ WARNING_POSE  # the same rotation undoes it
    T_world_grasp = np.linalg.inv(ik._T_base_world) @ T_base_tool @ np.linalg.inv(ik._T_grasp_tool)
    branches = ik.branches(T_world_grasp)
    print("after")
    out = capfd.readouterr().out
    assert out == "after\n"
    assert len(branches) == len(raw) > 0
    for q_R in branches:
        err = pin.log6(_fk(supine, q_R).inverse() * pin.SE3(T_world_grasp)).vector
        assert np.linalg.norm(err) < 1e-6
