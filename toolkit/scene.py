"""Scenes as data: frozen dataclasses loaded from TOML files with key-named validation.

A scene file (see ``urdf/scenes/supine.toml``) places the UR5 and a person, gives the person's arm
(lengths, capsule radii, range of motion, rest pose), the grasp on the forearm, the body and the
furniture as primitive obstacles, and the tolerances. Units are part of every key name: ``_m`` for
metres, ``_deg`` for degrees (converted to radians on load, stored under ``_rad`` names).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from toolkit.errors import SceneError, UnknownNameError
from toolkit.execution_spec import SPECS, DisturbanceSpec, ExecutionSpec, PhysicsSpec, TimingSpec
from toolkit.file_kind import HEAD_BYTES, file_kind
from toolkit.table import Table, read_fields

HUMAN_JOINTS: tuple[str, ...] = (
    "shoulder_flexion",
    "shoulder_abduction",
    "shoulder_external_rotation",
    "elbow_flexion",
)
BUILTIN_SCENES: tuple[str, ...] = ("seated", "supine")
OBSTACLE_KINDS: tuple[str, ...] = ("body", "furniture", "mount")
OBSTACLE_SHAPES: tuple[str, ...] = ("box", "capsule", "cylinder", "sphere")


@dataclass(frozen=True)
class Pose:
    """A rigid placement: translation [m] and roll-pitch-yaw (fixed axes x, y, z) [rad]."""

    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous transform of this pose (child frame expressed in the parent)."""
        T = np.eye(4)
        T[:3, :3] = pin.rpy.rpyToMatrix(*self.rpy_rad)
        T[:3, 3] = self.xyz_m
        return T


@dataclass(frozen=True)
class Obstacle:
    """A primitive obstacle fixed in the world.

    Attributes:
        name: Unique name, used in collision reports.
        kind: ``body`` (torso, head, legs), ``furniture`` (bed, wheelchair) or ``mount`` (what the
            robot stands on; the robot's base and shoulder links may touch it).
        shape: ``box``, ``sphere``, ``cylinder`` or ``capsule`` (axis along the local z).
        size_m: Box edge lengths (x, y, z) [m]; zeros for other shapes.
        radius_m: Radius of sphere, cylinder, capsule [m]; 0 for boxes.
        length_m: Length of cylinder or capsule axis (capsule: between cap centres) [m].
        pose: Placement of the shape's centre in the world.
    """

    name: str
    kind: str
    shape: str
    size_m: tuple[float, float, float]
    radius_m: float
    length_m: float
    pose: Pose


@dataclass(frozen=True)
class RobotSpec:
    """The UR5 and its gripper.

    Attributes:
        urdf: ``package:relative/path`` of the robot URDF inside an installed distribution.
        srdf: Same for the SRDF listing the robot's disabled self-collision pairs.
        base: Placement of the robot's ``base_link`` in the world.
        rest_seed_rad: Joint angles (6) [rad] picking the inverse-kinematics branch at rest.
        gripper_length_m: Distance from ``tool0`` along its z axis to the grasp point [m].
        gripper_radius_m: Radius of the gripper's collision cylinder [m].
    """

    urdf: str
    srdf: str
    base: Pose
    rest_seed_rad: tuple[float, ...]
    gripper_length_m: float
    gripper_radius_m: float


