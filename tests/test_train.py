"""Training draws its randomness from generators seeded by the config, not the global ones."""

from __future__ import annotations

import torch

from learn import TrainConfig, train


def test_training_neither_uses_nor_changes_torchs_global_generator(small_data):
    config = TrainConfig(epochs=2, hidden=(16, 16), seed=4)
    torch.manual_seed(1)
    before = torch.random.get_rng_state()
    a = train(small_data, config, progress=False)
    assert torch.equal(torch.random.get_rng_state(), before)
    torch.manual_seed(2)  # another global state: the same network
    b = train(small_data, config, progress=False)
    for (name, wa), wb in zip(a.net.state_dict().items(), b.net.state_dict().values(), strict=True):
        assert torch.equal(wa, wb), name
    assert a.loss_history == b.loss_history
    c = train(small_data, TrainConfig(epochs=2, hidden=(16, 16), seed=5), progress=False)
    assert not torch.equal(a.net.classifier[0].weight, c.net.classifier[0].weight)
