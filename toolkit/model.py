"""`CoupledModel`: one Pinocchio model of the UR5 and the person's arm, placed in a scene.

The state is ``x = [q_R (6, UR5 joint order), q_H (4: flexion, abduction, external rotation,
elbow)]`` [rad]. The model is built from the same URDF text that `export_urdf` writes, so the
exported file and the internal model cannot drift apart. Collision geometry: the UR5's meshes from
example-robot-data, a cylinder for the gripper, coal capsules for the arm, and the scene's primitive
obstacles (body and furniture).
"""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, cached_property
from pathlib import Path
from xml.sax.saxutils import quoteattr

import coal
import numpy as np
import pinocchio as pin

from toolkit.errors import OutputPathError, SceneError, StateError
from toolkit.geometry.collision_set import CollisionSet
from toolkit.geometry.tree import KinematicTree
from toolkit.human_arm import (
    GRASP_HUMAN_FRAME,
    HUMAN_FOREARM_LINK,
    HUMAN_JOINT_NAMES,
    arm_capsules,
    capsule_collision_xml,
    human_arm_elements,
    origin_xml,
)
from toolkit.limits import first_joint_outside
from toolkit.scene import Obstacle, Scene

LIMIT_SLACK_RAD = 1e-9  # a state at most this far past a limit counts as inside (rounding) [rad]
ROBOT_JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
JOINT_NAMES: tuple[str, ...] = ROBOT_JOINT_NAMES + HUMAN_JOINT_NAMES
GRASP_ROBOT_FRAME = "grasp_robot"
GRIPPER_LINK = "robot_gripper"
ROBOT_TOOL_FRAME = "tool0"
ROBOT_LINKS: tuple[str, ...] = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
    GRIPPER_LINK,
)
GRIPPER_SELF_EXCLUDED: tuple[str, ...] = ("wrist_1_link", "wrist_2_link", "wrist_3_link")
MOUNT_EXCLUDED: tuple[str, ...] = ("base_link", "shoulder_link")
GRIPPER_CLEARANCE_M = 0.005  # gap between the gripper cylinder's end and the forearm surface [m]


@dataclass(frozen=True)
class RobotResources:
    """Where the robot's files are on this machine."""

    urdf_path: Path
    srdf_path: Path
    package_dir: Path  # directory that resolves ``package://`` URIs


def _locate(resource: str, key: str) -> tuple[Path, Path]:
    """Resolve ``distribution:relative/path`` to a file of that installed distribution."""
    dist_name, sep, rel = resource.partition(":")
    if not sep or not rel:
        raise SceneError(f"expected 'distribution:relative/path', got {resource!r}", key=key)
    try:
        dist = importlib.metadata.distribution(dist_name)
    except importlib.metadata.PackageNotFoundError as exc:
        raise SceneError(f"distribution {dist_name!r} is not installed", key=key) from exc
    for f in dist.files or ():
        s = str(f)
        if s.endswith(f"share/{dist_name}/{rel}"):
            path = Path(str(dist.locate_file(f)))
            share = path.parents[len(Path(rel).parts)]  # .../share, holding <dist_name>/
            return path, share
    raise SceneError(f"{rel!r} is not a file of distribution {dist_name!r}", key=key)


# coal's loader that keeps each mesh file's BVH after its first load (reloaded if the file
# changes): every model of a process shares the robot's meshes, which are never modified, and a
# model's geometry is built in about 1 ms instead of about 20
_MESH_LOADER = coal.CachedMeshLoader()


def collision_geometry(model: pin.Model, urdf_text: str, res: RobotResources) -> pin.GeometryModel:
    """The collision geometry a URDF declares for ``model``, its meshes loaded once per process."""
    return pin.buildGeomFromUrdfString(
        model,
        urdf_text,
        pin.COLLISION,
        package_dirs=[str(res.package_dir)],
        mesh_loader=_MESH_LOADER,
    )


