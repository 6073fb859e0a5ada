"""Truncated, garbled or wrong files (scenes, robot URDF/SRDF, datasets, checkpoints): one clear
error that names the file and says what it is, never a traceback or a parser's message."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest

from eval.cli import EXIT_USAGE, main
from learn import Dataset, load_checkpoint
from toolkit import CheckpointError, CoupledSystem, DatasetError, SceneError, load_scene
from toolkit.model import robot_resources
from toolkit.scene import builtin_scene_path


def _one_line_naming(exc: BaseException, path: Path) -> str:
    text = str(exc)
    assert str(path) in text and "\n" not in text, text
    return text


def _garbled(data: bytes, seed: int, flips: int = 8) -> bytes:
    """``data`` with ``flips`` random bytes replaced, away from the first 64 (the magic)."""
    rng = random.Random(seed)
    out = bytearray(data)
    for _ in range(flips):
        out[rng.randrange(64, len(out))] = rng.randrange(256)
    return bytes(out)


# -- datasets --------------------------------------------------------------------------------
NOT_DATASETS = [
    pytest.param(b'{"x": [[0, 1]], "valid": [true]}', "JSON text", id="json"),
    pytest.param(b"x,valid\n0.1,1\n", "text", id="csv"),
    pytest.param(b"", "an empty file", id="empty"),
    pytest.param(bytes(range(256)) * 4, "binary data", id="binary"),
]


@pytest.mark.parametrize(("content", "kind"), NOT_DATASETS)
def test_a_file_that_is_not_a_dataset_says_what_it_is(tmp_path, content, kind):
    path = tmp_path / "data.npz"
    path.write_bytes(content)
    with pytest.raises(DatasetError) as e:
        Dataset.load(path)
    text = _one_line_naming(e.value, path)
    assert f"it is {kind};" in text and "m4c dataset" in text
    assert "pickle" not in text


def test_a_single_npy_array_is_not_a_dataset(tmp_path):
    path = tmp_path / "x.npy"
    np.save(path, np.zeros((3, 10)))
    with pytest.raises(DatasetError) as e:
        Dataset.load(path)
    assert "single NumPy array" in _one_line_naming(e.value, path)


def test_truncated_and_garbled_datasets_are_refused(tmp_path, small_data):
    path = small_data.save(tmp_path / "d.npz")
    data = path.read_bytes()
    cases = [data[:n] for n in range(0, len(data), max(1, len(data) // 40))]
    cases += [_garbled(data, seed) for seed in range(20)]
    for content in cases:
        path.write_bytes(content)
        with pytest.raises(DatasetError) as e:
            Dataset.load(path)
        _one_line_naming(e.value, path)
    path.write_bytes(data)  # and the intact file loads, the same states and labels
    assert Dataset.load(path).digest() == small_data.digest()


def test_m4c_train_names_the_file_that_is_not_a_dataset(capsys, tmp_path):
    bad = tmp_path / "result.json"
    bad.write_text(json.dumps({"success": True}))
    code = main(["train", "--data", str(bad), "-o", str(tmp_path / "c.pt")])
    _, err = capsys.readouterr()
    assert code == EXIT_USAGE and len(err.strip().splitlines()) == 1
    assert str(bad) in err and "JSON text" in err
    assert not (tmp_path / "c.pt").exists()


# -- checkpoints -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("content", "kind"),
    [
        pytest.param(
            bytes(random.Random(0).randrange(256) for _ in range(4000)), "binary data", id="random"
        ),
        pytest.param(b'{"format": "m4c-checker-1"}', "JSON text", id="json"),
        pytest.param(b"", "an empty file", id="empty"),
    ],
)
def test_a_file_that_is_not_a_checkpoint_says_what_it_is(tmp_path, content, kind):
    path = tmp_path / "c.pt"
    path.write_bytes(content)
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    text = _one_line_naming(e.value, path)
    assert f"it is {kind};" in text and text.endswith("written by m4c train")


def test_a_dataset_is_not_a_checkpoint(tmp_path, small_data):
    path = tmp_path / "c.pt"
    path.write_bytes(small_data.save(tmp_path / "d.npz").read_bytes())  # a zip of .npy arrays
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    assert "x.npy" in _one_line_naming(e.value, path)


def test_truncated_and_garbled_checkpoints_are_refused(tmp_path, small_checkpoint):
    data = small_checkpoint.read_bytes()
    path = tmp_path / "c.pt"
    cases = [data[:n] for n in range(1, len(data), max(1, len(data) // 40))]
    cases += [_garbled(data, seed) for seed in range(20)]  # mostly inside the weights
    for content in cases:
        path.write_bytes(content)
        with pytest.raises(CheckpointError) as e:
            load_checkpoint(path)
        text = _one_line_naming(e.value, path)
        assert "PyTorch" not in text and "weights_only" not in text  # our words, not torch's
    path.write_bytes(data)
    assert load_checkpoint(path).thresholds == load_checkpoint(small_checkpoint).thresholds


# -- scene files -----------------------------------------------------------------------------
def test_truncated_and_garbled_scene_files_name_the_file(tmp_path):
    data = builtin_scene_path("supine").read_bytes()
    path = tmp_path / "s.toml"
    cases = [data[:n] for n in range(0, len(data), 23)] + [
        _garbled(data, seed, flips=3) for seed in range(40)
    ]
    for content in cases:
        path.write_bytes(content)
        try:
            load_scene(path)  # a cut after the last required key, or a flipped comment
        except SceneError as e:
            _one_line_naming(e, path)


@pytest.mark.parametrize(
    ("content", "kind"),
    [
        pytest.param(bytes(range(256)), "binary data", id="binary"),
        pytest.param(b"", "an empty file", id="empty"),
    ],
)
def test_a_file_that_is_not_a_scene_says_what_it_is(tmp_path, content, kind):
    path = tmp_path / "s.toml"
    path.write_bytes(content)
    with pytest.raises(SceneError) as e:
        load_scene(path)
    assert f"not a scene file: it is {kind}" in _one_line_naming(e.value, path)


# -- the robot's URDF and SRDF, as a scene names them ----------------------------------------
def _scene_with_robot_files(
    tmp_path: Path, monkeypatch, name: str, urdf: bytes, srdf: bytes
) -> tuple[Path, Path, Path]:
    """A scene file whose robot URDF and SRDF are files of an installed distribution ``name``
    (a real one, found by importlib.metadata on sys.path), with the given contents."""
    site = tmp_path / "site"
    share = site / "share" / name / "robots"
    share.mkdir(parents=True)
    (share / "ur5.urdf").write_bytes(urdf)
    (share / "ur5.srdf").write_bytes(srdf)
    info = site / f"{name}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    (info / "RECORD").write_text(
        f"share/{name}/robots/ur5.urdf,,\nshare/{name}/robots/ur5.srdf,,\n"
    )
    monkeypatch.syspath_prepend(str(site))
    text = builtin_scene_path("supine").read_text()
    original = load_scene("supine").robot
    text = text.replace(original.urdf, f"{name}:robots/ur5.urdf")
    text = text.replace(original.srdf, f"{name}:robots/ur5.srdf")
    scene = tmp_path / "custom.toml"
    scene.write_text(text)
    return scene, share / "ur5.urdf", share / "ur5.srdf"


def test_a_truncated_robot_urdf_names_the_file(capsys, tmp_path, monkeypatch):
    robot = load_scene("supine").robot
    res = robot_resources(robot.urdf, robot.srdf)
    urdf = res.urdf_path.read_bytes()
    scene, urdf_path, _ = _scene_with_robot_files(
        tmp_path, monkeypatch, "m4cbadurdf", urdf[: len(urdf) // 2], res.srdf_path.read_bytes()
    )
    with pytest.raises(SceneError) as e:
        CoupledSystem(load_scene(scene))
    assert "URDF" in _one_line_naming(e.value, urdf_path)
    code = main(["plan", "--scene", str(scene)])
    _, err = capsys.readouterr()
    assert code == EXIT_USAGE and len(err.strip().splitlines()) == 1 and str(urdf_path) in err


def test_a_garbled_robot_srdf_names_the_file(tmp_path, monkeypatch):
    robot = load_scene("supine").robot
    res = robot_resources(robot.urdf, robot.srdf)
    scene, _, srdf_path = _scene_with_robot_files(
        tmp_path, monkeypatch, "m4cbadsrdf", res.urdf_path.read_bytes(), b"<robot><disable"
    )
    with pytest.raises(SceneError) as e:
        CoupledSystem(load_scene(scene))
    assert "SRDF" in _one_line_naming(e.value, srdf_path)
