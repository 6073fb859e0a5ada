"""Scene loading and key-named validation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from toolkit import BUILTIN_SCENES, SceneError, UnknownNameError, load_scene, parse_scene
from toolkit.scene import HUMAN_JOINTS, builtin_scene_path

SUPINE_ROM_DEG = {
    "shoulder_flexion": (-60.0, 180.0),
    "shoulder_abduction": (-30.0, 180.0),
    "shoulder_external_rotation": (-70.0, 90.0),
    "elbow_flexion": (0.0, 150.0),
}


@pytest.fixture(scope="module")
def supine_text() -> str:
    return builtin_scene_path("supine").read_text(encoding="utf-8")


def _edit(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, f"{old!r} is not unique in the scene text"
    return text.replace(old, new)


def _scene_error(text: str) -> SceneError:
    with pytest.raises(SceneError) as info:
        parse_scene(text)
    return info.value


@pytest.mark.parametrize("name", BUILTIN_SCENES)
def test_builtin_scenes_load(name: str) -> None:
    scene = load_scene(name)
    assert scene.name == name
    h = scene.human
    assert len(h.rom_lower_rad) == len(h.rom_upper_rad) == len(h.rest_rad) == 4
    assert h.reduced_range_group == ""
    for i, j in enumerate(HUMAN_JOINTS):
        lo, hi = SUPINE_ROM_DEG[j]  # both built-ins use the same AAOS normal range
        assert h.rom_lower_rad[i] == pytest.approx(math.radians(lo), abs=1e-15)
        assert h.rom_upper_rad[i] == pytest.approx(math.radians(hi), abs=1e-15)
        assert h.rom_lower_rad[i] <= h.rest_rad[i] <= h.rom_upper_rad[i]
    assert len({o.name for o in scene.obstacles}) == len(scene.obstacles)


def test_supine_values(supine_text: str) -> None:
    scene = parse_scene(supine_text, source="supine.toml")
    assert scene.source == "supine.toml"
    assert scene.human.side == "right"
    assert scene.human.rest_rad == pytest.approx(tuple(math.radians(v) for v in (0, 20, 0, 60)))
    assert scene.robot.base.xyz_m == (-0.25, 0.75, 0.50)
    assert scene.obstacle("bed").kind == "furniture"
    assert scene.obstacle("pedestal").kind == "mount"
    with pytest.raises(SceneError) as info:
        scene.obstacle("sofa")
    assert info.value.key == "obstacles"


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("forearm_length_m = 0.207\n", "", "human.forearm_length_m"),  # missing
        ('name = "supine"\n', "", "name"),  # missing at the root
        ("contact_pos_m = 1e-3\n", "", "tolerances.contact_pos_m"),
        ('name = "supine"\n', 'name = "supine"\ncolour = "blue"\n', "colour"),  # unknown
        (
            "gripper_radius_m = 0.035\n",
            "gripper_radius_m = 0.035\nmass_kg = 3.0\n",
            "robot.mass_kg",
        ),
        ("forearm_length_m = 0.207", "forearm_length_m = -0.207", "human.forearm_length_m"),
        (
            "elbow_flexion = [0.0, 150.0]",
            "elbow_flexion = [150.0, 150.0]",
            "human.rom_deg.elbow_flexion",
        ),
        (
            "elbow_flexion = [0.0, 150.0]",
            "elbow_flexion = [150.0, 0.0]",
            "human.rom_deg.elbow_flexion",
        ),
        (
            "rest_deg = [0.0, 20.0, 0.0, 60.0]",
            "rest_deg = [0.0, 20.0, 0.0, 160.0]",
            "human.rest_deg",
        ),
        ('name = "head"', 'name = "bed"', "obstacles"),  # duplicate obstacle names
        ('"furniture"\nshape = "box"', '"furniture"\nshape = "cone"', "obstacles[0].shape"),
        ('kind = "furniture"', 'kind = "sofa"', "obstacles[0].kind"),
        ("gripper_length_m = 0.15", 'gripper_length_m = "long"', "robot.gripper_length_m"),
        (
            "base_xyz_m = [-0.25, 0.75, 0.50]",
            'base_xyz_m = [-0.25, "far", 0.50]',
            "robot.base_xyz_m",
        ),
        ("base_xyz_m = [-0.25, 0.75, 0.50]", "base_xyz_m = [-0.25, 0.75]", "robot.base_xyz_m"),
        ("contact_pos_m = 1e-3", "contact_pos_m = true", "tolerances.contact_pos_m"),
    ],
)
def test_parse_errors_name_the_key(supine_text: str, old: str, new: str, key: str) -> None:
    err = _scene_error(_edit(supine_text, old, new))
    assert err.key == key
    assert str(err).startswith(f"{key}: ")


@pytest.mark.parametrize(
    ("old", "new", "key", "expected"),
    [
        ("base_xyz_m =", "base_xyz_mm =", "robot.base_xyz_mm", "base_xyz_m"),
        ("rest_deg =", "rest_rad =", "human.rest_rad", "rest_deg"),
        (
            "gripper_length_m =",
            "gripper_length_cm =",
            "robot.gripper_length_cm",
            "gripper_length_m",
        ),
    ],
)
def test_wrong_unit_suffix_hints_expected_key(
    supine_text: str, old: str, new: str, key: str, expected: str
) -> None:
    err = _scene_error(_edit(supine_text, old, new))
    assert err.key == key
    assert "wrong unit" in str(err)
    assert repr(expected) in str(err)


def test_wrong_unit_suffix_alongside_right_key(supine_text: str) -> None:
    text = _edit(supine_text, "rest_deg =", "rest_rad = [0.0, 0.0, 0.0, 1.0]\nrest_deg =")
    err = _scene_error(text)
    assert err.key == "human.rest_rad"
    assert "'rest_deg'" in str(err)


def test_invalid_toml(supine_text: str) -> None:
    err = _scene_error(supine_text + "\n[human\n")
    assert err.key == ""
    assert "not valid TOML" in str(err)


REDUCED = """
[human.reduced_range]
group = "frozen_shoulder"