@cache
def robot_resources(urdf: str, srdf: str) -> RobotResources:
    """Locate the robot URDF and SRDF of a scene through the installed package."""
    urdf_path, package_dir = _locate(urdf, "robot.urdf")
    srdf_path, _ = _locate(srdf, "robot.srdf")
    for path, key in ((urdf_path, "robot.urdf"), (srdf_path, "robot.srdf")):
        _check_robot_xml(path, key)
    return RobotResources(urdf_path, srdf_path, package_dir)


def _check_robot_xml(path: Path, key: str) -> None:
    """Raise `SceneError` naming ``path`` unless it is an XML file whose root is ``<robot>`` (a
    truncated or garbled URDF or SRDF, instead of a parser's message without the file)."""
    kind = key.rsplit(".", 1)[-1].upper()
    try:
        root = ET.parse(path).getroot()
    except OSError as exc:
        raise SceneError(f"{path}: cannot read the {kind}: {exc.strerror or exc}", key=key) from exc
    except ET.ParseError as exc:
        raise SceneError(
            f"{path}: not a readable {kind}: truncated or garbled XML ({exc})", key=key
        ) from exc
    if root.tag != "robot":
        raise SceneError(f"{path}: not a {kind}: its root element is <{root.tag}>", key=key)


def _obstacle_collision_xml(o: Obstacle) -> str:
    if o.shape == "box":
        geom = f'<box size="{o.size_m[0]!r} {o.size_m[1]!r} {o.size_m[2]!r}"/>'
    elif o.shape == "sphere":
        geom = f'<sphere radius="{o.radius_m!r}"/>'
    elif o.shape == "cylinder":
        geom = f'<cylinder radius="{o.radius_m!r}" length="{o.length_m!r}"/>'
    else:
        from toolkit.human_arm import CapsuleSpec

        cap = CapsuleSpec("", o.radius_m, -0.5 * o.length_m, 0.5 * o.length_m)
        return capsule_collision_xml(cap)
    return f"<collision>{origin_xml(np.eye(4))}<geometry>{geom}</geometry></collision>"


def obstacle_link(o: Obstacle) -> str:
    """Name of the URDF link that carries obstacle ``o``."""
    return f"obstacle_{o.name}"


def rename_meshes(
    robot: ET.Element, res: RobotResources, mesh_filename: Callable[[Path], str] | None
) -> None:
    """Rewrite the mesh filenames of ``robot`` (the parsed URDF of ``res``) in place: each one
    becomes ``mesh_filename`` of its path on this machine (None leaves them as they are)."""
    if mesh_filename is None:
        return
    for mesh in robot.iter("mesh"):
        fn = mesh.get("filename", "")
        for scheme, root in (("package://", res.package_dir), ("file://", Path("/"))):
            if fn.startswith(scheme):
                fn = str(root / fn[len(scheme) :])
        mesh.set("filename", mesh_filename(res.urdf_path.parent / fn))  # relative: to the URDF


