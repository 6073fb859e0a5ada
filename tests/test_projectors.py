"""Projectors onto the contact manifold: success, residual, joint limits, failure reasons."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from toolkit import (
    PROJECTOR_NAMES,
    ContactConstraint,
    CoupledSystem,
    UnknownNameError,
)
from toolkit.projectors import FAILURE_REASONS, DLSProjector

TOL = 1e-6
N_STATES = 10


@pytest.fixture(params=["supine", "seated"])
def system(request: pytest.FixtureRequest) -> CoupledSystem:
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="module")
def unreachable(supine: CoupledSystem) -> CoupledSystem:
    """The supine scene with the robot (and its pedestal) moved 3 m away from the person."""
    scene = supine.scene
    shift = np.array([0.0, 3.0, 0.0])
    base = dataclasses.replace(
        scene.robot.base, xyz_m=tuple(np.add(scene.robot.base.xyz_m, shift).tolist())
    )
    obstacles = tuple(
        dataclasses.replace(
            o, pose=dataclasses.replace(o.pose, xyz_m=tuple(np.add(o.pose.xyz_m, shift).tolist()))
        )
        if o.kind == "mount"
        else o
        for o in scene.obstacles
    )
    moved = dataclasses.replace(
        scene, robot=dataclasses.replace(scene.robot, base=base), obstacles=obstacles
    )
    return CoupledSystem(moved)


def _within_limits(system: CoupledSystem, x: np.ndarray) -> bool:
    m = system.model
    return bool(np.all(x >= m.x_lower) and np.all(x <= m.x_upper))


def _on_manifold(system: CoupledSystem, x: np.ndarray) -> bool:
    err = ContactConstraint(system.model).error(x)
    return err.pos_m < TOL and err.rot_rad < TOL


@pytest.mark.parametrize("name", PROJECTOR_NAMES)
def test_projects_perturbed_rest(system: CoupledSystem, name: str) -> None:
    projector = system.projector(name)
    assert projector.name == name
    rest = system.rest_state()
    rng = np.random.default_rng(0)
    for _ in range(N_STATES):
        x = rest + rng.normal(0.0, 0.05, size=10)
        x_in = x.copy()
        r = projector.project(x)
        np.testing.assert_array_equal(x, x_in)  # the input is not modified
        assert r.success, r.reason
        assert r.reason == ""
        assert r.x.shape == (10,)
        assert _on_manifold(system, r.x)
        assert _within_limits(system, r.x)
        err = ContactConstraint(system.model).error(r.x)
        assert r.residual_pos_m == pytest.approx(err.pos_m, abs=1e-12)
        assert r.residual_rot_rad == pytest.approx(err.rot_rad, abs=1e-12)
        assert np.abs(r.x - rest).max() < 1.0  # stays near the start, no branch jump


@pytest.mark.parametrize("name", PROJECTOR_NAMES)
def test_manifold_point_is_fixed(system: CoupledSystem, name: str) -> None:
    rest = system.rest_state()
    r = system.projector(name).project(rest)
    assert r.success
    np.testing.assert_allclose(r.x, rest, atol=1e-6)


class _RecordingConstraint(ContactConstraint):
    """A contact constraint that records every state its Jacobian is evaluated at."""

    def __init__(self, *args: object) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self.states: list[np.ndarray] = []

    def residual_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.states.append(np.array(x, copy=True))
        return super().residual_and_jacobian(x)


def test_dls_keeps_limits_during_iteration(supine: CoupledSystem) -> None:
    m, c = supine.model, supine.constraint
    rest = supine.rest_state()
    # a manifold point with the elbow fully extended (at its lower ROM bound, 0)
    x_H = rest.copy()
    x_H[9] = m.x_lower[9]
    on = supine.projector("analytic").project(x_H)
    assert on.success and on.x[9] == m.x_lower[9]
    # move the robot until the unconstrained Gauss-Newton step would hyper-extend the elbow
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = on.x.copy()
        x[:6] += rng.normal(0.0, 0.05, size=6)
        e, J = c.residual_and_jacobian(x)
        step = -np.linalg.lstsq(J, e, rcond=None)[0]
        if x[9] + step[9] < m.x_lower[9] - 1e-3:
            break
    else:
        pytest.fail("no start found whose Newton step leaves the range of motion")
    recording = _RecordingConstraint(m)
    r = DLSProjector(m, recording).project(x)
    assert r.success
    assert len(recording.states) >= 2
    for it in recording.states:
        assert _within_limits(supine, it)
    assert _within_limits(supine, r.x)
    assert _on_manifold(supine, r.x)


def test_analytic_clips_arm_to_rom(system: CoupledSystem) -> None:
    m = system.model
    rest = system.rest_state()
    x = rest.copy()
    x[9] = m.x_lower[9] - 0.2  # elbow hyper-extended
    x[7] = m.x_lower[7] - 0.3  # adducted past the range (a pose the robot can hold once clipped)
    r = system.projector("analytic").project(x)
    assert r.success, r.reason
    np.testing.assert_array_equal(r.x[6:], np.clip(x[6:], m.x_lower[6:], m.x_upper[6:]))
    assert _within_limits(system, r.x)
    assert _on_manifold(system, r.x)


@pytest.mark.parametrize("name", ["analytic", "handshake"])
def test_unreachable(unreachable: CoupledSystem, supine: CoupledSystem, name: str) -> None:
    r = unreachable.projector(name).project(supine.rest_state())
    assert not r.success
    assert r.reason == "unreachable"
    assert r.residual_pos_m > 1.0


def test_dls_fails_without_raising_when_unreachable(
    unreachable: CoupledSystem, supine: CoupledSystem
) -> None:
    r = unreachable.projector("dls").project(supine.rest_state())
    assert not r.success
    assert r.reason in FAILURE_REASONS
    assert _within_limits(unreachable, r.x)


def test_unknown_projector(supine: CoupledSystem) -> None:
    with pytest.raises(UnknownNameError) as info:
        supine.projector("nope")
    assert info.value.kind == "projector"
    assert set(info.value.known) == set(PROJECTOR_NAMES)
