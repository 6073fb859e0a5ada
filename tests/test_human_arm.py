"""The generated 4-DOF arm URDF: clinical joint signs and known geometry, with raw Pinocchio."""

from __future__ import annotations

import dataclasses
import math
from importlib import resources

import numpy as np
import pinocchio as pin
import pytest

from toolkit import human_arm_urdf, load_scene
from toolkit.human_arm import HUMAN_JOINT_NAMES

UPPER_ARM_M = 0.22
WRIST_M = 0.427  # 0.220 + 0.207
ANGLE = 0.3  # a test rotation [rad]


class Arm:
    """Pinocchio model of one generated arm; points expressed in the torso frame."""

    def __init__(self, urdf: str, forearm_length_m: float) -> None:
        self.model = pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        self.forearm_length_m = forearm_length_m
        self.idx = [self.model.joints[self.model.getJointId(n)].idx_q for n in HUMAN_JOINT_NAMES]

    def frames_in_torso(self, q_H: list[float]) -> dict[str, pin.SE3]:
        q = np.zeros(self.model.nq)
        q[self.idx] = q_H
        pin.framesForwardKinematics(self.model, self.data, q)
        torso = self.data.oMf[self.model.getFrameId("human_torso")]
        return {
            name: torso.actInv(self.data.oMf[self.model.getFrameId(name)])
            for name in ("human_upper_arm", "human_forearm", "grasp_human")
        }

    def points(self, q_H: list[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Shoulder, elbow and wrist centres in the torso frame [m]."""
        f = self.frames_in_torso(q_H)
        wrist = f["human_forearm"].act(np.array([0.0, 0.0, -self.forearm_length_m]))
        return f["human_upper_arm"].translation, f["human_forearm"].translation, wrist


@pytest.fixture(scope="module", params=["right", "left"])
def arm(request: pytest.FixtureRequest) -> tuple[str, Arm]:
    scene = load_scene("supine")
    human = dataclasses.replace(scene.human, side=request.param)
    return request.param, Arm(human_arm_urdf(human, scene.grasp), human.forearm_length_m)


def test_shipped_urdf_is_generated_from_default_person() -> None:
    scene = load_scene("supine")
    shipped = resources.files("urdf") / "human_arm.urdf"
    assert shipped.read_text(encoding="utf-8") == human_arm_urdf(scene.human, scene.grasp)


def test_structure(arm: tuple[str, Arm]) -> None:
    _, a = arm
    assert a.model.nq == 4
    assert set(a.model.names[1:]) == set(HUMAN_JOINT_NAMES)
    scene = load_scene("supine")
    assert a.model.lowerPositionLimit[a.idx] == pytest.approx(scene.human.rom_lower_rad)
    assert a.model.upperPositionLimit[a.idx] == pytest.approx(scene.human.rom_upper_rad)


def test_torso_frame_is_the_shoulder_placement() -> None:
    scene = load_scene("supine")
    a = Arm(human_arm_urdf(scene.human, scene.grasp), scene.human.forearm_length_m)
    pin.framesForwardKinematics(a.model, a.data, np.zeros(4))
    torso = a.data.oMf[a.model.getFrameId("human_torso")]
    np.testing.assert_allclose(torso.homogeneous, scene.human.shoulder.matrix(), atol=1e-12)
    # supine: torso x (anterior) is world +z (face up), torso z (superior) is world +x (head)
    np.testing.assert_allclose(torso.rotation[:, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(torso.rotation[:, 2], [1, 0, 0], atol=1e-12)


def test_zero_pose_hangs_along_body(arm: tuple[str, Arm]) -> None:
    _, a = arm
    shoulder, elbow, wrist = a.points([0, 0, 0, 0])
    np.testing.assert_allclose(shoulder, [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(elbow, [0, 0, -UPPER_ARM_M], atol=1e-12)
    np.testing.assert_allclose(wrist, [0, 0, -WRIST_M], atol=1e-12)


def test_flexion_moves_elbow_anteriorly(arm: tuple[str, Arm]) -> None:
    _, a = arm
    _, elbow, _ = a.points([ANGLE, 0, 0, 0])
    expected = UPPER_ARM_M * np.array([math.sin(ANGLE), 0.0, -math.cos(ANGLE)])
    np.testing.assert_allclose(elbow, expected, atol=1e-12)


def test_abduction_moves_elbow_laterally(arm: tuple[str, Arm]) -> None:
    side, a = arm
    lateral = 1.0 if side == "left" else -1.0  # torso y points to the person's left
    _, elbow, _ = a.points([0, ANGLE, 0, 0])
    expected = UPPER_ARM_M * np.array([0.0, lateral * math.sin(ANGLE), -math.cos(ANGLE)])
    np.testing.assert_allclose(elbow, expected, atol=1e-12)


def test_external_rotation_turns_flexed_forearm_outwards(arm: tuple[str, Arm]) -> None:
    side, a = arm
    lateral = 1.0 if side == "left" else -1.0
    fore = a.forearm_length_m
    _, elbow0, wrist0 = a.points([0, 0, 0, math.pi / 2])
    np.testing.assert_allclose(wrist0 - elbow0, [fore, 0, 0], atol=1e-12)  # forearm forward
    _, elbow, wrist = a.points([0, 0, ANGLE, math.pi / 2])
    np.testing.assert_allclose(elbow, elbow0, atol=1e-12)  # rotation about the upper-arm axis
    expected = fore * np.array([math.cos(ANGLE), lateral * math.sin(ANGLE), 0.0])
    np.testing.assert_allclose(wrist - elbow, expected, atol=1e-12)


def test_elbow_flexion_moves_wrist_anteriorly(arm: tuple[str, Arm]) -> None:
    _, a = arm
    fore = a.forearm_length_m
    _, elbow, wrist = a.points([0, 0, 0, ANGLE])
    np.testing.assert_allclose(elbow, [0, 0, -UPPER_ARM_M], atol=1e-12)
    expected = fore * np.array([math.sin(ANGLE), 0.0, -math.cos(ANGLE)])
    np.testing.assert_allclose(wrist - elbow, expected, atol=1e-12)


@pytest.mark.parametrize("q_H", [[0, 0, 0, 0], [0.4, 0.3, -0.5, 1.2], [1.5, -0.2, 0.8, 2.0]])
def test_grasp_frame_on_forearm_axis(arm: tuple[str, Arm], q_H: list[float]) -> None:
    _, a = arm
    distance = load_scene("supine").grasp.distance_from_elbow_m
    _, elbow, wrist = a.points(q_H)
    grasp = a.frames_in_torso(q_H)["grasp_human"]
    axis = (wrist - elbow) / np.linalg.norm(wrist - elbow)
    np.testing.assert_allclose(grasp.translation, elbow + distance * axis, atol=1e-12)
    np.testing.assert_allclose(grasp.rotation[:, 0], axis, atol=1e-12)
    np.testing.assert_allclose(grasp.rotation.T @ grasp.rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(grasp.rotation) == pytest.approx(1.0, abs=1e-12)


def test_grasp_roll_turns_approach_about_forearm() -> None:
    scene = load_scene("supine")
    z_axes = {}
    for roll in (0.0, math.pi / 2, math.pi):
        grasp = dataclasses.replace(scene.grasp, roll_about_forearm_rad=roll)
        a = Arm(human_arm_urdf(scene.human, grasp), scene.human.forearm_length_m)
        f = a.frames_in_torso([0, 0, 0, 0])["grasp_human"]  # anatomical pose: forearm along -z
        np.testing.assert_allclose(f.rotation[:, 0], [0, 0, -1], atol=1e-12)
        z_axes[roll] = f.rotation[:, 2]
    # roll 0 approaches from the anterior side: the approach axis z points posteriorly (-x)
    np.testing.assert_allclose(z_axes[0.0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(z_axes[math.pi], [1, 0, 0], atol=1e-12)
    assert abs(z_axes[0.0] @ z_axes[math.pi / 2]) < 1e-12
