"""The projector registry: each name builds a projector of that name on the system's objects."""

from __future__ import annotations

import pytest

from toolkit import PROJECTOR_NAMES, CoupledSystem


@pytest.mark.parametrize("name", PROJECTOR_NAMES)
def test_registry_builds_the_named_projector(supine: CoupledSystem, name: str) -> None:
    projector = supine.projector(name)
    assert projector.name == name
    assert projector.model is supine.model  # type: ignore[attr-defined]
    assert projector.constraint is supine.constraint  # type: ignore[attr-defined]
    assert projector.project(supine.rest_state()).success
