"""Reading TOML tables strictly: every key read once, with its unit in its name and its bounds.

`Table` is the reader every data file uses (scenes, persons, batteries, bathing tasks).
`read_fields` reads a whole table into a frozen dataclass whose fields declare their bounds once,
with `bounded`: the key in the file is the field's name, or with ``degrees=True`` the same name
in degrees (``_deg`` for ``_rad``), converted to radians. `read_toml_file` and `data_file_path`
find and parse a data file, built-in or given by path.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from toolkit.errors import SceneError

T = TypeVar("T")


class Table:
    """A strict view of one TOML table: every key must be read, units and ranges are checked.

    Errors are `SceneError`s naming the key by its dotted path in ``source``.
    """

    def __init__(self, data: Any, path: str, source: str) -> None:
        if not isinstance(data, dict):
            raise SceneError("expected a table", key=path, source=source)
        self._data = dict(data)
        self._path = path
        self._source = source
        self._read: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self._path}.{key}" if self._path else key

    def error(self, key: str, message: str) -> SceneError:
        return SceneError(message, key=self._key(key), source=self._source)

    def has(self, key: str) -> bool:
        return key in self._data

    def raw(self, key: str, default: Any = ...) -> Any:
        if key not in self._data:
            if default is ...:
                stem = key.rsplit("_", 1)[0]
                near = [
                    k for k in self._data if k.rsplit("_", 1)[0] == stem and k not in self._expected
                ]
                if near:  # the key is there under another unit suffix: report that key
                    raise self.error(near[0], f"unknown key (wrong unit? this table takes {key!r})")
                unread = [k for k in self._data if k not in self._expected and k not in self._read]
                typo = difflib.get_close_matches(key, unread, n=1, cutoff=0.75)
                if typo:  # misspelt: name both the key that is there and the one that is missing
                    raise self.error(
                        typo[0], f"unknown key: a misspelling of {key!r}? ({key!r} is missing)"
                    )
                raise self.error(key, "missing required key")
            return default
        self._read.add(key)
        return self._data[key]

    def table(self, key: str) -> Table:
        return Table(self.raw(key), self._key(key), self._source)

    def string(self, key: str, choices: tuple[str, ...] | None = None, default: Any = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"{value!r} is not one of {', '.join(choices)}")
        return value

    def number(
        self, key: str, lo: float = -math.inf, hi: float = math.inf, default: Any = ...
    ) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(key, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value) or not lo <= value <= hi:
            raise self.error(key, f"{value!r} is outside [{lo}, {hi}]")
        return value

    def vector(
        self, key: str, n: int, lo: float = -math.inf, hi: float = math.inf
    ) -> tuple[float, ...]:
        value = self.raw(key)
        if not isinstance(value, list) or len(value) != n:
            raise self.error(key, f"expected a list of {n} numbers, got {value!r}")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise self.error(key, f"expected numbers, got {v!r}")
            if not lo <= v <= hi:
                raise self.error(key, f"{v!r} is outside [{lo}, {hi}]")
            out.append(float(v))
        return tuple(out)

    def done(self) -> None:
        """Reject every key that was not read, with a hint when only the unit suffix is wrong."""
        for key in self._data:
            if key in self._read:
                continue
            stem = key.rsplit("_", 1)[0]
            near = [k for k in self._expected if k.rsplit("_", 1)[0] == stem and k != key]
            typo = difflib.get_close_matches(key, self._expected, n=1, cutoff=0.75)
            hint = (
                f" (wrong unit? this table takes {near[0]!r})"
                if near
                else f" (did you mean {typo[0]!r}?)"
                if typo
                else ""
            )
            raise self.error(key, f"unknown key{hint}")

    def expect(self, *keys: str) -> Table:
        self._expected = keys
        return self

    _expected: tuple[str, ...] = ()


@dataclass(frozen=True)
class Bounds:
    """What a field accepts: a number (or ``n`` of them) in ``[lo, hi]``, in the file in degrees
    when ``degrees``, a whole number when ``whole``."""

    lo: float = -math.inf
    hi: float = math.inf
    n: int | None = None
    degrees: bool = False
    whole: bool = False


def bounded(
    lo: float = -math.inf,
    hi: float = math.inf,
    n: int | None = None,
    degrees: bool = False,
    whole: bool = False,
) -> Any:
    """A dataclass field read by `read_fields` with these `Bounds`."""
    return dataclasses.field(metadata={"bounds": Bounds(lo, hi, n, degrees, whole)})


def file_key(field: dataclasses.Field) -> str:
    """The key of ``field`` in a file: its name, or in degrees ``_deg`` for ``_rad``."""
    return field.name.replace("_rad", "_deg") if field.metadata["bounds"].degrees else field.name


def read_fields(t: Table, cls: type[T]) -> T:
    """The table ``t`` as a ``cls``: every field read within its bounds, every key known.

    A ``cls`` may define ``problem(self) -> (key, message) | None`` for what ties its fields
    together (an order, a range given as a pair); a problem is raised as the key's error.

    Raises:
        SceneError: a missing, unknown or out-of-bounds key, or the problem ``cls`` reports.
    """
    fields = dataclasses.fields(cls)
    t.expect(*(file_key(f) for f in fields))
    values: dict[str, Any] = {}
    for f in fields:
        b: Bounds = f.metadata["bounds"]
        key = file_key(f)
        value: Any = t.vector(key, b.n, b.lo, b.hi) if b.n else t.number(key, b.lo, b.hi)
        if b.whole:
            if value != int(value):
                raise t.error(key, f"expected a whole number, got {value}")
            value = int(value)
        if b.degrees:
            value = tuple(map(math.radians, value)) if b.n else math.radians(value)
        values[f.name] = value
    spec = cls(**values)
    problem = spec.problem() if hasattr(spec, "problem") else None
    if problem is not None:
        raise t.error(*problem)
    t.done()
    return spec


def file_keys(cls: type) -> tuple[str, ...]:
    """The keys of a table that `read_fields` reads into ``cls``."""
    return tuple(file_key(f) for f in dataclasses.fields(cls))


def as_table(spec: Any) -> dict[str, Any]:
    """The table that `read_fields` reads back into ``spec`` (angles in degrees again)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(spec):
        value = getattr(spec, f.name)
        if f.metadata["bounds"].degrees:
            value = (
                tuple(map(math.degrees, value)) if f.metadata["bounds"].n else math.degrees(value)
            )
        out[file_key(f)] = list(value) if isinstance(value, tuple) else value
    return out


def read_toml_file(path: Path, kind: str) -> dict[str, Any]:
    """The TOML document of the ``kind`` file at ``path`` ("person", "battery", ...).

    Raises:
        SceneError: absent, unreadable or not TOML, naming the file.
    """
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise SceneError(f"no such {kind} file", source=str(path)) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"cannot read: {exc}", source=str(path)) from exc
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}", source=str(path)) from exc


def data_file_path(name: str, package: str, kind: str) -> Path:
    """A ``.toml`` path as given, or the built-in ``name`` of ``package`` (``urdf.persons``).

    Raises:
        SceneError: no built-in of that name (the built-in ones listed).
    """
    p = Path(name)
    if p.suffix == ".toml":
        return p
    builtin = resources.files(package).joinpath(f"{name}.toml")
    if not builtin.is_file():
        names = sorted(
            f.name[:-5] for f in resources.files(package).iterdir() if f.name.endswith(".toml")
        )
        raise SceneError(f"no built-in {kind} {name!r}; built-in: {', '.join(names)}")
    return Path(str(builtin))
