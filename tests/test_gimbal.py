"""The range-of-motion margin near the shoulder's gimbal (`toolkit.gimbal`), checked as an
orientation: states the execution's planning systems accept, turned by twice the range-of-motion
tolerance in any direction, stay inside the range (read by `ShoulderAngles` from every one of its
starts); the coordinate margin alone does not keep them there."""

from __future__ import annotations

import dataclasses
import itertools

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from planners.execution.context import planning_system
from toolkit import CoupledSystem
from toolkit.batched_validity import batched_validity
from toolkit.physics.shoulder import ShoulderAngles

_DIRECTIONS = [
    np.array(d, float) / np.linalg.norm(d)
    for d in itertools.product((-1, 0, 1), repeat=3)
    if sum(map(abs, d)) in (1, 3)
]


@pytest.fixture(scope="module")
def planning(supine) -> CoupledSystem:
    system = planning_system(supine)
    assert system.scene.tolerances.gimbal_margin_rad > 0.0
    return system


def _near_gimbal(system: CoupledSystem, accepted: CoupledSystem, n: int, seed: int) -> np.ndarray:
    """States whose arm angles ``accepted``'s range test passes, near 90 degrees of abduction
    and near a flexion or rotation limit (robot: the rest pose's; only the arm matters here)."""
    m, rng = system.model, np.random.default_rng(seed)
    rest, out = system.rest_state(), []
    while len(out) < n:
        x = rest.copy()
        x[6:9] = rng.uniform(m.x_lower[6:9], m.x_upper[6:9])
        x[7] = np.pi / 2 + rng.normal(0.0, 0.08)
        j = rng.choice([6, 8])
        x[j] = (m.x_lower[j] if rng.random() < 0.5 else m.x_upper[j]) + rng.uniform(-0.9, 0.9)
        if accepted.validity.within_limits(x) is None:
            out.append(x)
    return np.array(out)


def _turned_out_rad(system: CoupledSystem, X: np.ndarray, turn_rad: float) -> np.ndarray:
    """For each state, how far past the scene's range (rad) its shoulder orientation turned by
    ``turn_rad`` about any of 14 axes can be."""
    m = system.model
    lo, hi = m.x_lower[6:9], m.x_upper[6:9]
    sh = ShoulderAngles(m.tree)
    worst = np.zeros(len(X))
    quat = np.empty(4)
    for i, x in enumerate(X):
        R = sh.rotation(x[6:9])
        for d in _DIRECTIONS:
            mujoco.mju_mat2Quat(quat, (R @ pin.exp3(turn_rad * d)).reshape(-1))
            sh.angles(quat, x[6:9], lo, hi)
            worst[i] = max(worst[i], sh.range_error_rad)
    return worst


def test_planned_states_keep_an_orientation_margin_near_the_gimbal(supine, planning) -> None:
    turn = 2.0 * supine.scene.execution.rom_tolerance_rad
    kept = _turned_out_rad(supine, _near_gimbal(supine, planning, 24, 0), turn)
    assert kept.max() < 1e-4, kept.max()
    # the coordinate margin alone (what plans kept before): some are turned out by more than
    # half the tolerance, where the monitor's shoulder guard holds
    tol = dataclasses.replace(planning.scene.tolerances, gimbal_margin_rad=0.0)
    coordinates = CoupledSystem(dataclasses.replace(planning.scene, tolerances=tol))
    lost = _turned_out_rad(supine, _near_gimbal(supine, coordinates, 24, 0), turn)
    assert lost.max() > 0.5 * supine.scene.execution.rom_tolerance_rad, lost.max()


def test_the_batched_test_applies_the_gimbal_margin_as_the_one_state_test(supine, planning) -> None:
    rng = np.random.default_rng(5)
    X = _near_gimbal(supine, supine, 120, 1) + np.concatenate(
        [np.zeros((120, 6)), rng.normal(0.0, 0.01, (120, 4))], axis=1
    )
    res = batched_validity(planning).check(X)
    one = [planning.validity.within_limits(x) for x in X]
    lacking = np.array([r is not None and "gimbal" in r.detail for r in one])
    assert lacking.sum() > 10 and (~lacking).sum() > 10  # both sides are tried
    assert all(res.reason[i] == "human_rom" for i in np.flatnonzero(lacking))
    full = [planning.validity.is_valid(x).reason for x in X]
    assert list(res.reason) == full
    # the scene's own test has no such margin
    assert not any(
        r is not None and "gimbal" in r.detail for r in map(supine.validity.within_limits, X)
    )


def test_a_planning_fallback_never_drops_the_scene_s_own_gimbal_margin(supine) -> None:
    """The fallback without the execution's range-of-motion margins keeps the scene's own
    ``gimbal_margin_rad`` (it used to set it to 0: looser than the scene's own test)."""
    tol = dataclasses.replace(supine.scene.tolerances, gimbal_margin_rad=0.003)
    own = CoupledSystem(dataclasses.replace(supine.scene, tolerances=tol))
    assert planning_system(own, rom=False).scene.tolerances.gimbal_margin_rad == 0.003
    assert planning_system(own).scene.tolerances.gimbal_margin_rad == max(
        0.003, own.scene.execution.planning_gimbal_margin_rad
    )