def system_urdf(scene: Scene, mesh_filename: Callable[[Path], str] | None = None) -> str:
    """URDF text of the whole system: UR5 + gripper + arm + obstacles, in the scene's world frame.

    Args:
        scene: The scene to place.
        mesh_filename: Called with the path on this machine of each of the robot's meshes, returns
            the filename to write for it. None keeps the robot URDF's own filenames
            (``package://`` URIs, resolved with `RobotResources.package_dir`).
    """
    res = robot_resources(scene.robot.urdf, scene.robot.srdf)
    robot = ET.parse(res.urdf_path).getroot()
    for el in list(robot):
        if (
            (el.tag == "link" and el.get("name") == "world")
            or (
                el.tag == "joint"
                and el.find("parent") is not None
                and el.find("parent").get("link") == "world"
            )
            or el.tag not in ("link", "joint")
        ):
            robot.remove(el)
    rename_meshes(robot, res, mesh_filename)
    robot_xml = [ET.tostring(el, encoding="unicode") for el in robot]
    g = scene.robot
    cyl_len = g.gripper_length_m - scene.human.forearm_radius_m - GRIPPER_CLEARANCE_M
    if cyl_len <= 0:
        raise SceneError("gripper is shorter than the forearm radius", key="robot.gripper_length_m")
    cyl = np.eye(4)
    cyl[2, 3] = 0.5 * cyl_len
    grasp = np.eye(4)
    grasp[2, 3] = g.gripper_length_m
    inertial = (
        '<inertial><mass value="0.001"/><origin xyz="0 0 0"/>'
        '<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>'
    )
    parts = [
        '<link name="world"/>',
        f'<joint name="robot_base_joint" type="fixed"><parent link="world"/>'
        f'<child link="base_link"/>{origin_xml(g.base.matrix())}</joint>',
        *robot_xml,
        f'<link name="{GRIPPER_LINK}">{inertial}<collision>{origin_xml(cyl)}<geometry>'
        f'<cylinder radius="{g.gripper_radius_m!r}" length="{cyl_len!r}"/></geometry></collision>'
        f"</link>",
        f'<joint name="robot_gripper_joint" type="fixed"><parent link="{ROBOT_TOOL_FRAME}"/>'
        f'<child link="{GRIPPER_LINK}"/>{origin_xml(np.eye(4))}</joint>',
        f'<link name="{GRASP_ROBOT_FRAME}"/>',
        f'<joint name="grasp_robot_joint" type="fixed"><parent link="{ROBOT_TOOL_FRAME}"/>'
        f'<child link="{GRASP_ROBOT_FRAME}"/>{origin_xml(grasp)}</joint>',
        *human_arm_elements(scene.human, scene.grasp, "world"),
    ]
    for o in scene.obstacles:
        link = obstacle_link(o)
        parts.append(f"<link name={quoteattr(link)}>{_obstacle_collision_xml(o)}</link>")
        parts.append(
            f'<joint name={quoteattr(link + "_joint")} type="fixed"><parent link="world"/>'
            f"<child link={quoteattr(link)}/>{origin_xml(o.pose.matrix())}</joint>"
        )
    body = "\n  ".join(parts)
    name = quoteattr("m4c_" + scene.name)
    return f'<?xml version="1.0"?>\n<robot name={name}>\n  {body}\n</robot>\n'


def export_urdf(scene: Scene, path: str | Path, mesh_dir: str | Path | None = None) -> Path:
    """Write the system URDF to ``path`` and return the path.

    Args:
        scene: The scene to place.
        path: The URDF file to write.
        mesh_dir: None: the robot's meshes are named by absolute paths on this machine. Else they
            are copied into ``mesh_dir`` (at their paths under the robot's package directory) and
            named by paths relative to the URDF's directory, so that the URDF and ``mesh_dir``
            can move together to another machine. Relative mesh paths resolve against the URDF's
            directory in MuJoCo and against ``package_dirs`` in Pinocchio (pass that directory).

    Raises:
        OutputPathError: ``mesh_dir`` is a file, its parent directory is missing, or a mesh
            cannot be written there.
        SceneError: a mesh the robot URDF names is missing.
    """
    path = Path(path)
    if mesh_dir is None:
        path.write_text(system_urdf(scene, lambda src: str(src.resolve())), encoding="utf-8")
        return path
    res = robot_resources(scene.robot.urdf, scene.robot.srdf)
    out = Path(mesh_dir)
    if out.exists() and not out.is_dir():
        raise OutputPathError("is a file, expected a directory", str(out), "--mesh-dir")
    if not out.parent.is_dir():
        raise OutputPathError(f"directory {out.parent} does not exist", str(out), "--mesh-dir")
    base = path.resolve().parent

    def copy(src: Path) -> str:
        src = src.resolve()
        if not src.is_file():
            raise SceneError(f"mesh {src} does not exist", key="robot.urdf")
        pkg = res.package_dir.resolve()
        rel = src.relative_to(pkg) if src.is_relative_to(pkg) else src.name
        dst = out / rel
        try:
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
        except OSError as exc:
            raise OutputPathError(
                f"cannot write {dst}: {exc.strerror}", str(out), "--mesh-dir"
            ) from exc
        return Path(os.path.relpath(dst.resolve(), base)).as_posix()

    path.write_text(system_urdf(scene, copy), encoding="utf-8")
    return path