[human.reduced_range.take_off_each_end_deg]
shoulder_abduction = 20.0
shoulder_external_rotation = 10.0

[grasp]"""


def test_reduced_range_applied(supine_text: str) -> None:
    full = parse_scene(supine_text).human
    scene = parse_scene(_edit(supine_text, "\n[grasp]", REDUCED))
    h = scene.human
    assert h.reduced_range_group == "frozen_shoulder"
    taken = {"shoulder_abduction": 20.0, "shoulder_external_rotation": 10.0}
    for i, j in enumerate(HUMAN_JOINTS):
        d = math.radians(taken.get(j, 0.0))
        assert h.rom_lower_rad[i] == pytest.approx(full.rom_lower_rad[i] + d, abs=1e-12)
        assert h.rom_upper_rad[i] == pytest.approx(full.rom_upper_rad[i] - d, abs=1e-12)


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        # elbow_flexion [0, 150]: 75 deg off each end leaves nothing
        (
            "shoulder_external_rotation = 10.0",
            "elbow_flexion = 75.0",
            "human.reduced_range.take_off_each_end_deg.elbow_flexion",
        ),
        (
            "shoulder_external_rotation = 10.0",
            "elbow_flexion = -5.0",
            "human.reduced_range.take_off_each_end_deg.elbow_flexion",
        ),
        (
            "shoulder_external_rotation = 10.0",
            "wrist_flexion = 5.0",
            "human.reduced_range.take_off_each_end_deg.wrist_flexion",
        ),
        # abduction [-30, 180] minus 60 each end is [30, 120]: the rest (20) falls outside
        ("shoulder_abduction = 20.0", "shoulder_abduction = 60.0", "human.rest_deg"),
        ('group = "frozen_shoulder"\n', "", "human.reduced_range.group"),
    ],
)
def test_reduced_range_errors(supine_text: str, old: str, new: str, key: str) -> None:
    text = _edit(_edit(supine_text, "\n[grasp]", REDUCED), old, new)
    assert _scene_error(text).key == key


def test_unknown_scene_name() -> None:
    with pytest.raises(UnknownNameError) as info:
        load_scene("nope")
    assert info.value.kind == "scene"
    assert info.value.name == "nope"
    assert set(info.value.known) == set(BUILTIN_SCENES)


def test_missing_scene_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert info.value.source == str(path)


def test_load_scene_from_path(tmp_path: Path, supine_text: str) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(_edit(supine_text, 'name = "supine"', 'name = "mine"'), encoding="utf-8")
    scene = load_scene(path)
    assert scene.name == "mine"
    assert scene.source == str(path)
    assert scene.human == load_scene("supine").human
