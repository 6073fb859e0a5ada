"""The ``m4c`` command line: JSON output, exit codes, and the dataset -> train -> evaluate chain."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import learn
from eval.cli import EXIT_USAGE, build_parser, main

REPO = Path(__file__).resolve().parents[1]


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


def _help(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as e:
        main([*argv, "--help"])
    assert e.value.code == 0
    return " ".join(capsys.readouterr().out.split())


def test_help_shows_defaults_and_choices_in_plain_words(capsys):
    commands = [[], *([name] for name in build_parser()._subparsers._group_actions[0].choices)]
    for argv in commands:
        text = _help(capsys, argv)
        assert "`" not in text, argv  # no raw reStructuredText markup
    plan = _help(capsys, ["plan"])
    for shown in ("(default: crrtc)", "(default: analytic)", "(default: supine)", "{arm,state}"):
        assert shown in plan
    train = _help(capsys, ["train"])
    assert "--epochs EPOCHS default: 100" in train and "(default: 0.98)" in train
    assert "{" + ",".join(learn.FEATURES) + "}" in train
    assert "(default: 5000)" in _help(capsys, ["dataset"])


def test_help_and_export_import_nothing_heavy(tmp_path):
    """What made every command start in ~5 s: the parser imported torch (through learn)."""
    code = f"""
import sys
from eval.cli import main
for argv in (["--help"], ["plan", "--help"], ["export-urdf", "--help"]):
    try:
        main(argv)
    except SystemExit:
        pass
assert main(["export-urdf", "--scene", "supine", "-o", {str(tmp_path / "s.urdf")!r}]) == 0
heavy = ("torch", "sklearn", "matplotlib", "meshcat", "mujoco", "scipy")
print(sorted(m for m in heavy if m in sys.modules), file=sys.stderr)
"""
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert done.stderr.strip().splitlines()[-1] == "[]"


def test_the_threshold_names_are_the_checkers():
    import eval.cli

    assert eval.arguments.THRESHOLD_NAMES == learn.THRESHOLD_NAMES


def test_same_seed_same_plan_across_processes():
    """A query whose search samples (several tree nodes), planned by two fresh processes with
    different hash seeds: the paths are the same to the bit."""
    paths = []
    for hash_seed in ("0", "1"):
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "eval.cli",
                "plan",
                "--scene",
                "supine",
                "--seed",
                "9",
                "--json",
            ],
            cwd=REPO,
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONHASHSEED": hash_seed},
            check=True,
        )
        result = json.loads(done.stdout)
        assert result["success"] and sum(result["tree_sizes"]) > 2
        paths.append(np.array(result["path"]))
    assert np.array_equal(paths[0], paths[1])


def test_train_passes_pairs_and_lr_decay_and_refuses_pairs_it_cannot_use(
    capsys, tmp_path, small_data, monkeypatch
):
    import learn.fast_distances as fast_distances
    from learn import load_checkpoint

    monkeypatch.setattr(fast_distances, "TABLE_GRID", 4)
    data = small_data.save(tmp_path / "d.npz")
    ckpt = tmp_path / "f.pt"
    code, out, _ = _run(
        capsys,
        f"train --data {data} -o {ckpt} --epochs 2 --features fast --hidden 8 --pairs 3 "
        "--no-lr-decay --json".split(),
    )
    assert code == 0 and json.loads(out)["checkpoint"] == str(ckpt)
    loaded = load_checkpoint(ckpt)
    assert loaded.config.pairs == 3 and loaded.config.lr_decay is False
    distances = loaded.net.distances
    # the 3 most informative pairs (some may be tabulated pairs), and the 6 tables
    assert len(distances.tab_values) == 6
    assert 6 < len(distances.pair_index) <= 3 + 6
    code, _, err = _run(
        capsys, f"train --data {data} -o {tmp_path / 'j.pt'} --pairs 3 --features joints".split()
    )
    assert code == EXIT_USAGE and "pairs" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "j.pt").exists()
