"""Shared fixtures: one `CoupledSystem` per built-in scene and one small dataset for the session,
and an independent Pinocchio check of a path on an exported URDF."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import torch

from learn import Dataset, DatasetConfig, TrainConfig, generate_dataset, save_checkpoint, train
from toolkit import CoupledSystem

SMALL = DatasetConfig(positives=60, negatives=300, chunk_size=30, workers=1)
# the tests' networks and batches are tiny: a second intra-op thread costs more than it saves,
# and much more when the machine's other core is busy
torch.set_num_threads(1)


# Numba compiles the kernel of `learn.compiled_features` into its disk cache
_COMPILE_KERNEL = (
    "import torch; torch.set_num_threads(1); "
    "from learn.compiled_features import compile_kernel; compile_kernel()"
)


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels_in_the_background() -> Iterator[None]:
    """Compile the Numba kernel (about 5 s, once per checkout) in a second process, on the
    machine's other core, while the first tests run; the tests then load it from the cache
    (a test that needs it sooner compiles it itself, with the same result)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _COMPILE_KERNEL],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    yield
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="session")
def supine() -> CoupledSystem:
    """The built-in supine scene's system."""
    return CoupledSystem("supine")


@pytest.fixture(scope="session")
def seated() -> CoupledSystem:
    """The built-in seated scene's system."""
    return CoupledSystem("seated")


@pytest.fixture(scope="session")
def small_data() -> Dataset:
    """A small seated dataset (360 states), shared by the learning tests."""
    return generate_dataset("seated", SMALL, seed=3, progress=False)


@pytest.fixture(scope="session")
def small_checkpoint(tmp_path_factory, small_data) -> Path:
    """A checkpoint of a tiny checker (one epoch, 8 hidden units) trained on `small_data`."""
    result = train(small_data, TrainConfig(epochs=1, hidden=(8,)), progress=False)
    return save_checkpoint(result, tmp_path_factory.mktemp("checkpoint") / "small.pt")


def urdf_check(
    urdf_path: Path, joint_names: Sequence[str], path: np.ndarray
) -> tuple[float, float, float]:
    """Worst grasp position [m] and rotation [rad] error and worst limit excess [rad] of ``path``
    (states ordered as ``joint_names``), with plain Pinocchio on the URDF file alone."""
    model = pin.buildModelFromUrdf(str(urdf_path))
    data = model.createData()
    assert model.nq == len(joint_names)
    idx = [model.joints[model.getJointId(n)].idx_q for n in joint_names]
    fr, fh = model.getFrameId("grasp_robot"), model.getFrameId("grasp_human")
    assert max(fr, fh) < model.nframes, "grasp frames missing"
    worst_p = worst_r = worst_lim = 0.0
    for x in path:
        q = np.zeros(model.nq)
        q[idx] = x
        pin.framesForwardKinematics(model, data, q)
        err = pin.log6(data.oMf[fr].inverse() * data.oMf[fh])
        worst_p = max(worst_p, float(np.linalg.norm(err.linear)))
        worst_r = max(worst_r, float(np.linalg.norm(err.angular)))
        excess = np.maximum(model.lowerPositionLimit - q, q - model.upperPositionLimit)
        worst_lim = max(worst_lim, float(excess.max()))
    return worst_p, worst_r, worst_lim


@pytest.fixture(scope="session")
def pinocchio_check():
    """`urdf_check`, for tests that certify a path independently of the model under test."""
    return urdf_check