@dataclass(frozen=True)
class HumanSpec:
    """The person's arm: a 4-DOF chain with clinical axes.

    The torso frame has x anterior, y to the person's left, z superior; the shoulder joint centre is
    at ``shoulder.xyz_m`` and the torso frame's orientation is ``shoulder.rpy_rad``. At zero angles
    the arm hangs along the body (upper arm and forearm along -z of the torso frame).

    Attributes:
        side: ``left`` or ``right``: which arm is held (mirrors abduction and rotation axes).
        shoulder: World placement of the shoulder joint centre with the torso frame's orientation.
        upper_arm_length_m: Shoulder centre to elbow centre [m].
        forearm_length_m: Elbow centre to wrist centre [m].
        upper_arm_radius_m: Radius of the upper-arm collision capsule [m].
        forearm_radius_m: Radius of the forearm collision capsule [m].
        upper_arm_capsule_start_m: Distance from the shoulder centre to the upper-arm capsule's
            first cap centre [m] (keeps the capsule clear of the torso it is attached to).
        rom_lower_rad: Lower range-of-motion limit per joint (4) [rad], reduced range applied.
        rom_upper_rad: Upper range-of-motion limit per joint (4) [rad], reduced range applied.
        reduced_range_group: Name of the applied reduced-range group, ``""`` for full range.
        rest_rad: Rest pose (4) [rad] (flexion, abduction, external rotation, elbow).
    """

    side: str
    shoulder: Pose
    upper_arm_length_m: float
    forearm_length_m: float
    upper_arm_radius_m: float
    forearm_radius_m: float
    upper_arm_capsule_start_m: float
    rom_lower_rad: tuple[float, ...]
    rom_upper_rad: tuple[float, ...]
    reduced_range_group: str
    rest_rad: tuple[float, ...]


@dataclass(frozen=True)
class GraspSpec:
    """Where and how the gripper holds the forearm.

    Attributes:
        distance_from_elbow_m: Grasp point on the forearm axis, measured from the elbow [m].
        roll_about_forearm_rad: Gripper approach direction rotated about the forearm axis [rad];
            0 approaches from the anterior side of the forearm in the anatomical pose.
    """

    distance_from_elbow_m: float
    roll_about_forearm_rad: float


@dataclass(frozen=True)
class Tolerances:
    """Validity tolerances.

    Attributes:
        contact_pos_m: Largest accepted grasp-frame position error [m].
        contact_rot_rad: Largest accepted grasp-frame orientation error [rad].
        goal_clearance_m: Clearance kept by sampled goals between arm and body/furniture [m].
        max_step_rad: Largest joint change between consecutive waypoints of a returned path [rad].
        collision_margin_m: Bodies nearer than this collide (so touching is a collision) [m].
        gimbal_margin_rad: Near the shoulder's gimbal, flexion and rotation keep the room that
            this much of orientation needs (`toolkit.gimbal`; 0, the default: none) [rad].
    """

    contact_pos_m: float
    contact_rot_rad: float
    goal_clearance_m: float
    max_step_rad: float
    collision_margin_m: float
    gimbal_margin_rad: float = 0.0


@dataclass(frozen=True)
class Scene:
    """A complete planning scene; see the module docstring."""

    name: str
    description: str
    robot: RobotSpec
    human: HumanSpec
    grasp: GraspSpec
    obstacles: tuple[Obstacle, ...]
    tolerances: Tolerances
    source: str
    timing: TimingSpec | None = None
    physics: PhysicsSpec | None = None
    disturbances: DisturbanceSpec | None = None
    execution: ExecutionSpec | None = None

    def obstacle(self, name: str) -> Obstacle:
        """The obstacle called ``name``."""
        for o in self.obstacles:
            if o.name == name:
                return o
        raise SceneError(f"no obstacle named {name!r}", key="obstacles", source=self.source)

    def require(self, *sections: str) -> None:
        """Raise `SceneError` naming the first of ``sections`` (``timing``, ``physics``,
        ``disturbances``, ``execution``) this scene does not have."""
        for name in sections:
            if getattr(self, name) is None:
                raise SceneError(
                    f"missing table [{name}]: this scene cannot be executed without it "
                    "(see urdf/scenes/supine.toml)",
                    key=name,
                    source=self.source,
                )


def _pose(t: Table, xyz_key: str, rpy_key: str) -> Pose:
    xyz = t.vector(xyz_key, 3, -10.0, 10.0)
    rpy = t.vector(rpy_key, 3, -360.0, 360.0)
    return Pose(xyz, tuple(math.radians(v) for v in rpy))  # type: ignore[arg-type]


