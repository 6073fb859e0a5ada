"""The ``m4c`` command line: JSON output, exit codes, and the dataset -> train -> evaluate chain."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from eval.cli import EXIT_USAGE, main


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_plan_json_is_one_object_with_a_certified_path(capsys, tmp_path, pinocchio_check):
    urdf = tmp_path / "supine.urdf"
    assert _run(capsys, ["export-urdf", "--scene", "supine", "-o", str(urdf)])[0] == 0
    code, out, _ = _run(capsys, ["plan", "--scene", "supine", "--seed", "0", "--json"])
    assert code == 0
    result = json.loads(out)  # exactly one JSON document on stdout
    assert result["success"] is True and result["scene"] == "supine"
    path = np.array(result["path"])
    assert path.shape[1] == 10 and len(path) >= 2
    assert np.abs(np.diff(path, axis=0)).max() <= 0.05 + 1e-12
    # the grasp frames agree at every waypoint, by plain Pinocchio on the exported URDF
    pos_m, rot_rad, excess_rad = pinocchio_check(urdf, result["joint_names"], path)
    assert pos_m < 1e-6 and rot_rad < 1e-6 and excess_rad <= 1e-9


@pytest.mark.parametrize(
    "argv",
    [
        ["plan", "--scene", "supine", "--start", "0,1,2"],  # wrong length
        ["plan", "--scene", "supine", "--start", "0,0,0,0,0,0,0,0,0,nan"],
        ["plan", "--scene", "nowhere.toml"],
        ["plan", "--scene", "supine", "--projector", "magic"],
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv):
    code, out, err = _run(capsys, argv)
    assert code == EXIT_USAGE
    assert out == "" and len(err.strip().splitlines()) == 1 and err.startswith("m4c: error:")


def test_dataset_train_evaluate_chain(capsys, tmp_path):
    data = tmp_path / "d.npz"
    held_out = tmp_path / "h.npz"
    for path, seed in ((data, "1"), (held_out, "2")):
        code, out, _ = _run(
            capsys,
            f"dataset --scene seated --positives 10 --negatives 50 --seed {seed} --workers 1 "
            f"-o {path} --json".split(),
        )
        assert code == 0 and json.loads(out)["valid"] == 10
    ckpt = tmp_path / "c.pt"
    code, out, _ = _run(
        capsys,
        f"train --data {data} -o {ckpt} --epochs 5 --features distance --hidden 32,32 "
        "--json".split(),
    )
    assert code == 0
    trained = json.loads(out)
    assert {"auroc", "accuracy", "precision", "recall", "fpr", "per_source"} <= set(trained)
    assert {"threshold_f1", "threshold_recall"} <= set(trained)
    code, out, _ = _run(
        capsys, ["evaluate", "--checkpoint", str(ckpt), "--data", str(held_out), "--json"]
    )
    assert code == 0
    report = json.loads(out)
    assert report["metrics"]["samples"] == 60
    assert report["dataset_sha256"] != report["trained_on_sha256"]
    assert set(report["metrics"]["f1"]["per_source"]) == {
        "projected",
        "failed_projection",
        "hard_negative",
        "uniform",
    }
    # a checker with the seated scene's geometry refuses supine data, and a corrupt file fails
    other = tmp_path / "s.npz"
    code, _, _ = _run(
        capsys,
        f"dataset --scene supine --positives 4 --negatives 20 --workers 1 -o {other}".split(),
    )
    assert code == 0
    code, _, err = _run(capsys, ["evaluate", "--checkpoint", str(ckpt), "--data", str(other)])
    assert code == EXIT_USAGE and "scene" in err
    (tmp_path / "bad.pt").write_bytes(b"\x00")
    code, _, err = _run(
        capsys, ["evaluate", "--checkpoint", str(tmp_path / "bad.pt"), "--data", str(data)]
    )
    assert code == EXIT_USAGE and "checkpoint" in err


def test_export_urdf_loads_in_pinocchio(capsys, tmp_path, seated):
    path = tmp_path / "seated.urdf"
    code, _, _ = _run(capsys, ["export-urdf", "--scene", "seated", "-o", str(path)])
    assert code == 0
    model = pin.buildModelFromUrdf(str(path))
    assert model.nq == seated.model.model.nq
    frames = {f.name for f in model.frames}
    assert {"grasp_robot", "grasp_human"} <= frames
