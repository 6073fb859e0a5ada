"""``m4c export-urdf --mesh-dir``: a URDF whose meshes travel with it, loaded elsewhere by plain
Pinocchio and by MuJoCo."""

from __future__ import annotations

import filecmp
import re
import shutil
from pathlib import Path

import mujoco
import pinocchio as pin
import pytest

from eval.cli import main
from toolkit import JOINT_NAMES

FILENAME = re.compile(r'filename="([^"]*)"')


@pytest.fixture(scope="module")
def moved(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The seated system exported with ``--mesh-dir`` and then moved to another directory (so
    no path of the machine that wrote it can work), and the same scene exported plainly."""
    root = tmp_path_factory.mktemp("export")
    (root / "a").mkdir()
    assert (
        main(
            [
                "export-urdf",
                "--scene",
                "seated",
                "-o",
                str(root / "a" / "system.urdf"),
                "--mesh-dir",
                str(root / "a" / "meshes"),
            ]
        )
        == 0
    )
    shutil.move(root / "a", root / "b")
    plain = root / "plain.urdf"
    assert main(["export-urdf", "--scene", "seated", "-o", str(plain)]) == 0
    return root / "b" / "system.urdf", plain


def test_mesh_paths_are_relative_copies(moved: tuple[Path, Path]) -> None:
    urdf, plain = moved
    names = FILENAME.findall(urdf.read_text(encoding="utf-8"))
    originals = FILENAME.findall(plain.read_text(encoding="utf-8"))
    assert len(names) == len(originals) == 14  # visual and collision mesh of 7 UR5 links
    for name, original in zip(names, originals, strict=True):
        assert not Path(name).is_absolute() and name.startswith("meshes/")
        assert filecmp.cmp(urdf.parent / name, original, shallow=False)
    # apart from the mesh filenames, the two files are the same text
    assert FILENAME.sub("", urdf.read_text()) == FILENAME.sub("", plain.read_text())


def test_pinocchio_loads_the_moved_urdf_from_another_directory(
    moved: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    urdf, plain = moved
    monkeypatch.chdir(tmp_path)
    model, collision, visual = pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(urdf.parent)])
    ref_model, ref_collision, ref_visual = pin.buildModelsFromUrdf(str(plain))
    assert [model.names[i] for i in range(model.njoints)] == list(ref_model.names)
    assert set(JOINT_NAMES) <= set(model.names)
    for got, ref in ((collision, ref_collision), (visual, ref_visual)):
        assert got.ngeoms == ref.ngeoms
        for a, b in zip(got.geometryObjects, ref.geometryObjects, strict=True):
            assert a.name == b.name
            if hasattr(b.geometry, "num_vertices"):  # the same mesh, from the copy
                assert a.meshPath.startswith(str(urdf.parent))
                assert a.geometry.num_vertices == b.geometry.num_vertices > 0


def test_mujoco_loads_the_moved_urdf_from_another_directory(
    moved: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    urdf, _ = moved
    monkeypatch.chdir(tmp_path)
    model = mujoco.MjModel.from_xml_path(str(urdf))
    joints = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
    assert joints == list(JOINT_NAMES)
    # MuJoCo drops a URDF's visuals: the seven collision meshes remain, with their vertices
    assert model.nmesh == 7 and min(model.mesh_vertnum) > 0


@pytest.mark.parametrize("where", ["file", "missing parent"])
def test_bad_mesh_dir_is_a_one_line_error(tmp_path: Path, capsys, where: str) -> None:
    mesh_dir = tmp_path / "taken" if where == "file" else tmp_path / "no" / "meshes"
    if where == "file":
        mesh_dir.write_text("")
    out = tmp_path / "system.urdf"
    code = main(["export-urdf", "-o", str(out), "--mesh-dir", str(mesh_dir)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith(f"m4c: error: --mesh-dir {mesh_dir}: ") and "\n" not in err
    assert not out.exists()
