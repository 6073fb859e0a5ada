"""The coupled model and its exported URDF, checked with plain Pinocchio."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from toolkit import JOINT_NAMES, CoupledSystem, StateError, export_urdf

SCENES = ("supine", "seated")


@pytest.fixture(params=SCENES)
def system(request: pytest.FixtureRequest) -> CoupledSystem:
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="module", params=SCENES)
def exported(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> tuple[CoupledSystem, Path, pin.Model]:
    system = request.getfixturevalue(request.param)
    path = export_urdf(system.scene, tmp_path_factory.mktemp("urdf") / "sys.urdf")
    return system, path, pin.buildModelFromUrdf(str(path))


def _q_of(model: pin.Model, x: np.ndarray) -> np.ndarray:
    """Configuration of a plain Pinocchio model for state ``x``, mapped by joint names."""
    q = np.zeros(model.nq)
    for name, value in zip(JOINT_NAMES, x, strict=True):
        q[model.joints[model.getJointId(name)].idx_q] = value
    return q


def _random_states(system: CoupledSystem, n: int, seed: int) -> np.ndarray:
    m = system.model
    return np.random.default_rng(seed).uniform(m.x_lower, m.x_upper, size=(n, 10))


def _human_obstacle_distance(system: CoupledSystem, x: np.ndarray, obstacle: str) -> float:
    m = system.model
    d = m.distances(x)
    ks = [
        k
        for k, p in enumerate(m.pairs)
        if obstacle in (p.first, p.second)
        and (p.first.startswith("human_") or p.second.startswith("human_"))
    ]
    return float(d[ks].min())


def test_exported_urdf_loads(exported: tuple[CoupledSystem, Path, pin.Model]) -> None:
    system, _, model = exported
    assert model.nq == 10
    assert sorted(model.names[1:]) == sorted(JOINT_NAMES)
    assert model.existFrame("grasp_robot")
    assert model.existFrame("grasp_human")
    lower = np.array([model.lowerPositionLimit[_q_index(model, n)] for n in JOINT_NAMES])
    upper = np.array([model.upperPositionLimit[_q_index(model, n)] for n in JOINT_NAMES])
    np.testing.assert_array_equal(lower, system.model.x_lower)
    np.testing.assert_array_equal(upper, system.model.x_upper)
    np.testing.assert_allclose(system.model.x_lower[6:], system.scene.human.rom_lower_rad)
    np.testing.assert_allclose(system.model.x_upper[6:], system.scene.human.rom_upper_rad)


def _q_index(model: pin.Model, name: str) -> int:
    return model.joints[model.getJointId(name)].idx_q


def test_exported_frames_match_coupled_model(
    exported: tuple[CoupledSystem, Path, pin.Model],
) -> None:
    system, _, model = exported
    data = model.createData()
    fr, fh = model.getFrameId("grasp_robot"), model.getFrameId("grasp_human")
    for x in _random_states(system, 20, seed=3):
        pin.framesForwardKinematics(model, data, _q_of(model, x))
        T_r = system.model.transform_grasp_robot_to_world(x)
        T_h = system.model.transform_grasp_human_to_world(x)
        np.testing.assert_allclose(data.oMf[fr].homogeneous, T_r.homogeneous, atol=1e-12)
        np.testing.assert_allclose(data.oMf[fh].homogeneous, T_h.homogeneous, atol=1e-12)


def test_frames_coincide_at_rest(exported: tuple[CoupledSystem, Path, pin.Model]) -> None:
    system, _, model = exported
    data = model.createData()
    pin.framesForwardKinematics(model, data, _q_of(model, system.rest_state()))
    T_r = data.oMf[model.getFrameId("grasp_robot")]
    T_h = data.oMf[model.getFrameId("grasp_human")]
    assert np.linalg.norm(pin.log6(T_r.inverse() * T_h).vector) < 1e-9


def test_exported_collision_geometry_loads(
    exported: tuple[CoupledSystem, Path, pin.Model],
) -> None:
    system, path, model = exported
    geom = pin.buildGeomFromUrdf(model, str(path), pin.COLLISION)
    owners = {model.frames[o.parentFrame].name for o in geom.geometryObjects}
    assert {"base_link", "wrist_3_link", "robot_gripper", "human_upper_arm", "human_forearm"} <= (
        owners
    )
    assert {f"obstacle_{o.name}" for o in system.scene.obstacles} <= owners
    for o in geom.geometryObjects:
        if o.meshPath and Path(o.meshPath).suffix:
            assert Path(o.meshPath).is_file(), o.meshPath


def test_collision_pairs(system: CoupledSystem) -> None:
    m = system.model
    pairs = {frozenset((p.first, p.second)) for p in m.pairs}
    assert len(pairs) == len(m.pairs)
    assert frozenset(("robot_gripper", "human_forearm")) not in pairs
    assert frozenset(("human_upper_arm", "human_forearm")) not in pairs
    for o in system.scene.obstacles:
        if o.kind in ("body", "furniture"):
            for capsule in ("human_upper_arm", "human_forearm"):
                assert frozenset((capsule, o.name)) in pairs, (capsule, o.name)
        if o.kind == "mount":
            assert frozenset(("base_link", o.name)) not in pairs
            assert frozenset(("robot_gripper", o.name)) in pairs
    # human_clearance's pairs: every arm-vs-body/furniture pair, and only arm-vs-obstacle pairs
    arm = {"human_upper_arm", "human_forearm"}
    env = {frozenset((m.pairs[k].first, m.pairs[k].second)) for k in m.human_environment_pairs}
    body_or_furniture = {o.name for o in system.scene.obstacles if o.kind != "mount"}
    obstacles = {o.name for o in system.scene.obstacles}
    assert {frozenset((a, o)) for a in arm for o in body_or_furniture} <= env
    assert all(p & arm and p & obstacles for p in env)


def test_first_collision_agrees_with_distances(system: CoupledSystem) -> None:
    m = system.model
    rng = np.random.default_rng(7)
    rest = system.rest_state()
    states = [rest]
    states += [
        m.check_state(np.clip(rest + rng.normal(0, 0.3, 10), m.x_lower, m.x_upper))
        for _ in range(25)
    ]
    states += list(_random_states(system, 25, seed=8))
    n_colliding = 0
    for x in states:
        pair = m.first_collision(x)
        d = m.distances(x)
        assert (pair is not None) == bool(np.any(d <= 0.0))
        if pair is not None:
            n_colliding += 1
            assert d[m.pairs.index(pair)] <= 0.0
    assert 0 < n_colliding < len(states)


def test_known_collision_supine(supine: CoupledSystem) -> None:
    """Shoulder extended 60 deg: the supine person's arm goes down into the bed."""
    m = supine.model
    x = supine.rest_state()
    x[6] = math.radians(-60.0)
    assert _human_obstacle_distance(supine, x, "bed") < 0.0
    pair = m.first_collision(x)
    assert pair is not None
    assert "bed" in (pair.first, pair.second)


