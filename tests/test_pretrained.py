"""The learned checkers shipped for the built-in scenes (`learn.pretrained`): they load like any
checkpoint, belong to their scene, and separate valid from invalid states they never saw (labels
from the analytical test on a fresh seed)."""

from __future__ import annotations

import json

import pytest
from sklearn.metrics import roc_auc_score

from eval.cli import main
from learn import DatasetConfig, LearnedChecker, generate_dataset, load_checkpoint
from learn.pretrained import PRETRAINED_SCENES, pretrained_checkpoint
from toolkit import UnknownNameError


@pytest.mark.parametrize("scene", PRETRAINED_SCENES)
def test_a_shipped_checker_loads_and_separates_states_it_never_saw(scene, small_data):
    ckpt = load_checkpoint(pretrained_checkpoint(scene))  # torch.load(weights_only=True)
    assert ckpt.scene == scene and ckpt.config.features == "fast"
    checker = LearnedChecker(ckpt, "f1", scene=scene)
    # held out: the shipped ones were trained on seeds 2 and 3; these are seeds 3 (seated's
    # training used seed 2 only) and 9
    data = (
        small_data
        if scene == "seated"
        else generate_dataset(
            scene, DatasetConfig(60, 300, chunk_size=60, workers=1), seed=9, progress=False
        )
    )
    p = checker.probability(data.x)
    assert roc_auc_score(data.valid, p) >= 0.99
    assert ((p >= checker.threshold) == data.valid).mean() >= 0.95


def test_builtin_names_the_scenes_checker_and_no_other(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert (
        main(["plan", "--scene", "seated", "--seed", "1", "--checker", "builtin", "-o", str(out)])
        == 0
    )
    c = json.loads(out.read_text())["checker"]
    assert c["checkpoint"].endswith("seated.pt") and c["mode"] == "filter"
    with pytest.raises(UnknownNameError, match="ward7"):
        pretrained_checkpoint("ward7")
