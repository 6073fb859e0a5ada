"""The command line as a lab user meets it: negative angles, closed pipes, records of one's own
scene, what a record says of its run, typos in a scene, and where a bad query's fault lies."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eval.cli import main
from eval.command import EXIT_BROKEN_PIPE, EXIT_USAGE
from toolkit import load_scene

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def own_scene(tmp_path_factory) -> Path:
    """A lab's own scene: the supine one under another name, in a file of its own."""
    path = tmp_path_factory.mktemp("ward") / "ward7.toml"
    text = (REPO / "urdf" / "scenes" / "supine.toml").read_text()
    path.write_text(text.replace('name = "supine"', 'name = "ward7"', 1))
    return path


def _rest(scene: str = "supine") -> str:
    from toolkit import CoupledSystem

    return ",".join(repr(float(v)) for v in CoupledSystem(scene).rest_state())


def test_negative_angles_are_values_not_options(capsys, tmp_path):
    start = _rest()
    assert start.startswith("-")  # the UR5's rest pose has negative angles, as every real one
    out = tmp_path / "p.json"
    assert main(["plan", "--scene", "supine", "--start", start, "--seed", "1", "-o", str(out)]) == 0
    np.testing.assert_array_equal(
        json.loads(out.read_text())["path"][0], np.array(start.split(","), float)
    )
    # an option is still an option: a value that is not a number list is not taken for one
    assert main(["plan", "--scene", "supine", "--start", "--seed", "1"]) == EXIT_USAGE
    assert "--start" in capsys.readouterr().err