@dataclass(frozen=True)
class CollisionPair:
    """A checked pair of collision objects, named by owner (link or obstacle)."""

    first: str
    second: str

    def __str__(self) -> str:
        return f"{self.first}--{self.second}"


class CoupledModel:
    """Both chains in one Pinocchio model, with coal collision geometry and collision pairs.

    Attributes:
        scene: The scene this model was built for.
        model, data: Pinocchio kinematic model and data.
        geom_model, geom_data: coal collision geometry and its data.
        x_lower, x_upper: Joint limits of the 10-D state [rad] (human limits = range of motion).
        pairs: The checked collision pairs, in ``geom_model.collisionPairs`` order.
        audited_pairs: Indices into ``pairs`` of the robot self-pairs the SRDF disables but that
            are checked because their links are not adjacent (forearm and wrist among them).
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        res = robot_resources(scene.robot.urdf, scene.robot.srdf)
        self.urdf_text = system_urdf(scene)
        self.model = pin.buildModelFromXML(self.urdf_text)
        self.data = self.model.createData()
        self._q_index = np.array(
            [self.model.joints[self.model.getJointId(n)].idx_q for n in JOINT_NAMES]
        )
        if self.model.nq != len(JOINT_NAMES):
            raise SceneError(f"system model has nq={self.model.nq}, expected {len(JOINT_NAMES)}")
        self.x_lower = self.model.lowerPositionLimit[self._q_index].copy()
        self.x_upper = self.model.upperPositionLimit[self._q_index].copy()
        self.frame_grasp_robot = self.model.getFrameId(GRASP_ROBOT_FRAME)
        self.frame_grasp_human = self.model.getFrameId(GRASP_HUMAN_FRAME)
        self.frame_tool = self.model.getFrameId(ROBOT_TOOL_FRAME)
        self.frame_human_base = self.model.getFrameId("human_torso")
        self._build_geometry(scene, res)

    # -- state handling -----------------------------------------------------------------------
    def q_from_x(self, x: np.ndarray) -> np.ndarray:
        """Pinocchio configuration of a state."""
        q = np.empty(self.model.nq)
        q[self._q_index] = x
        return q

    def x_from_q(self, q: np.ndarray) -> np.ndarray:
        """State of a Pinocchio configuration."""
        return np.asarray(q)[self._q_index].copy()

    @property
    def q_index(self) -> np.ndarray:
        """Position of each state coordinate in Pinocchio's configuration vector."""
        return self._q_index.copy()

    @cached_property
    def tree(self) -> KinematicTree:
        """The kinematic tree every geometry backend walks (extracted once)."""
        return KinematicTree.from_pinocchio(self.model, self._q_index, self.x_lower, self.x_upper)

    @cached_property
    def collision_set(self) -> CollisionSet:
        """The collision bodies and pairs every geometry backend measures (extracted once)."""
        return CollisionSet.from_geometry(
            self.geom_model, self.owners, self.moving_links, self.pairs
        )

    @property
    def moving_links(self) -> tuple[str, ...]:
        """Owners of the collision bodies that move with the state (the robot's and the arm's
        links); every other owner is an obstacle of the scene."""
        owners = set(self.owners.values())
        return tuple(sorted(n for n in owners if n in ROBOT_LINKS or n.startswith("human_")))

    @property
    def v_index(self) -> np.ndarray:
        """Column of each state coordinate in Pinocchio's velocity space (all joints are 1-DOF)."""
        return np.array([self.model.joints[self.model.getJointId(n)].idx_v for n in JOINT_NAMES])

    def check_state(self, x: object, name: str = "x", limits: bool = True) -> np.ndarray:
        """Validate a state at the boundary: shape (10,), finite, and (optionally) within limits."""
        try:
            arr = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as exc:
            raise StateError(f"not a numeric vector: {exc}", name) from exc
        if arr.shape != (len(JOINT_NAMES),):
            raise StateError(f"expected shape ({len(JOINT_NAMES)},), got {arr.shape}", name)
        if not np.all(np.isfinite(arr)):
            raise StateError("holds NaN or infinite values", name)
        if limits:
            i = first_joint_outside(arr, self.x_lower, self.x_upper, LIMIT_SLACK_RAD)
            if i >= 0:
                raise StateError(
                    f"{JOINT_NAMES[i]} = {arr[i]:.4f} rad is outside "
                    f"[{self.x_lower[i]:.4f}, {self.x_upper[i]:.4f}]",
                    name,
                )
        return arr

    # -- kinematics -----------------------------------------------------------------------------
    def forward(self, x: np.ndarray) -> None:
        """Run forward kinematics and frame placements for state ``x`` (fills ``data``)."""
        pin.framesForwardKinematics(self.model, self.data, self.q_from_x(x))

    def transform_grasp_robot_to_world(self, x: np.ndarray) -> pin.SE3:
        """World pose of the ``grasp_robot`` frame."""
        self.forward(x)
        return pin.SE3(self.data.oMf[self.frame_grasp_robot])

    def transform_grasp_human_to_world(self, x: np.ndarray) -> pin.SE3:
        """World pose of the ``grasp_human`` frame."""
        self.forward(x)
        return pin.SE3(self.data.oMf[self.frame_grasp_human])

    # -- collision geometry ---------------------------------------------------------------------
    def _build_geometry(self, scene: Scene, res: RobotResources) -> None:
        gm = collision_geometry(self.model, self.urdf_text, res)
        owner: dict[int, str] = {}
        keep = pin.GeometryModel()
        capsules = {obstacle_link(o): o for o in scene.obstacles if o.shape == "capsule"}
        for obj in gm.geometryObjects:
            link = self.model.frames[obj.parentFrame].name
            if link.startswith("human_") or link == "ee_link" or link in capsules:
                # the arm and capsule obstacles get exact coal capsules below (URDF writes them
                # as a cylinder and two spheres); ee_link's 1 cm box is dropped
                continue
            gid = keep.addGeometryObject(obj)
            owner[gid] = link
        for link, o in capsules.items():
            fid = self.model.getFrameId(link)
            frame = self.model.frames[fid]
            obj = pin.GeometryObject(
                f"{link}_capsule",
                frame.parentJoint,
                fid,
                frame.placement,
                coal.Capsule(o.radius_m, o.length_m),
            )
            owner[keep.addGeometryObject(obj)] = link
        for cap in arm_capsules(scene.human):
            fid = self.model.getFrameId(cap.link)
            frame = self.model.frames[fid]
            placement = frame.placement * pin.SE3(cap.placement_in_link())
            obj = pin.GeometryObject(
                f"{cap.link}_capsule",
                frame.parentJoint,
                fid,
                placement,
                coal.Capsule(cap.radius_m, cap.length_m),
            )
            owner[keep.addGeometryObject(obj)] = cap.link
        obstacle_of_link = {obstacle_link(o): o for o in scene.obstacles}
        owner = {
            gid: (obstacle_of_link[name].name if name in obstacle_of_link else name)
            for gid, name in owner.items()
        }
        kind = {o.name: o.kind for o in scene.obstacles}
        # robot self-pairs the SRDF (or our gripper list) disables stay unchecked only where the
        # links are adjacent: on the contact manifold the wrist folds back onto the forearm far
        # more often than in the random samples such lists are made from
        candidates = [
            (el.get("link1"), el.get("link2"))
            for el in ET.parse(res.srdf_path).getroot().iter("disable_collisions")
        ] + [(GRIPPER_LINK, link) for link in GRIPPER_SELF_EXCLUDED]
        disabled = {frozenset(p) for p in candidates if self._adjacent(*p)}
        audited = {frozenset(p) for p in candidates} - disabled
        disabled.add(frozenset((GRIPPER_LINK, HUMAN_FOREARM_LINK)))  # the grasp itself

        def checked(a: str, b: str) -> bool:
            if a == b or frozenset((a, b)) in disabled:
                return False
            robot_a, robot_b = a in ROBOT_LINKS, b in ROBOT_LINKS
            human_a, human_b = a.startswith("human_"), b.startswith("human_")
            obst_a, obst_b = a in kind, b in kind
            if (human_a and human_b) or (obst_a and obst_b):
                return False
            for r, o in ((a, b), (b, a)):
                if r in MOUNT_EXCLUDED and kind.get(o) == "mount":
                    return False
            return robot_a or robot_b or human_a or human_b

        self.owners = owner
        ids = sorted(owner)
        self.pairs: list[CollisionPair] = []
        for i, a in enumerate(ids):
            for b in ids[i + 1 :]:
                if checked(owner[a], owner[b]):
                    keep.addCollisionPair(pin.CollisionPair(a, b))
                    self.pairs.append(CollisionPair(owner[a], owner[b]))
        self.audited_pairs = np.array(
            [k for k, p in enumerate(self.pairs) if frozenset((p.first, p.second)) in audited],
            dtype=int,
        )
        self.geom_model = keep
        self.geom_data = pin.GeometryData(keep)
        for request in self.geom_data.collisionRequests:  # touching is colliding
            request.security_margin = scene.tolerances.collision_margin_m
        human_ids = {g for g, n in owner.items() if n.startswith("human_")}
        self.human_environment_pairs = np.array(
            [
                k
                for k, cp in enumerate(keep.collisionPairs)
                if (cp.first in human_ids) != (cp.second in human_ids)
                and (owner[cp.first] in kind or owner[cp.second] in kind)
            ],
            dtype=int,
        )

    def _adjacent(self, a: str, b: str) -> bool:
        """Whether two links hang on the same joint or on a joint and its parent."""
        ja, jb = (self.model.frames[self.model.getFrameId(n)].parentJoint for n in (a, b))
        return ja == jb or self.model.parents[ja] == jb or self.model.parents[jb] == ja

    def first_collision(self, x: np.ndarray) -> CollisionPair | None:
        """The first colliding pair at state ``x`` (nearer than the scene's collision margin,
        touching included), or None when collision-free."""
        q = self.q_from_x(x)
        if not pin.computeCollisions(
            self.model, self.data, self.geom_model, self.geom_data, q, True
        ):
            return None
        for k, result in enumerate(self.geom_data.collisionResults):
            if result.isCollision():
                return self.pairs[k]
        return None  # pragma: no cover - computeCollisions said yes

    def colliding_pairs(self, x: np.ndarray) -> np.ndarray:
        """Indices into ``pairs`` of every pair colliding at state ``x`` (as `first_collision`
        judges), in order."""
        q = self.q_from_x(x)
        pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, q, False)
        hits = [k for k, r in enumerate(self.geom_data.collisionResults) if r.isCollision()]
        return np.array(hits, dtype=int)

    def distances(self, x: np.ndarray, pair_indices: np.ndarray | None = None) -> np.ndarray:
        """Signed minimum distance of each pair (all pairs, or ``pair_indices``) [m]."""
        q = self.q_from_x(x)
        pin.updateGeometryPlacements(self.model, self.data, self.geom_model, self.geom_data, q)
        idx = range(len(self.pairs)) if pair_indices is None else pair_indices
        return np.array(
            [pin.computeDistance(self.geom_model, self.geom_data, int(k)).min_distance for k in idx]
        )

    def min_distance(self, x: np.ndarray) -> tuple[float, CollisionPair]:
        """Smallest signed distance over all checked pairs [m], and that pair."""
        d = self.distances(x)
        k = int(np.argmin(d))
        return float(d[k]), self.pairs[k]

    def human_clearance(self, x: np.ndarray) -> float:
        """Smallest distance between the arm's capsules and the scene's obstacles [m] (body,
        furniture and the robot's mount)."""
        return float(self.distances(x, self.human_environment_pairs).min())
