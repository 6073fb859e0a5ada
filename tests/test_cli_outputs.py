"""Output files of every command: checked before the work starts, written whole or not at all,
and an interrupted run (Ctrl-C) exits 130 with one line and leaves every file as it was."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from eval.cli import EXIT_USAGE, main
from learn import Dataset

REPO = Path(__file__).resolve().parents[1]

# (command line, the flag whose path is bad); {bad} is the bad path, {tmp} the test's directory.
# Each names an input that does not exist, so the output check must come first to be reported.
COMMANDS = [
    pytest.param("plan --scene {tmp}/absent.toml -o {bad}", "-o", id="plan-o"),
    pytest.param("plan --scene {tmp}/absent.toml --view {bad}", "--view", id="plan-view"),
    pytest.param("export-urdf --scene {tmp}/absent.toml -o {bad}", "-o", id="export-urdf"),
    pytest.param("dataset --scene {tmp}/absent.toml -o {bad}", "-o", id="dataset"),
    pytest.param("train --data {tmp}/absent.npz -o {bad}", "-o", id="train-o"),
    pytest.param("train --data {tmp}/absent.npz -o {tmp}/c.pt --roc {bad}", "--roc", id="roc"),
    pytest.param(
        "train --data {tmp}/absent.npz -o {tmp}/c.pt --metrics {bad}", "--metrics", id="metrics"
    ),
]


@pytest.mark.parametrize(("command", "flag"), COMMANDS)
@pytest.mark.parametrize(
    ("bad", "why"),
    [("{tmp}/missing/out.x", "does not exist"), ("{tmp}", "is a directory")],
    ids=["missing-directory", "a-directory"],
)
def test_a_bad_output_path_is_refused_before_the_work(capsys, tmp_path, command, flag, bad, why):
    argv = command.format(bad=bad, tmp=tmp_path).format(tmp=tmp_path).split()
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == EXIT_USAGE and out == ""
    assert len(err.strip().splitlines()) == 1 and err.startswith("m4c: error:")
    assert f"{flag} " in err and why in err and "absent" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written, nothing left


def test_two_outputs_may_not_be_one_file(capsys, tmp_path):
    same = str(tmp_path / "out")
    code = main(["train", "--data", str(tmp_path / "absent.npz"), "-o", same, "--metrics", same])
    _, err = capsys.readouterr()
    assert code == EXIT_USAGE and "--metrics" in err and "-o" in err


def test_dataset_writes_one_whole_file(capsys, tmp_path):
    argv = "dataset --scene seated --positives 2 --negatives 4 --workers 1 --json -o"
    assert main([*argv.split(), str(tmp_path / "d")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]  # .npz added, no temporary left
    assert summary["output"] == str(tmp_path / "d.npz")
    assert len(Dataset.load(tmp_path / "d.npz")) == summary["samples"]


def test_ctrl_c_exits_130_with_one_line_and_leaves_the_output_alone(tmp_path):
    out = tmp_path / "d.npz"
    out.write_bytes(b"the previous file")
    argv = [
        "dataset",
        "--scene",
        "seated",
        "--positives",
        "100000",
        "--negatives",
        "0",
        "--workers",
        "2",
        "-o",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "eval.cli", *argv, str(out)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )
    try:
        # wait until it is working (its progress bar appears), then press Ctrl-C: SIGINT to the
        # whole group, the dataset's worker processes included
        ready, _, _ = select.select([proc.stderr], [], [], 120)
        assert ready, "no progress shown"
        first = os.read(proc.stderr.fileno(), 4096)
        os.killpg(proc.pid, signal.SIGINT)
        rest_out, rest_err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = (first + rest_err).decode()
    assert proc.returncode == 130, err  # 128 + SIGINT, as shells report it
    assert "Traceback" not in err and rest_out == b""
    assert err.strip().splitlines()[-1] == "m4c: interrupted"
    assert out.read_bytes() == b"the previous file"
    assert [p.name for p in tmp_path.iterdir()] == ["d.npz"]