def _read_robot(t: Table) -> RobotSpec:
    t.expect(
        "urdf",
        "srdf",
        "base_xyz_m",
        "base_rpy_deg",
        "rest_seed_deg",
        "gripper_length_m",
        "gripper_radius_m",
    )
    spec = RobotSpec(
        urdf=t.string("urdf"),
        srdf=t.string("srdf"),
        base=_pose(t, "base_xyz_m", "base_rpy_deg"),
        rest_seed_rad=tuple(math.radians(v) for v in t.vector("rest_seed_deg", 6, -360.0, 360.0)),
        gripper_length_m=t.number("gripper_length_m", 0.02, 0.5),
        gripper_radius_m=t.number("gripper_radius_m", 0.0, 0.2),
    )
    t.done()
    return spec


def _read_human(t: Table) -> HumanSpec:
    t.expect(
        "side",
        "shoulder_xyz_m",
        "torso_rpy_deg",
        "upper_arm_length_m",
        "forearm_length_m",
        "upper_arm_radius_m",
        "forearm_radius_m",
        "upper_arm_capsule_start_m",
        "rom_deg",
        "reduced_range",
        "rest_deg",
    )
    side = t.string("side", ("left", "right"))
    shoulder = _pose(t, "shoulder_xyz_m", "torso_rpy_deg")
    upper = t.number("upper_arm_length_m", 0.1, 0.6)
    fore = t.number("forearm_length_m", 0.1, 0.6)
    r_upper = t.number("upper_arm_radius_m", 0.01, 0.15)
    r_fore = t.number("forearm_radius_m", 0.01, 0.15)
    start = t.number("upper_arm_capsule_start_m", 0.0, upper)
    rom = t.table("rom_deg").expect(*HUMAN_JOINTS)
    lower, upper_lim = [], []
    for j in HUMAN_JOINTS:
        lo, hi = rom.vector(j, 2, -360.0, 360.0)
        if not lo < hi:
            raise rom.error(j, f"lower limit {lo} is not below upper limit {hi}")
        lower.append(lo)
        upper_lim.append(hi)
    rom.done()
    group = ""
    if t.has("reduced_range"):
        red = t.table("reduced_range").expect("group", "take_off_each_end_deg")
        group = red.string("group")
        take = red.table("take_off_each_end_deg").expect(*HUMAN_JOINTS)
        for i, j in enumerate(HUMAN_JOINTS):
            if take.has(j):
                d = take.number(j, 0.0, 180.0)
                if lower[i] + d >= upper_lim[i] - d:
                    raise take.error(j, f"taking {d} deg off each end leaves no range")
                lower[i] += d
                upper_lim[i] -= d
        take.done()
        red.done()
    rest = t.vector("rest_deg", 4, -360.0, 360.0)
    for i, j in enumerate(HUMAN_JOINTS):
        if not lower[i] <= rest[i] <= upper_lim[i]:
            raise t.error(
                "rest_deg", f"{j} = {rest[i]} deg is outside its range [{lower[i]}, {upper_lim[i]}]"
            )
    t.done()
    return HumanSpec(
        side=side,
        shoulder=shoulder,
        upper_arm_length_m=upper,
        forearm_length_m=fore,
        upper_arm_radius_m=r_upper,
        forearm_radius_m=r_fore,
        upper_arm_capsule_start_m=start,
        rom_lower_rad=tuple(math.radians(v) for v in lower),
        rom_upper_rad=tuple(math.radians(v) for v in upper_lim),
        reduced_range_group=group,
        rest_rad=tuple(math.radians(v) for v in rest),
    )


def _read_obstacle(t: Table) -> Obstacle:
    t.expect("name", "kind", "shape", "size_m", "radius_m", "length_m", "xyz_m", "rpy_deg")
    name = t.string("name")
    kind = t.string("kind", OBSTACLE_KINDS)
    shape = t.string("shape", OBSTACLE_SHAPES)
    size: tuple[float, ...] = (0.0, 0.0, 0.0)
    radius = length = 0.0
    if shape == "box":
        size = t.vector("size_m", 3, 1e-3, 10.0)
    else:
        radius = t.number("radius_m", 1e-3, 5.0)
        if shape in ("cylinder", "capsule"):
            length = t.number("length_m", 1e-3, 10.0)
    pose = _pose(t, "xyz_m", "rpy_deg")
    t.done()
    return Obstacle(name, kind, shape, size, radius, length, pose)  # type: ignore[arg-type]


