"""Shared fixtures: one `CoupledSystem` per built-in scene and one small dataset for the session,
and an independent Pinocchio check of a path on an exported URDF.

Nothing heavy is imported at the top: pytest-xdist's controller process loads this file too, and
PyTorch and the learning package cost seconds there for nothing."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

if TYPE_CHECKING:
    from learn import Dataset
    from toolkit import CoupledSystem

ROOT = Path(__file__).resolve().parents[1]
# Numba compiles the kernel of `learn.compiled_features` into its disk cache
_COMPILE_KERNEL = (
    "import torch; torch.set_num_threads(1); "
    "from learn.compiled_features import compile_kernel; compile_kernel()"
)


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread() -> None:
    """The tests' networks and batches are tiny: a second intra-op thread costs more than it
    saves, and much more when the machine's other core is busy."""
    import torch

    torch.set_num_threads(1)


def _kernel_cached() -> bool:
    """Whether Numba's cache holds the kernel compiled after its source last changed (Numba
    checks the stamp itself on load; this only decides whether compiling ahead is worth a
    process)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    source = ROOT / "learn" / "compiled_features.py"
    index = list((ROOT / "learn" / "__pycache__").glob("compiled_features._features-*.nbi"))
    return bool(index) and min(i.stat().st_mtime for i in index) >= source.stat().st_mtime


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels_in_the_background() -> Iterator[None]:
    """Compile the Numba kernel (about 5 s, once per checkout) in a second process, on the
    machine's other core, while the first tests run; the tests then load it from the cache
    (a test that needs it sooner compiles it itself, with the same result). One process of a
    parallel run does it, and none once the cache is there."""
    if os.environ.get("PYTEST_XDIST_WORKER", "gw0") != "gw0" or _kernel_cached():
        yield
        return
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
    from toolkit import CoupledSystem

    return CoupledSystem("supine")


@pytest.fixture(scope="session")
def seated() -> CoupledSystem:
    """The built-in seated scene's system."""
    from toolkit import CoupledSystem

    return CoupledSystem("seated")


@pytest.fixture(scope="session")
def small_data() -> Dataset:
    """A small seated dataset (360 states), shared by the learning tests."""
    from learn import DatasetConfig, generate_dataset

    config = DatasetConfig(positives=60, negatives=300, chunk_size=30, workers=1)
    return generate_dataset("seated", config, seed=3, progress=False)


@pytest.fixture(scope="session")
def small_checkpoint(tmp_path_factory, small_data) -> Path:
    """A checkpoint of a tiny checker (one epoch, 8 hidden units) trained on `small_data`."""
    from learn import TrainConfig, save_checkpoint, train

    result = train(small_data, TrainConfig(epochs=1, hidden=(8,)), progress=False)
    return save_checkpoint(result, tmp_path_factory.mktemp("checkpoint") / "small.pt")


def urdf_check(
    urdf_path: Path, joint_names: Sequence[str], path: np.ndarray
) -> tuple[float, float, float]:
    """Worst grasp position [m] and rotation [rad] error and worst limit excess [rad] of ``path``
    (states ordered as ``joint_names``), with plain Pinocchio on the URDF file alone."""
    import pinocchio as pin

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
