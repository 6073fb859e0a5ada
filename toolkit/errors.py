"""The toolkit's error hierarchy: one root, subclasses that carry the failing context."""

from __future__ import annotations


class ToolkitError(Exception):
    """Root of every error raised on purpose by Manip4Care+."""


class SceneError(ToolkitError):
    """A scene file is missing, malformed, or holds an impossible value.

    Attributes:
        key: Dotted path of the offending key (``"human.rom_deg.elbow_flexion"``), or ``""``.
        source: Where the scene came from (a path or a built-in name).
    """

    def __init__(self, message: str, key: str = "", source: str = "") -> None:
        self.key = key
        self.source = source
        where = f" [{source}]" if source else ""
        prefix = f"{key}: " if key else ""
        super().__init__(f"{prefix}{message}{where}")


class ArgumentError(ToolkitError):
    """An argument that does not apply to what it was given to (a checker for a planner that cannot
    use one, options of another planner's type), or an impossible value.

    Attributes:
        argument: The argument's name (``"checker"``, ``"options"``, ``"--goal-seed"``).
    """

    def __init__(self, argument: str, message: str) -> None:
        self.argument = argument
        super().__init__(f"{argument}: {message}")


class StateError(ToolkitError):
    """A state has the wrong shape, holds NaN/inf, or lies outside the joint limits.

    Attributes:
        name: What the state was (``"start"``, ``"goal"``, ``"x"``).
    """

    def __init__(self, message: str, name: str = "x") -> None:
        self.name = name
        super().__init__(f"{name}: {message}")


class ProjectionError(ToolkitError):
    """A state could not be projected onto the contact manifold.

    Attributes:
        reason: The projector's failure reason.
    """

    def __init__(self, message: str, reason: str = "") -> None:
        self.reason = reason
        super().__init__(message)


class UnknownNameError(ToolkitError):
    """A planner, space, projector or scene name is not known.

    Attributes:
        kind: What was looked up (``"planner"``).
        name: The name asked for.
        known: The names that would have worked.
    """

    def __init__(self, kind: str, name: str, known: tuple[str, ...]) -> None:
        self.kind = kind
        self.name = name
        self.known = known
        super().__init__(f"unknown {kind} {name!r}; known: {', '.join(known)}")


class CheckpointError(ToolkitError):
    """A learned-checker checkpoint is corrupt or does not match its use."""


class DatasetError(ToolkitError):
    """A dataset file is missing, corrupt, or does not hold the expected arrays.

    Attributes:
        path: The file.
    """

    def __init__(self, message: str, path: str = "") -> None:
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


class OutputPathError(ToolkitError):
    """An output file cannot be written: its directory is missing, it is a directory, or it is
    not writable.

    Attributes:
        path: The file asked for.
        flag: The option that named it (``"-o"``, ``"--roc"``), or ``""``.
    """

    def __init__(self, message: str, path: str = "", flag: str = "") -> None:
        self.path = path
        self.flag = flag
        prefix = f"{flag} {path}" if flag else path
        super().__init__(f"{prefix}: {message}" if prefix else message)
