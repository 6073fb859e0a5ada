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


class OffManifoldError(StateError):
    """A start or goal off the contact manifold by more than the contact tolerance, given where
    the caller did not ask for it to be projected (``project_start`` / ``project_goal``).

    Attributes:
        contact_pos_m, contact_rot_rad: Its contact residual [m], [rad].
        nearest_change_rad: Largest joint change to the nearest valid state the analytic
            projector finds [rad] (NaN if it finds none).
    """

    def __init__(
        self,
        message: str,
        name: str,
        contact_pos_m: float,
        contact_rot_rad: float,
        nearest_change_rad: float,
    ) -> None:
        self.contact_pos_m = contact_pos_m
        self.contact_rot_rad = contact_rot_rad
        self.nearest_change_rad = nearest_change_rad
        super().__init__(message, name)


class TimingError(ToolkitError):
    """A timed trajectory that cannot be made to keep its limits or stay valid between its
    waypoints.

    Attributes:
        time_s: Where along the trajectory it failed [s] (NaN if nowhere in particular).
    """

    def __init__(self, message: str, time_s: float = float("nan")) -> None:
        self.time_s = time_s
        super().__init__(message)


class PhysicsError(ToolkitError):
    """The physics simulation failed (it became numerically unstable).

    Attributes:
        time_s: Simulated time where it failed [s].
    """

    def __init__(self, message: str, time_s: float) -> None:
        self.time_s = time_s
        super().__init__(message)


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