def _read_tolerances(t: Table) -> Tolerances:
    t.expect(
        "contact_pos_m", "contact_rot_rad", "goal_clearance_m", "max_step_rad", "collision_margin_m"
    )
    tol = Tolerances(
        contact_pos_m=t.number("contact_pos_m", 1e-9, 0.1),
        contact_rot_rad=t.number("contact_rot_rad", 1e-9, 1.0),
        goal_clearance_m=t.number("goal_clearance_m", 0.0, 0.5),
        max_step_rad=t.number("max_step_rad", 1e-3, 1.0),
        collision_margin_m=t.number("collision_margin_m", 1e-6, 0.05),
        gimbal_margin_rad=t.number("gimbal_margin_rad", 0.0, 0.1, default=0.0),
    )
    t.done()
    return tol


def parse_scene(text: str, source: str = "<string>") -> Scene:
    """Parse the TOML text of a scene; raises `SceneError` naming the offending key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}", source=source) from exc
    root = Table(data, "", source).expect(
        "name", "description", "robot", "human", "grasp", "obstacles", "tolerances", *SPECS
    )
    name = root.string("name")
    description = root.string("description", default="")
    robot = _read_robot(root.table("robot"))
    human = _read_human(root.table("human"))
    g = root.table("grasp").expect("distance_from_elbow_m", "roll_about_forearm_deg")
    grasp = GraspSpec(
        distance_from_elbow_m=g.number("distance_from_elbow_m", 0.0, human.forearm_length_m),
        roll_about_forearm_rad=math.radians(g.number("roll_about_forearm_deg", -360.0, 360.0)),
    )
    g.done()
    raw_obstacles = root.raw("obstacles")
    if not isinstance(raw_obstacles, list):
        raise SceneError(
            "expected an array of tables [[obstacles]]", key="obstacles", source=source
        )
    obstacles = tuple(
        _read_obstacle(Table(o, f"obstacles[{i}]", source)) for i, o in enumerate(raw_obstacles)
    )
    names = [o.name for o in obstacles]
    if len(set(names)) != len(names):
        raise SceneError(f"obstacle names are not unique: {names}", key="obstacles", source=source)
    tolerances = _read_tolerances(root.table("tolerances"))
    optional = {k: read_fields(root.table(k), spec) for k, spec in SPECS.items() if root.has(k)}
    root.done()
    return Scene(name, description, robot, human, grasp, obstacles, tolerances, source, **optional)


def builtin_scene_path(name: str) -> Path:
    """Path of a built-in scene file shipped in ``urdf/scenes``."""
    return Path(str(resources.files("urdf.scenes").joinpath(f"{name}.toml")))


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a built-in scene by name (``"supine"``, ``"seated"``) or a scene TOML file by path."""
    text_name = str(name_or_path)
    if text_name in BUILTIN_SCENES:
        path = builtin_scene_path(text_name)
    else:
        path = Path(text_name)
        if path.suffix != ".toml" and not path.exists():
            raise UnknownNameError("scene", text_name, BUILTIN_SCENES)
    expected = "expected a TOML scene file like urdf/scenes/supine.toml"
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise SceneError("no such scene file", source=str(path)) from exc
    except IsADirectoryError as exc:
        raise SceneError(f"is a directory; {expected}", source=str(path)) from exc
    except OSError as exc:
        raise SceneError(f"cannot read: {exc.strerror or exc}", source=str(path)) from exc
    kind = file_kind(data[:HEAD_BYTES])
    if not kind.endswith("text"):
        raise SceneError(f"not a scene file: it is {kind}; {expected}", source=str(path))
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(
            f"not a scene file: byte {exc.start} is not UTF-8 text; {expected}", source=str(path)
        ) from exc
    return parse_scene(text, source=str(path))
