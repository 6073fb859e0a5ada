"""Shared fixtures: one `CoupledSystem` per built-in scene for the whole session."""

from __future__ import annotations

import pytest

from learn import Dataset, DatasetConfig, generate_dataset
from toolkit import CoupledSystem

SMALL = DatasetConfig(positives=120, negatives=600, chunk_size=40, workers=1)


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
    """A small seated dataset (720 states), shared by the learning tests."""
    return generate_dataset("seated", SMALL, seed=3, progress=False)
