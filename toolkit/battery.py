"""Batteries of execution conditions, and persons, as data files.

A battery (``urdf/batteries/NAME.toml``) lists conditions: a name, a disturbance (components of
`toolkit.physics.DISTURBANCES` joined by ``+``), magnitudes that replace the scene's
``[disturbances]`` values (same keys and units), and optionally a ``person`` of
``urdf/persons/NAME.toml`` whose body mass, segment mass fractions and arm lengths replace the
scene's. `Condition.apply` gives the scene the condition runs on; nothing else of the scene
changes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from toolkit.errors import ArgumentError, SceneError
from toolkit.execution_spec import DisturbanceSpec, disturbance_components
from toolkit.scene import Scene
from toolkit.table import Table, as_table, data_file_path, file_keys, read_fields, read_toml_file

_PERSON_KEYS = (
    "name",
    "description",
    "body_mass_kg",
    "upper_arm_length_m",
    "forearm_length_m",
    "segment_mass_fractions",
)


@dataclass(frozen=True)
class Person:
    """A person's arm for the physics and planning models.

    Attributes:
        name, description: As in the file.
        body_mass_kg: Body mass [kg].
        upper_arm_length_m, forearm_length_m: Shoulder to elbow, elbow to wrist [m].
        segment_mass_fractions: Upper arm, forearm, hand as fractions of body mass (3).
    """

    name: str
    description: str
    body_mass_kg: float
    upper_arm_length_m: float
    forearm_length_m: float
    segment_mass_fractions: tuple[float, ...]

    def apply(self, scene: Scene) -> Scene:
        """``scene`` with this person's arm (lengths in the kinematics, masses in the physics).

        Raises:
            SceneError: the scene has no ``[physics]`` table.
        """
        scene.require("physics")
        human = dataclasses.replace(
            scene.human,
            upper_arm_length_m=self.upper_arm_length_m,
            forearm_length_m=self.forearm_length_m,
        )
        physics = dataclasses.replace(
            scene.physics,
            body_mass_kg=self.body_mass_kg,
            segment_mass_fractions=self.segment_mass_fractions,
        )
        return dataclasses.replace(scene, human=human, physics=physics)


@dataclass(frozen=True)
class Condition:
    """One condition of a battery.

    Attributes:
        name: As in the file.
        disturbance: The disturbance name (components joined by ``+``).
        magnitudes: The ``[disturbances]`` values it sets, in the file's keys and units.
        person: The person's file name, or ``""`` for the scene's own arm.
    """

    name: str
    disturbance: str
    magnitudes: tuple[tuple[str, Any], ...]
    person: str = ""

    def apply(self, scene: Scene) -> Scene:
        """The scene this condition runs on.

        Raises:
            SceneError: the scene lacks ``[disturbances]`` (or ``[physics]`` for a person), a
                magnitude out of its range, or an unknown person.
        """
        scene.require("disturbances")
        table = as_table(scene.disturbances)
        table.update(dict(self.magnitudes))
        source = f"{scene.source} + condition {self.name!r}"
        spec = read_fields(Table(table, "disturbances", source), DisturbanceSpec)
        out = dataclasses.replace(scene, disturbances=spec)
        return load_person(self.person).apply(out) if self.person else out


@dataclass(frozen=True)
class Battery:
    """A named list of conditions."""

    name: str
    description: str
    conditions: tuple[Condition, ...]

    def condition(self, name: str) -> Condition:
        for c in self.conditions:
            if c.name == name:
                return c
        raise SceneError(f"no condition named {name!r}", key="conditions", source=self.name)


def load_person(name: str) -> Person:
    """A built-in person (``p5_woman``, ``p95_man``) or a person TOML path.

    Raises:
        SceneError: unknown, unreadable or malformed, naming the key.
    """
    path = data_file_path(name, "urdf.persons", "person")
    t = Table(read_toml_file(path, "person"), "", str(path)).expect(*_PERSON_KEYS)
    person = Person(
        name=t.string("name"),
        description=t.string("description"),
        body_mass_kg=t.number("body_mass_kg", 1.0, 300.0),
        upper_arm_length_m=t.number("upper_arm_length_m", 0.1, 0.6),
        forearm_length_m=t.number("forearm_length_m", 0.1, 0.5),
        segment_mass_fractions=t.vector("segment_mass_fractions", 3, 1e-4, 0.2),
    )
    t.done()
    return person


def load_battery(name: str) -> Battery:
    """A built-in battery (``clinical``) or a battery TOML path.

    Raises:
        SceneError: unknown, unreadable or malformed (an unknown disturbance or key, a
            duplicate condition name), naming the key.
    """
    path = data_file_path(name, "urdf.batteries", "battery")
    data = read_toml_file(path, "battery")
    t = Table(data, "", str(path)).expect("name", "description", "conditions")
    battery_name, description = t.string("name"), t.string("description")
    raw = t.raw("conditions")
    t.done()
    if not isinstance(raw, list) or not raw:
        raise SceneError("expected a list of [[conditions]]", key="conditions", source=str(path))
    allowed = set(file_keys(DisturbanceSpec))
    conditions = []
    for i, c in enumerate(raw):
        where = f"conditions[{i}]"
        if not isinstance(c, dict):
            raise SceneError("expected a table", key=where, source=str(path))
        unknown = sorted(set(c) - allowed - {"name", "disturbance", "person"})
        if unknown:
            raise SceneError(f"unknown keys {unknown}", key=where, source=str(path))
        for k in ("name", "disturbance"):
            if not isinstance(c.get(k), str):
                raise SceneError(f"{k}: expected a string", key=where, source=str(path))
        try:
            disturbance_components(c["disturbance"])
        except Exception as exc:
            raise SceneError(str(exc), key=f"{where}.disturbance", source=str(path)) from exc
        person = c.get("person", "")
        if person:
            load_person(person)
        mags = tuple(sorted((k, v) for k, v in c.items() if k in allowed))
        conditions.append(Condition(c["name"], c["disturbance"], mags, person))
    names = [c.name for c in conditions]
    if len(set(names)) != len(names):
        raise SceneError("two conditions share a name", key="conditions", source=str(path))
    return Battery(battery_name, description, tuple(conditions))


def load_condition(spec: str, flag: str = "--condition") -> Condition:
    """The condition ``BATTERY:NAME`` names (``clinical:resistance 30 N m``).

    Raises:
        ArgumentError: not of that form (named by ``flag``).
        SceneError: the battery or the condition is unknown.
    """
    battery, sep, name = spec.partition(":")
    if not sep:
        raise ArgumentError(flag, f"expected BATTERY:NAME, got {spec!r}")
    return load_battery(battery).condition(name)
