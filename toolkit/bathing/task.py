"""A bed-bathing task as data: the wiping robot, its tool, the skin targets, the force band.

A task file (``urdf/bathing/NAME.toml``) names the scene it runs in; the scene's robot holds the
forearm (the holder) and a second UR5 of the same model (the wiper) carries a plate with a cloth
pad. Every number has its unit in its key; sources in ``docs/bathing.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

from toolkit.table import Table, bounded, data_file_path, read_fields, read_toml_file


@dataclass(frozen=True)
class WiperSpec:
    """The second robot (the scene's robot model on a pedestal of its own).

    Attributes:
        base_xyz_m: Its base in the world frame [m].
        base_rpy_rad: Its base's roll, pitch, yaw in the world frame [rad] (degrees in the file,
            within +-360).
        rest_rad: Its joint angles between wiping passes (6) [rad] (degrees in the file).
        clearance_m: Its plans keep this far from everything but the skin under the pad (it
            tracks them within millimetres, the arm moves under the pad) [m].
        joint_speed_rad_s: Its largest joint speed between strokes [rad/s].
        pad_speed_m_s: Its pad's largest speed on a stroke, its approach and retreat [m/s].
    """

    base_xyz_m: tuple[float, ...] = bounded(-5.0, 5.0, n=3)
    base_rpy_rad: tuple[float, ...] = bounded(-360.0, 360.0, n=3, degrees=True)
    rest_rad: tuple[float, ...] = bounded(-360.0, 360.0, n=6, degrees=True)
    clearance_m: float = bounded(0.0, 0.1)
    joint_speed_rad_s: float = bounded(0.01, 3.0)
    pad_speed_m_s: float = bounded(0.005, 0.5)


@dataclass(frozen=True)
class ToolSpec:
    """The wiping tool: a plate on the flange's z axis with a cloth pad on its face.

    Attributes:
        flange_to_pad_m: From ``tool0`` to the pad's face along ``tool0``'s z axis [m].
        plate_length_m, plate_width_m: The plate's sides, along ``tool0``'s x and y [m].
        plate_thickness_m: The plate's thickness [m].
        pad_thickness_m: The pad's thickness, between the plate and the skin [m].
    """

    flange_to_pad_m: float = bounded(0.02, 0.5)
    plate_length_m: float = bounded(0.01, 0.3)
    plate_width_m: float = bounded(0.01, 0.3)
    plate_thickness_m: float = bounded(0.001, 0.05)
    pad_thickness_m: float = bounded(0.0, 0.05)

    def problem(self) -> tuple[str, str] | None:
        if self.plate_thickness_m + self.pad_thickness_m >= self.flange_to_pad_m:
            return "flange_to_pad_m", "shorter than the plate and the pad together"
        return None


@dataclass(frozen=True)
class TargetSpec:
    """Where the skin is to be wiped.

    Attributes:
        spacing_m: Between neighbouring rings along a segment and between neighbouring points
            of a ring [m].
        wiped_within_m: A target is wiped when the pad's centre passes this near it in contact
            (in a plan; executed, the force will have to be in the band) [m].
        cuff_half_width_m: The band under the holder's cuff, this far either side of the grasp
            point along the forearm, is not wiped [m].
    """

    spacing_m: float = bounded(0.005, 0.2)
    wiped_within_m: float = bounded(0.001, 0.2)
    cuff_half_width_m: float = bounded(0.0, 0.2)


@dataclass(frozen=True)
class ForceSpec:
    """The pad's normal force on the skin.

    Attributes:
        band_n: The comfort band, lowest and highest [N]: a touch below it does not clean, above
            it is uncomfortable.
    """

    band_n: tuple[float, ...] = bounded(0.0, 100.0, n=2)

    def problem(self) -> tuple[str, str] | None:
        if not self.band_n[0] < self.band_n[1]:
            return "band_n", "expected [lowest, highest] with lowest < highest"
        return None


@dataclass(frozen=True)
class BathingTask:
    """A bed-bathing task (`load_bathing_task`)."""

    name: str
    description: str
    scene: str
    wiper: WiperSpec
    tool: ToolSpec
    targets: TargetSpec
    force: ForceSpec


def load_bathing_task(name: str) -> BathingTask:
    """A built-in task (``supine``) or a bathing task TOML path.

    Raises:
        SceneError: unknown, unreadable or malformed, naming the key.
    """
    path = data_file_path(name, "urdf.bathing", "bathing task")
    t = Table(read_toml_file(path, "bathing task"), "", str(path))
    t.expect("name", "description", "scene", "wiper", "tool", "targets", "force")
    task = BathingTask(
        name=t.string("name"),
        description=t.string("description"),
        scene=t.string("scene"),
        wiper=read_fields(t.table("wiper"), WiperSpec),
        tool=read_fields(t.table("tool"), ToolSpec),
        targets=read_fields(t.table("targets"), TargetSpec),
        force=read_fields(t.table("force"), ForceSpec),
    )
    t.done()
    return task