def test_rest_pose_is_clear(system: CoupledSystem) -> None:
    m = system.model
    x = system.rest_state()
    assert m.human_clearance(x) > 0.0
    assert m.first_collision(x) is None
    assert m.min_distance(x)[0] > 0.0


def test_check_state(system: CoupledSystem) -> None:
    m = system.model
    x = system.rest_state()
    np.testing.assert_array_equal(m.check_state(x), x)
    np.testing.assert_array_equal(m.check_state(list(x)), x)
    bad_shape = x[:9]
    with_nan = x.copy()
    with_nan[3] = np.nan
    with_inf = x.copy()
    with_inf[8] = np.inf
    beyond = x.copy()
    beyond[2] = math.pi + 0.1  # elbow_joint is limited to +-pi
    beyond_rom = x.copy()
    beyond_rom[9] = -0.1  # elbow flexion below 0
    for bad in (bad_shape, x.reshape(2, 5), with_nan, with_inf, beyond, beyond_rom, "abc"):
        with pytest.raises(StateError):
            m.check_state(bad, name="start")
    with pytest.raises(StateError, match="elbow_joint") as info:
        m.check_state(beyond, name="goal")
    assert info.value.name == "goal"
    np.testing.assert_array_equal(m.check_state(beyond, limits=False), beyond)


def test_state_mapping_roundtrip(system: CoupledSystem) -> None:
    m = system.model
    x = _random_states(system, 1, seed=11)[0]
    np.testing.assert_array_equal(m.x_from_q(m.q_from_x(x)), x)
    for i, name in enumerate(JOINT_NAMES):
        assert m.q_from_x(x)[_q_index(m.model, name)] == x[i]
