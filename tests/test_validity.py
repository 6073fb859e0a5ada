"""Validity reasons: ok, robot_limits, human_rom, contact_residual, collision."""

from __future__ import annotations

import math

import numpy as np
import pytest

from toolkit import CoupledSystem, StateError
from toolkit.validity import REASONS


@pytest.fixture(params=["supine", "seated"])
def system(request: pytest.FixtureRequest) -> CoupledSystem:
    return request.getfixturevalue(request.param)


def test_rest_is_ok(system: CoupledSystem) -> None:
    r = system.is_valid(system.rest_state())
    assert r.valid and bool(r)
    assert r.reason == "ok"
    assert r.detail == ""
    assert r.contact_pos_m < 1e-9 and r.contact_rot_rad < 1e-9


def test_robot_limits(system: CoupledSystem) -> None:
    x = system.rest_state()
    x[2] = math.pi + 0.1  # elbow_joint is limited to +-pi
    r = system.validity.is_valid(x)
    assert not r.valid and not bool(r)
    assert r.reason == "robot_limits"
    assert "elbow_joint" in r.detail
    assert math.isnan(r.contact_pos_m) and math.isnan(r.contact_rot_rad)
    assert system.is_valid(x).reason == "robot_limits"  # the boundary does not reject limits


@pytest.mark.parametrize(("joint", "value"), [(6, -1.2), (9, -0.1), (9, 2.7), (8, 1.6)])
def test_human_rom(system: CoupledSystem, joint: int, value: float) -> None:
    x = system.rest_state()
    x[joint] = value
    r = system.validity.is_valid(x)
    assert r.reason == "human_rom"
    assert system.model.x_lower[joint] > value or value > system.model.x_upper[joint]
    assert r.detail.startswith("human_")


def test_contact_residual(system: CoupledSystem) -> None:
    x = system.rest_state()
    x[:6] += 0.05
    r = system.is_valid(x)
    assert r.reason == "contact_residual"
    assert r.contact_pos_m > system.scene.tolerances.contact_pos_m
    err = system.constraint.error(x)
    assert r.contact_pos_m == err.pos_m and r.contact_rot_rad == err.rot_rad


@pytest.fixture(scope="module")
def in_the_bed(supine: CoupledSystem) -> np.ndarray:
    """Shoulder extended 60 deg puts the supine arm into the bed; the robot holds it there."""
    x = supine.rest_state()
    x[6:] = np.radians([-60.0, 20.0, 0.0, 60.0])
    proj = supine.projector("analytic").project(x)
    assert proj.success
    np.testing.assert_array_equal(proj.x[6:], x[6:])
    return proj.x


def test_collision_supine(supine: CoupledSystem, in_the_bed: np.ndarray) -> None:
    x = in_the_bed
    m = supine.model
    d = m.distances(x)
    human_bed = [
        k
        for k, p in enumerate(m.pairs)
        if "bed" in (p.first, p.second) and any(n.startswith("human_") for n in (p.first, p.second))
    ]
    assert d[human_bed].min() < 0.0
    r = supine.is_valid(x)
    assert r.reason == "collision"
    assert r.contact_pos_m < 1e-9
    pair = m.first_collision(x)
    assert pair is not None
    assert r.detail == str(pair)
    assert d[m.pairs.index(pair)] <= 0.0


def test_reasons_are_the_checks_in_order(supine: CoupledSystem, in_the_bed: np.ndarray) -> None:
    """A state failing several tests reports the first: fixing one at a time walks `REASONS`."""
    x = in_the_bed.copy()  # colliding
    x[2] = math.pi + 0.1  # beyond the robot's limits, hence off the manifold too
    x[9] = -0.1  # beyond the arm's range of motion
    states = [supine.rest_state(), x.copy()]
    x[2] = in_the_bed[2]
    states.append(x.copy())
    x[9] = in_the_bed[9]
    x[0] += 0.05
    states += [x, in_the_bed]
    assert [supine.validity.is_valid(s).reason for s in states] == list(REASONS)


@pytest.mark.parametrize(
    "bad",
    [
        np.full(10, np.nan),
        np.zeros(9),
        np.zeros(11),
        np.zeros((10, 1)),
        [0.0] * 9 + [float("inf")],
        "not a state",
    ],
)
def test_is_valid_rejects_malformed(supine: CoupledSystem, bad: object) -> None:
    with pytest.raises(StateError):
        supine.is_valid(bad)


def test_is_valid_rejects_single_nan(supine: CoupledSystem) -> None:
    x = supine.rest_state()
    x[7] = np.nan
    with pytest.raises(StateError, match="NaN"):
        supine.is_valid(x)
