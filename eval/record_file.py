"""Reading the JSON records that ``m4c plan -o`` and ``m4c execute -o`` write: one place that
turns a missing, garbled or foreign file into an error naming it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from toolkit.errors import ArgumentError, ToolkitError

if TYPE_CHECKING:
    from toolkit import CoupledSystem

WHAT = "a plan or execution"


def read_record(path: str | Path) -> dict[str, Any]:
    """The JSON object of a plan or execution record, its ``joint_names`` (if any) checked.

    Raises:
        ArgumentError: (named by the file) it cannot be read, is not JSON, holds no object, or
            names other joints than `toolkit.JOINT_NAMES`.
    """
    from toolkit.file_kind import HEAD_BYTES, file_kind
    from toolkit.model import JOINT_NAMES

    src = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ArgumentError(src, f"cannot be read ({exc.strerror or exc})") from exc
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        kind = file_kind(raw[:HEAD_BYTES])
        why = f"truncated or garbled JSON ({exc})" if kind == "JSON text" else kind
        raise ArgumentError(src, f"is not JSON: {why}; expected {WHAT}") from exc
    if not isinstance(data, dict):
        raise ArgumentError(src, f"holds no JSON object; expected {WHAT}")
    names = data.get("joint_names")
    if names is not None and names != list(JOINT_NAMES):
        raise ArgumentError(src, f"joint_names {names} are not {list(JOINT_NAMES)}")
    return data


def record_states(value: object, key: str, source: str) -> np.ndarray:
    """``value`` as states (n, 10): finite, non-empty, one angle per joint of `JOINT_NAMES`.

    Raises:
        ArgumentError: (named by ``source``) anything else.
    """
    from toolkit.model import JOINT_NAMES

    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ArgumentError(source, f"{key} is not a numeric array: {exc}") from exc
    if arr.size == 0:
        raise ArgumentError(source, f"{key} is empty: nothing to show")
    if arr.ndim != 2 or arr.shape[1] != len(JOINT_NAMES):
        raise ArgumentError(
            source, f"{key} has shape {arr.shape}, expected (n, {len(JOINT_NAMES)})"
        )
    if not np.all(np.isfinite(arr)):
        raise ArgumentError(source, f"{key} holds NaN or infinite values")
    return arr


def record_system(scene: str, override: str | None, source: str) -> CoupledSystem:
    """The system of the scene a record names, or of ``override`` (``--scene``) if given.

    Raises:
        ArgumentError: (named by ``source``) the record names no scene, or one that cannot be
            loaded, and no ``override``.
        SceneError: ``override`` cannot be loaded.
    """
    from toolkit import CoupledSystem, load_scene

    name = override or scene
    if not name:
        raise ArgumentError(source, "names no scene; give --scene")
    try:
        return CoupledSystem(load_scene(name))
    except ToolkitError as exc:
        if override:
            raise
        raise ArgumentError(source, f"its scene: {exc}; give --scene") from exc
