"""The ``fast`` checker features: components-first kinematics, capsule and box distances against
plain NumPy references, exact tables against coal, and a checker that trains and reloads."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import learn.fast_distances as fast_distances
from learn import (
    CheckerNet,
    LearnedChecker,
    NetConfig,
    TrainConfig,
    load_checkpoint,
    save_checkpoint,
    train,
)
from learn.fast_distances import FastDistances
from learn.features import CONTACT_FEATURES, contact_features, fast_feature_count, fast_features
from toolkit import CheckpointError
from toolkit.geometry import NumpyDistances
from toolkit.geometry.numpy_kinematics import NumpyKinematics
from toolkit.geometry.torch_kinematics import TorchKinematics


@pytest.fixture(scope="module")
def states(supine) -> np.ndarray:
    m = supine.model
    return np.random.default_rng(4).uniform(m.x_lower, m.x_upper, (300, 10))


def test_frames_match_numpy_kinematics(supine, states):
    tree = supine.model.tree
    rot, pos = TorchKinematics.from_tree(tree).frames(torch.as_tensor(states))
    walk = NumpyKinematics(tree).walk(states)
    for j, (R, p) in walk.items():
        np.testing.assert_allclose(rot[:, :, j].permute(2, 0, 1).numpy(), R, atol=1e-12)
        np.testing.assert_allclose(pos[:, j].T.numpy(), p, atol=1e-12)


def _pair_kinds(model, pairs):
    cs = model.collision_set
    box = [
        k
        for k in pairs
        if "box" in (cs.bodies[cs.pairs[k].first].shape, cs.bodies[cs.pairs[k].second].shape)
    ]
    table = [k for k in pairs if FastDistances._tabulated(model, k)]
    return box, table, [k for k in pairs if k not in box and k not in table]


def test_capsule_columns_equal_the_conservative_model_and_box_columns_a_numpy_sdf(supine, states):
    """Capsule-capsule columns are the batched test's conservative distances (`NumpyDistances`
    on segment pairs, float32: to 2e-5 m); box columns the box's signed distance at a capsule
    segment's ends and middle minus its radius, computed here in NumPy."""
    m = supine.model
    cs = m.collision_set
    nd = NumpyDistances.from_model(m)
    box, _, caps = _pair_kinds(m, range(len(cs.pairs)))
    fd = FastDistances.from_model(m, box + caps)
    kin = TorchKinematics.from_tree(m.tree)
    x = torch.as_tensor(states, dtype=torch.float32)
    with torch.no_grad():
        d, ends = fd(x, *kin.frames(x))
    got = dict(zip(fd.pair_index.tolist(), d.numpy(), strict=True))
    ref = nd.pair_distances(states)
    for k in caps:
        np.testing.assert_allclose(got[k], ref[:, k], atol=2e-5, err_msg=str(cs.names(cs.pairs[k])))
    walk = NumpyKinematics(m.tree).walk(states)
    for k in box:
        spec = cs.pairs[k]
        b, o = (
            (spec.first, spec.second)
            if cs.bodies[spec.first].shape == "box"
            else (spec.second, spec.first)
        )
        inv = np.linalg.inv(cs.bodies[b].placement)
        best = np.full(len(states), np.inf)
        for a_loc, b_loc, r in cs.bodies[o].capsules:
            R, p = walk[cs.bodies[o].joint] if cs.bodies[o].joint else (np.eye(3), np.zeros(3))
            for t in (0.0, 0.5, 1.0):
                w = np.broadcast_to((R @ (a_loc + t * (b_loc - a_loc))) + p, (len(states), 3))
                q = w @ inv[:3, :3].T + inv[:3, 3]
                e = np.abs(q) - cs.bodies[b].size
                sdf = np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)
                best = np.minimum(best, sdf - r)
        np.testing.assert_allclose(got[k], best, atol=2e-5, err_msg=str(cs.names(spec)))
    # the ends: the moving segments' ends in the world
    seg = [(a, b, body.joint) for body in cs.bodies if body.joint for a, b, _ in body.capsules]
    A = np.stack([walk[j][0] @ a + walk[j][1] for a, _, j in seg], axis=1)
    assert ends.shape == (fd.end_count, len(states)) == (6 * len(seg), len(states))
    got_a = ends.numpy().reshape(3, 2 * len(seg), -1)[:, : len(seg)]
    np.testing.assert_allclose(got_a, A.transpose(2, 1, 0), atol=2e-5)


