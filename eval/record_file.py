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


def scene_reference(scene: Any) -> dict[str, Any]:
    """What a record says of its scene beside its name: ``scene_file`` (the TOML's absolute
    path; None for a built-in scene, found by its name on any machine) and ``scene_sha256`` (of
    the file's bytes), so that a reader finds the scene and knows whether it has changed."""
    from toolkit.scene import builtin_scene_path

    path = Path(scene.source)
    try:
        digest = _sha256(path)
    except OSError:
        return {"scene_file": None, "scene_sha256": None}
    builtin = builtin_scene_path(scene.name)
    is_builtin = builtin.exists() and path.resolve() == builtin.resolve()
    return {"scene_file": None if is_builtin else str(path.resolve()), "scene_sha256": digest}


def record_system(data: dict[str, Any], override: str | None, source: str) -> CoupledSystem:
    """The system of the scene a record names: ``override`` (``--scene``) if given, else its
    ``scene_file`` (a scene of one's own) or its built-in ``scene`` by name, checked against the
    record's ``scene_sha256``; a record of ``m4c execute`` under ``--condition`` or ``--person``
    has them applied again.

    Raises:
        ArgumentError: (named by ``source``) the record names no scene, its scene file is gone
            or has changed since (both hashes named), or it cannot be loaded; and no
            ``override``.
        SceneError: ``override`` cannot be loaded.
    """
    from toolkit import CoupledSystem, load_scene

    if override:
        return CoupledSystem(_conditioned(load_scene(override), data))
    name, file = str(data.get("scene") or ""), data.get("scene_file")
    if not (name or file):
        raise ArgumentError(source, "names no scene; give --scene")
    try:
        scene = load_scene(file or name)
    except ToolkitError as exc:
        raise ArgumentError(source, f"its scene: {exc}; give --scene") from exc
    recorded = data.get("scene_sha256")
    if recorded:
        now = _sha256(Path(scene.source))
        if now != recorded:
            raise ArgumentError(
                source,
                f"its scene {file or name} has changed since the record was written (sha256 "
                f"{recorded[:16]} then, {now[:16]} now); give --scene to use it as it is",
            )
    return CoupledSystem(_conditioned(scene, data))


def _sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _conditioned(scene: Any, data: dict[str, Any]) -> Any:
    """``scene`` under the record's battery ``condition`` and ``person``, as it ran."""
    condition, person = data.get("condition"), data.get("person")
    if condition:
        from toolkit.battery import load_condition

        scene = load_condition(str(condition), "condition").apply(scene)
    if person:
        from toolkit.battery import load_person

        scene = load_person(person).apply(scene)
    return scene
