"""NumPy geometry backend: Jacobians, residual, local IK and conservative distances."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from toolkit import CoupledSystem
from toolkit.geometry import NumpyDistances, NumpyKinematics
from toolkit.geometry.collision_set import fit_capsule

TOL = 1e-9


def random_states(system: CoupledSystem, n: int, seed: int) -> np.ndarray:
    m = system.model
    return np.random.default_rng(seed).uniform(m.x_lower, m.x_upper, size=(n, 10))


def test_frame_jacobians_equal_pinocchio(supine):
    m = supine.model
    kin = NumpyKinematics(m.tree)
    X = random_states(supine, 20, 1)
    cols = m.v_index
    for frame, fid, c in (
        (kin.grasp_robot, m.frame_grasp_robot, cols[:6]),
        (kin.grasp_human, m.frame_grasp_human, cols[6:]),
    ):
        _, _, J = kin.frame_jacobian(X, frame)
        order = np.argsort([m.tree.column(j) for j in frame.chain])
        for i, x in enumerate(X):
            pin.computeJointJacobians(m.model, m.data, m.q_from_x(x))
            pin.updateFramePlacements(m.model, m.data)
            ref = pin.getFrameJacobian(m.model, m.data, fid, pin.LOCAL_WORLD_ALIGNED)[:, c]
            assert np.abs(J[i][:, order] - ref).max() < TOL


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_contact_error_equals_constraint(scene, request):
    system: CoupledSystem = request.getfixturevalue(scene)
    kin = NumpyKinematics(system.model.tree)
    X = random_states(system, 80, 3)
    X[:5] = system.rest_state()  # on the manifold: zero residual
    pos, rot = kin.contact_error(X)
    for i, x in enumerate(X):
        e = system.constraint.error(x)
        assert abs(pos[i] - e.pos_m) < TOL
        assert abs(rot[i] - e.rot_rad) < TOL
    assert pos[:5].max() < 1e-9


def test_human_ik_reaches_reachable_targets_and_agrees_with_handshake(supine):
    m = supine.model
    kin = NumpyKinematics(m.tree)
    rng = np.random.default_rng(4)
    x0 = supine.rest_state()
    X = np.repeat(x0[None], 40, axis=0)
    X[:, 6:] = np.clip(X[:, 6:] + rng.normal(0.0, 0.15, (40, 4)), m.x_lower[6:], m.x_upper[6:])
    R_t, p_t = kin.grasp_human_pose(X)
    start = np.repeat(x0[None], 40, axis=0)
    result = kin.human_ik(start, R_t, p_t, iterations=50)
    assert result.pos_error_m.max() < 1e-9 and result.rot_error_rad.max() < 1e-8
    assert np.abs(result.q - X[:, 6:]).max() < 1e-7
    handshake = supine.projector("handshake")
    for i in range(5):
        T = pin.SE3(R_t[i], p_t[i])
        q = handshake.human_ik(x0[6:].copy(), T, x0[:6])
        assert np.abs(q - result.q[i]).max() < 1e-6


def test_human_ik_fits_unreachable_targets_within_the_range_of_motion(seated):
    m = seated.model
    kin = NumpyKinematics(m.tree)
    rng = np.random.default_rng(5)
    w = 0.05  # orientation weight [m/rad]
    # targets near reachable poses, moved off them: the weighted fit is at least as good as the
    # arm configuration that generated them
    X = np.repeat(seated.rest_state()[None], 40, axis=0)
    X[:, 6:] += rng.normal(0.0, 0.3, (40, 4))
    X[:, 6:] = np.clip(X[:, 6:], m.x_lower[6:], m.x_upper[6:])
    R_t, p_t = kin.grasp_human_pose(X)
    p_t = p_t + rng.normal(0.0, 0.02, p_t.shape)
    R_t = np.array([R @ pin.exp3(rng.normal(0.0, 0.1, 3)) for R in R_t])
    at_source = kin.human_ik(X, R_t, p_t, iterations=0)
    start = np.repeat(seated.rest_state()[None], 40, axis=0)
    fit = kin.human_ik(start, R_t, p_t, iterations=50, orientation_weight_m=w)
    cost_source = at_source.pos_error_m**2 + (w * at_source.rot_error_rad) ** 2
    cost_fit = fit.pos_error_m**2 + (w * fit.rot_error_rad) ** 2
    assert np.median(cost_fit / cost_source) < 1.0
    # targets of arm configurations beyond the range of motion: the result stays inside it
    Y = X.copy()
    Y[:, 6:] = m.x_upper[6:] + 0.3
    R_y, p_y = kin.grasp_human_pose(Y)
    inside = kin.human_ik(X, R_y, p_y, iterations=30)
    assert np.all(inside.q >= m.x_lower[6:]) and np.all(inside.q <= m.x_upper[6:])
    assert np.any(np.isclose(inside.q, m.x_upper[6:]))


def test_robot_ik_reaches_nearby_targets(seated):
    m = seated.model
    kin = NumpyKinematics(m.tree)
    rng = np.random.default_rng(6)
    x0 = seated.rest_state()
    X = np.repeat(x0[None], 30, axis=0)
    X[:, :6] += rng.normal(0.0, 0.1, (30, 6))
    R_t, p_t = kin.grasp_robot_pose(X)
    result = kin.robot_ik(np.repeat(x0[None], 30, axis=0), R_t, p_t, iterations=30)
    assert result.pos_error_m.max() < 1e-9 and result.rot_error_rad.max() < 1e-9
    assert np.abs(result.q - X[:, :6]).max() < 1e-6


def test_fitted_capsule_covers_its_points():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(300, 3)) * np.array([0.3, 0.05, 0.02])
    a, b, r = fit_capsule(pts)
    ab = b - a
    t = np.clip((pts - a) @ ab / (ab @ ab), 0.0, 1.0)
    assert np.all(np.linalg.norm(pts - (a + t[:, None] * ab), axis=1) <= r)


def test_cutoff_is_exact_below_and_a_lower_bound_above(supine):
    proxy = NumpyDistances.from_model(supine.model)
    rng = np.random.default_rng(3)
    X = supine.rest_state() + rng.normal(0.0, 0.3, (200, 10))
    exact = proxy.pair_distances(X)
    cut = proxy.pair_distances(X, cutoff_m=0.1)
    near = cut < 0.1
    assert np.abs(cut[near] - exact[near]).max() < 1e-12
    assert np.all(cut <= exact + 1e-12)
    assert np.all(cut[~near] >= 0.1)
    assert np.allclose(proxy.clearance(X), exact.min(axis=1))


def test_mount_pairs_can_be_left_out(seated):
    proxy = NumpyDistances.from_model(seated.model)
    keep = proxy.pairs_without("mount")
    names = [str(seated.model.pairs[k]) for k in keep]
    assert names and not any("mobile_base" in n for n in names)
    assert len(keep) < len(seated.model.pairs)
