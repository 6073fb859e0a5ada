"""Shared fixtures: one `CoupledSystem` per built-in scene for the whole session."""

from __future__ import annotations

import pytest

from toolkit import CoupledSystem


@pytest.fixture(scope="session")
def supine() -> CoupledSystem:
    """The built-in supine scene's system."""
    return CoupledSystem("supine")


@pytest.fixture(scope="session")
def seated() -> CoupledSystem:
    """The built-in seated scene's system."""
    return CoupledSystem("seated")