def test_a_closed_pipe_ends_quietly(tmp_path):
    """``m4c ... | head -1``: the reader goes after one line of 180 kB (more than a pipe holds)."""
    plan = tmp_path / "p.json"
    assert main(["plan", "--scene", "supine", "--seed", "1", "-o", str(plan)]) == 0
    cmd = [sys.executable, "-m", "eval.cli", "export-trajectory", str(plan), "--format", "csv"]
    proc = subprocess.Popen(
        [*cmd, "-o", "/proc/self/fd/1"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert proc.stdout.readline().startswith(b"t,q_shoulder_pan_joint")
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == EXIT_BROKEN_PIPE and err == "", err


def test_writing_to_a_pipe_or_a_link_replaces_neither(tmp_path, capsys):
    """``-o /dev/stdout`` (a link to a pipe or a terminal) used to be replaced by a regular file
    (the atomic rename); here a FIFO and a link stand in for it."""
    import os
    import threading

    plan = tmp_path / "p.json"
    assert main(["plan", "--scene", "supine", "--seed", "1", "-o", str(plan)]) == 0
    target, link = tmp_path / "target.csv", tmp_path / "link.csv"
    link.symlink_to(target)
    argv = ["export-trajectory", str(plan), "--format", "csv", "-o", str(link)]
    assert main(argv) == 0
    assert link.is_symlink() and target.read_text().startswith("t,q_")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    assert main([*argv[:-1], str(fifo)]) == 0
    reader.join(timeout=10)
    assert got and got[0] == target.read_bytes()
    assert fifo.is_fifo()
    capsys.readouterr()


def test_a_record_of_ones_own_scene_finds_it_and_refuses_it_changed(tmp_path, own_scene, capsys):
    plan = tmp_path / "p.json"
    assert main(["plan", "--scene", str(own_scene), "--seed", "1", "-o", str(plan)]) == 0
    doc = json.loads(plan.read_text())
    assert doc["scene"] == "ward7" and doc["scene_file"] == str(own_scene.resolve())
    assert main(["view", str(plan), "-o", str(tmp_path / "p.html")]) == 0
    argv = ["export-trajectory", str(plan), "--format", "csv", "-o", str(tmp_path / "p.csv")]
    assert main(argv) == 0
    changed = tmp_path / "ward7-changed.toml"
    changed.write_text(own_scene.read_text() + "# moved the bed\n")
    doc["scene_file"] = str(changed)
    plan.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["view", str(plan), "-o", str(tmp_path / "q.html")]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "has changed" in err and doc["scene_sha256"][:16] in err and "now" in err
    # a built-in scene is found by its name on any machine, and its hash is kept too
    assert main(["plan", "--scene", "supine", "--seed", "1", "-o", str(plan)]) == 0
    builtin = json.loads(plan.read_text())
    assert builtin["scene_file"] is None and len(builtin["scene_sha256"]) == 64


def test_an_execution_record_says_how_it_ran(tmp_path, capsys):
    out = tmp_path / "e.json"
    argv = ["execute", "--scene", "supine", "--seed", "1", "--disturbance", "tremor"]
    argv += ["--disturbance-scale", "0.5", "--person", "p5_woman", "-o", str(out)]
    assert main(argv) == 0, capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["disturbance_scale"] == 0.5 and doc["person"] == "p5_woman"
    assert doc["condition"] is None and doc["scene"] == "supine"
    # the viewer draws the person it ran with: the record's arm is that person's
    from eval.record_file import record_system
    from toolkit.battery import load_person

    arm = record_system(doc, None, str(out)).scene.human.upper_arm_length_m
    person = load_person("p5_woman").apply(load_scene("supine")).human.upper_arm_length_m
    assert arm == person != load_scene("supine").human.upper_arm_length_m


def test_a_misspelt_scene_key_is_named_with_the_key_it_should_be(tmp_path, capsys):
    text = (REPO / "urdf" / "scenes" / "supine.toml").read_text()
    bad = tmp_path / "typo.toml"
    bad.write_text(text.replace("forearm_length_m =", "forearm_lenght_m =", 1))
    assert main(["plan", "--scene", str(bad)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "human.forearm_lenght_m: unknown key" in err and "'forearm_length_m' is missing" in err
    bad.write_text(
        text.replace(
            "forearm_length_m = 0.207", "forearm_length_m = 0.207\nforarm_radius_m = 0.03", 1
        )
    )
    assert main(["plan", "--scene", str(bad)]) == EXIT_USAGE
    assert "did you mean 'forearm_radius_m'?" in capsys.readouterr().err


def test_an_invalid_start_is_blamed_not_the_goal(supine, capsys):
    """A start in collision on an inverse-kinematics branch where no goal is valid: the goal
    sampler used to spend its 5000 tries and blame the goal."""
    from planners.goals import sample_goal
    from toolkit import StateError
    from toolkit.projectors.analytic import AnalyticProjector

    rest = supine.rest_state()
    pose = AnalyticProjector(supine.model, supine.constraint, supine.ik)
    found = None
    for q in supine.ik.branches(pose.transform_grasp_human_to_world(rest[6:])):
        x = np.r_[q, rest[6:]]
        if np.all(np.isfinite(q)) and not supine.validity.is_valid(x):
            try:
                sample_goal(supine, np.random.default_rng(0), reference=x)
            except StateError as exc:
                found = x
                assert exc.name == "start" and "collision" in str(exc)  # the library says so too
                break
    assert found is not None, "no branch without goals: pick another construction"
    start = ",".join(repr(float(v)) for v in found)
    assert main(["plan", "--scene", "supine", "--start", start]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert err.startswith("m4c: error: start: invalid") and "collide" in err, err
    assert "goal" not in err, err


def test_version_names_the_commit(capsys):
    import importlib.metadata

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    version = importlib.metadata.version("manip4care-plus")
    if head.returncode == 0:
        assert out.startswith(f"m4c {version} (commit {head.stdout.strip()[:12]}")
    else:
        assert out == f"m4c {version} (no git checkout)\n"


def test_the_readme_hides_no_failed_install_and_the_licence_is_there():
    readme = (REPO / "README.md").read_text()
    assert "2>/dev/null" not in readme and "download.pytorch.org/whl/cpu" in readme
    assert (REPO / "LICENSE").read_text().startswith("BSD 3-Clause License")