def test_tables_are_coals_distance_at_the_grid_points(supine, monkeypatch):
    m = supine.model
    cs = m.collision_set
    monkeypatch.setattr(fast_distances, "TABLE_GRID", 6)
    fd = FastDistances.from_model(m, [], tables=True)
    assert len(fd.tab_values) == fd.pairs >= 3
    for k in fd.pair_index.tolist():  # a pair of two robot links two joints apart
        spec = cs.pairs[k]
        first, second = (cs.bodies[b].joint for b in (spec.first, spec.second))
        assert m.tree.parent(m.tree.parent(max(first, second))) == min(first, second)
    rng = np.random.default_rng(5)
    x = m.x_lower + (m.x_upper - m.x_lower) * rng.uniform(size=(40, 10))
    grid = -math.pi + 2 * math.pi * rng.integers(0, 6, (40, 10)) / 6
    x[:, :6] = grid[:, :6] + 2 * math.pi * rng.integers(-1, 1, (40, 6))  # periodic
    kin = TorchKinematics.from_tree(m.tree)
    xt = torch.as_tensor(x, dtype=torch.float32)
    with torch.no_grad():
        d, _ = fd(xt, *kin.frames(xt))
    coal = np.array([m.distances(xi, fd.pair_index.tolist()) for xi in x])
    np.testing.assert_allclose(d.numpy().T, coal, atol=1e-5)
    # between the grid points, within the range of the four neighbours' values
    mid = x.copy()
    mid[:, :6] += 2 * math.pi / 6 * rng.uniform(size=(40, 6))
    with torch.no_grad():
        dm, _ = fd(
            torch.as_tensor(mid, dtype=torch.float32),
            *kin.frames(torch.as_tensor(mid, dtype=torch.float32)),
        )
    values = fd.tab_values.numpy()  # (T, G, G)
    g = values.shape[-1]
    for t, (ca, cb) in enumerate(fd.tab_column.tolist()):
        # the four grid nodes around each state, found here from the angles alone
        ua = np.floor((mid[:, ca] + math.pi) * g / (2 * math.pi)).astype(int) % g
        ub = np.floor((mid[:, cb] + math.pi) * g / (2 * math.pi)).astype(int) % g
        va, vb = (ua + 1) % g, (ub + 1) % g
        v = values[t]
        four = np.stack([v[ua, ub], v[va, ub], v[ua, vb], v[va, vb]])
        assert np.all(dm[t].numpy() <= four.max(axis=0) + 1e-6)
        assert np.all(dm[t].numpy() >= four.min(axis=0) - 1e-6)
        assert np.ptp(four, axis=0).max() > 1e-4  # the neighbours differ: the test can fail


def test_fast_checker_trains_reloads_and_rejects_bad_checkpoints(small_data, tmp_path, monkeypatch):
    monkeypatch.setattr(fast_distances, "TABLE_GRID", 4)
    result = train(
        small_data, TrainConfig(epochs=20, features="fast", hidden=(32, 32)), progress=False
    )
    assert result.loss_history[-1] < 0.7 * result.loss_history[0]
    net = result.net
    x = torch.as_tensor(small_data.x)
    z = fast_features(net.kinematics, net.distances, x, x[:, :3])
    assert z.shape == (len(x), 3 + fast_feature_count(net.distances)) and z.dtype == torch.float32
    np.testing.assert_array_equal(z[:, :3].numpy(), x[:, :3].float().numpy())
    np.testing.assert_allclose(z[:, 3:13].numpy(), np.sin(small_data.x), atol=1e-6)
    # the contact block against `contact_features` (float64, from the 4 x 4 poses): equal to
    # float32 rounding; the logs of the error norms where those exceed float32 noise (1e-4,
    # far below the tolerances' 1e-3 m and 1e-2 rad)
    contact = contact_features(net.kinematics, x).numpy()
    block = z[:, 23 : 23 + CONTACT_FEATURES].numpy()
    np.testing.assert_allclose(block[:, :-2], contact[:, :-2], atol=1e-4)
    above = contact[:, -2:] > -4.0
    assert above.mean() > 0.5
    np.testing.assert_allclose(block[:, -2:][above], contact[:, -2:][above], atol=1e-3)
    path = save_checkpoint(result, tmp_path / "f.pt")
    checker = LearnedChecker(path, "f1", scene="seated")
    p = checker.probability(small_data.x)
    assert p.shape == (len(small_data),) and p.dtype == np.float64
    assert np.all((p >= 0) & (p <= 1))
    np.testing.assert_array_equal(p, net.probability(small_data.x))
    np.testing.assert_allclose(p, net.predict(small_data.x)[0], atol=1e-6)
    with pytest.raises(CheckpointError, match="scene"):
        LearnedChecker(path, "f1", scene="supine")
    raw = torch.load(path, weights_only=True)
    del raw["state_dict"]["distances.tab_values"]
    torch.save(raw, tmp_path / "broken.pt")
    with pytest.raises(CheckpointError, match="does not match"):
        load_checkpoint(tmp_path / "broken.pt")


