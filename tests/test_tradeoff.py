"""`python -m eval.bench.tradeoff`: quality and cost of checkpoints on a held-out dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from eval.bench import tradeoff
from learn import Dataset, LearnedChecker
from learn.train import split


def test_tradeoff_reports_auroc_a_validation_fpr_threshold_and_cost(
    tmp_path, small_data, small_checkpoint, capsys
):
    data = small_data.save(tmp_path / "d.npz")
    out_json, out_png = tmp_path / "r.json", tmp_path / "p.png"
    argv = ["--held-out", str(data), "--train", str(data), "--checkpoint", str(small_checkpoint)]
    argv += ["--test-states", "20", "--json", str(out_json), "--plot", str(out_png)]
    assert tradeoff.main(argv) == 0
    result = json.loads(out_json.read_text())
    (row,) = result["checkpoints"]
    checker = LearnedChecker(small_checkpoint, "f1")
    p = checker.probability(small_data.x)
    assert row["auroc"] == pytest.approx(roc_auc_score(small_data.valid, p), abs=1e-12)
    # the threshold: the lowest with validation FPR <= 0.01 on the checkpoint's own split
    _, val = split(len(small_data), checker.checkpoint.config)
    neg = checker.probability(small_data.x[val])[~small_data.valid[val]]
    allowed = int(np.floor(0.01 * len(neg)))
    assert (neg >= row["threshold"]).sum() <= allowed
    assert (neg >= neg[neg < row["threshold"]].max()).sum() > allowed
    pred = p >= row["threshold"]
    projected = (small_data.source == "projected") & small_data.valid
    assert row["projected_recall"] == pytest.approx(pred[projected].mean())
    assert row["fpr"] == pytest.approx(pred[~small_data.valid].mean())
    assert row["vs_one_state"] == pytest.approx(result["one_state_us"] / row["us_per_state"])
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| small.pt | joints | 8 |" in capsys.readouterr().out
    # training files other than the checkpoint's: no threshold, a "-" in the table
    other = Dataset.concatenate([small_data, small_data]).save(tmp_path / "o.npz")
    argv = ["--held-out", str(data), "--train", str(other), "--checkpoint", str(small_checkpoint)]
    assert tradeoff.main([*argv, "--test-states", "5"]) == 0
    assert "| - |" in capsys.readouterr().out


def test_tradeoff_refuses_bad_arguments(tmp_path, small_checkpoint, capsys):
    with pytest.raises(SystemExit) as exc:
        tradeoff.main(["--held-out", "x.npz", "--checkpoint", "c.pt", "--max-fpr", "1.5"])
    assert exc.value.code == 2 and "--max-fpr" in capsys.readouterr().err
    code = tradeoff.main(["--held-out", str(tmp_path / "missing.npz"), "--checkpoint", "c.pt"])
    err = capsys.readouterr().err
    assert code == 2 and "error" in err and len(err.strip().splitlines()) == 1