def test_fast_options_are_validated():
    with pytest.raises(ValueError, match="pairs"):
        TrainConfig(features="fast", pairs=0)
    with pytest.raises(ValueError, match="grid"):
        FastDistances.from_model(None, [], grid=1)  # type: ignore[arg-type]


def test_compiled_inputs_equal_the_torch_inputs(supine, states):
    """`CheckerNet.inference_inputs` (the compiled kernel, float64) against `CheckerNet.inputs`
    (PyTorch, float32 but for the grasp errors) on random states, states on the manifold, on
    the tables' grid (and 2 pi away), batches of every remainder of the kernel's blocks, and
    with a box turned off the world's axes: equal to float32 rounding."""
    m = supine.model
    cs = m.collision_set
    box, _, caps = _pair_kinds(m, range(len(cs.pairs)))
    fd = FastDistances.from_model(m, box[:6] + caps[:6], grid=4, tables=True)
    kin = TorchKinematics.from_tree(m.tree)
    net = CheckerNet(m.x_lower, m.x_upper, NetConfig(features="fast", hidden=(8,)), kin, fd)
    grid = states.copy()
    grid[:, :6] = -math.pi + 2 * math.pi * np.random.default_rng(6).integers(-4, 8, (300, 6)) / 4
    analytic = supine.projector("analytic")
    manifold = [r.x for r in map(analytic.project, states[:100]) if r.success]
    x = np.concatenate([states, grid, manifold])

    def compare() -> None:
        with torch.no_grad():
            ref = net.inputs(torch.as_tensor(x)).numpy()
        assert ref.shape == (len(x), net.classifier[0].in_features)
        for n in (0, 1, 63, 64, 65, 130, len(x)):
            got = net.inference_inputs(x[:n]).numpy()
            assert got.shape == (n, ref.shape[1])
            np.testing.assert_allclose(got, ref[:n], atol=1e-4, rtol=1e-5)

    compare()
    assert len(manifold) > 50
    assert fd._sb_aligned
    turn = torch.tensor([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    fd._sb_frame = fd._sb_frame.clone()
    fd._sb_frame[:, :3] = torch.einsum("ij,jkqn->ikqn", turn, fd._sb_frame[:, :3])
    fd._sb_aligned = False
    net._compiled = None
    compare()
    with pytest.raises(ValueError, match="state 1 holds NaN"):
        net.inference_inputs(np.array([x[0], np.full(10, np.nan)]))


def test_loading_other_buffers_rebuilds_the_compiled_kernel(supine, states):
    """After `load_state_dict` with other geometry (here: tables 0.1 m larger), or an edit of a
    buffer in place, the compiled inputs follow the new buffers, as the PyTorch ones do."""
    m = supine.model
    kin = TorchKinematics.from_tree(m.tree)
    fd = FastDistances.from_model(m, [], grid=2, tables=True)
    net = CheckerNet(m.x_lower, m.x_upper, NetConfig(features="fast", hidden=(4,)), kin, fd)
    x = states[:50]
    before = net.inference_inputs(x).numpy()
    state = net.state_dict()
    state["distances.tab_values"] = state["distances.tab_values"] + 0.1
    net.load_state_dict(state)
    after = net.inference_inputs(x).numpy()
    with torch.no_grad():
        ref = net.inputs(torch.as_tensor(x)).numpy()
    coarse = slice(after.shape[1] - 3 * (fd.pairs + 1), after.shape[1] - 2 * (fd.pairs + 1))
    assert not np.allclose(before[:, coarse], after[:, coarse])
    np.testing.assert_allclose(after[:, coarse], ref[:, coarse], atol=1e-4)
    net.distances.tab_values -= 0.1  # an edit in place is followed too
    np.testing.assert_allclose(net.inference_inputs(x).numpy(), before, atol=1e-6)


def test_the_warm_up_compiles_the_kernel_every_checker_uses(supine, states):
    """`compile_kernel`'s tiny geometry has every checker's argument types: a real checker
    adds no second compiled signature."""
    from learn.compiled_features import _features, compile_kernel

    compile_kernel()
    signatures = list(_features.signatures)
    m = supine.model
    fd = FastDistances.from_model(m, [0, 1], grid=2, tables=True)
    kin = TorchKinematics.from_tree(m.tree)
    net = CheckerNet(m.x_lower, m.x_upper, NetConfig(features="fast", hidden=(2,)), kin, fd)
    net.inference_inputs(states[:3])
    assert len(signatures) == 1 and list(_features.signatures) == signatures
