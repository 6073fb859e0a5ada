"""The wiping robot: the scene's UR5 on a pedestal of its own, a plate with a cloth pad on its
flange, its poses on the skin by closed-form IK, and its collisions.

`WiperModel` builds a Pinocchio model and coal geometry of the wiper in the world frame (links
and joints named ``wiper_...``): the robot's own collision meshes, a rod from the flange to the
plate, the plate and the pad. The ``wiper_pad`` frame sits on the pad's face, its z axis out of
the face (into the skin when wiping). `WiperModel.poses_on` solves the wiper for the pad on a
skin target, its face on the skin and its z axis along the inward normal, over rolls about the
normal; `WiperModel.collisions` checks a wiper state against itself (its parts two joints or
more apart) and against the scene at a state of the holder and the arm: the wiper's links, rod
and plate against everything (the scene's obstacles, the holder robot and its gripper, the
arm), the pad against everything but the arm's skin, where it is meant to be.
"""

from __future__ import annotations

import math
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from toolkit.bathing.task import BathingTask
from toolkit.errors import SceneError
from toolkit.geometry.numpy_kinematics import TreeKinematics
from toolkit.geometry.tree import KinematicTree
from toolkit.human_arm import origin_xml
from toolkit.model import (
    ROBOT_TOOL_FRAME,
    CoupledModel,
    collision_geometry,
    rename_meshes,
    robot_resources,
)
from toolkit.robot_ik import RobotIK
from toolkit.scene import Scene

PREFIX = "wiper_"
PAD_FRAME = "wiper_pad"
ROD_RADIUS_M = 0.01  # the rod from the flange to the plate [m]
TOOL_PARTS = ("rod", "plate", "pad_link")  # the tool's parts, after the robot's links


@dataclass(frozen=True)
class WiperCollision:
    """A wiper part in collision: its name and the scene's object (as `CoupledModel.owners`)."""

    part: str
    other: str


@dataclass(frozen=True)
class SceneAt:
    """The scene's collision objects placed at one holder-and-arm state (`WiperModel.scene_at`).

    Attributes:
        geometries, transforms, owners: Per object: its coal geometry, world placement and
            owner (as `toolkit.model.CoupledModel.owners`).
        centres_m, radii_m: Per object, its bounding sphere's world centre (K, 3) and radius
            (K,) [m].
        skin: Per object, whether it is the arm's (K,).
        box_columns: Which objects are boxes (B,), with their world rotations (B, 3, 3),
            centres (B, 3) [m] and half sides (B, 3) [m]: a bounding sphere is tested against
            the box itself (a bed's bounding sphere holds most of the room).
        capsule_columns: Which objects are capsules (C,), with their axes' world end points
            (C, 2, 3) [m] and radii (C,) [m]: tested the same way.
    """

    geometries: list
    transforms: list
    owners: list[str]
    centres_m: np.ndarray
    radii_m: np.ndarray
    skin: np.ndarray
    box_columns: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=int))
    box_rotations: np.ndarray = field(default_factory=lambda: np.empty((0, 3, 3)))
    box_centres_m: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    box_half_m: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    capsule_columns: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=int))
    capsule_ends_m: np.ndarray = field(default_factory=lambda: np.empty((0, 2, 3)))
    capsule_radii_m: np.ndarray = field(default_factory=lambda: np.empty(0))


def _centre(obj: pin.GeometryObject, placement: pin.SE3) -> np.ndarray:
    """The world centre of ``obj``'s bounding sphere (its local box's centre) [m]."""
    return placement.act(np.asarray(obj.geometry.aabb_center))


def _bound(geometry: pin.GeometryModel) -> None:
    """Compute every object's local bounding box (and so its bounding sphere)."""
    for obj in geometry.geometryObjects:
        obj.geometry.computeLocalAABB()


def _box_xml(size: tuple[float, float, float], z_m: float) -> str:
    T = np.eye(4)
    T[2, 3] = z_m
    dims = " ".join(repr(float(v)) for v in size)
    return f"<collision>{origin_xml(T)}<geometry><box size={dims!r}/></geometry></collision>"


def wiper_urdf(
    scene: Scene, task: BathingTask, mesh_filename: Callable[[Path], str] | None = None
) -> str:
    """URDF text of the wiper in the world frame: the scene's robot renamed ``wiper_...`` on
    the task's base, with its tool; ``mesh_filename`` as `toolkit.model.system_urdf` takes it
    (None: ``package://`` meshes, as the robot's URDF has them)."""
    res = robot_resources(scene.robot.urdf, scene.robot.srdf)
    robot = ET.parse(res.urdf_path).getroot()
    rename_meshes(robot, res, mesh_filename)
    keep = []
    for el in list(robot):
        if el.tag not in ("link", "joint") or (el.tag == "link" and el.get("name") == "world"):
            continue
        if el.tag == "joint" and el.find("parent").get("link") == "world":
            continue
        el = ET.fromstring(ET.tostring(el))
        el.set("name", PREFIX + el.get("name"))
        for tag in ("parent", "child"):
            sub = el.find(tag)
            if sub is not None:
                sub.set("link", PREFIX + sub.get("link"))
        keep.append(ET.tostring(el, encoding="unicode"))
    tool = task.tool
    base = np.eye(4)
    base[:3, :3] = pin.rpy.rpyToMatrix(*task.wiper.base_rpy_rad)
    base[:3, 3] = task.wiper.base_xyz_m
    plate_z = tool.flange_to_pad_m - tool.pad_thickness_m - 0.5 * tool.plate_thickness_m
    rod_length = tool.flange_to_pad_m - tool.pad_thickness_m - tool.plate_thickness_m
    rod = np.eye(4)
    rod[2, 3] = 0.5 * rod_length
    pad = np.eye(4)
    pad[2, 3] = tool.flange_to_pad_m
    size = (tool.plate_length_m, tool.plate_width_m)
    pad_z = tool.flange_to_pad_m - 0.5 * tool.pad_thickness_m
    inertial = (
        '<inertial><mass value="0.001"/><origin xyz="0 0 0"/>'
        '<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>'
    )
    parts = [
        '<robot name="wiper">',
        '<link name="world"/>',
        f'<joint name="wiper_base_joint" type="fixed"><parent link="world"/>'
        f'<child link="{PREFIX}base_link"/>{origin_xml(base)}</joint>',
        *keep,
        f'<link name="{PREFIX}rod">{inertial}<collision>{origin_xml(rod)}<geometry>'
        f'<cylinder radius="{ROD_RADIUS_M!r}" length="{rod_length!r}"/></geometry></collision>'
        "</link>",
        f'<joint name="wiper_rod_joint" type="fixed"><parent link="{PREFIX}{ROBOT_TOOL_FRAME}"/>'
        f'<child link="{PREFIX}rod"/>{origin_xml(np.eye(4))}</joint>',
        f'<link name="{PREFIX}plate">{inertial}'
        f"{_box_xml((*size, tool.plate_thickness_m), plate_z)}</link>",
        f'<joint name="wiper_plate_joint" type="fixed"><parent link="{PREFIX}{ROBOT_TOOL_FRAME}"/>'
        f'<child link="{PREFIX}plate"/>{origin_xml(np.eye(4))}</joint>',
        f'<link name="{PREFIX}pad_link">{inertial}'
        f"{_box_xml((*size, tool.pad_thickness_m), pad_z)}"
        "</link>",
        f'<joint name="wiper_pad_link_joint" type="fixed">'
        f'<parent link="{PREFIX}{ROBOT_TOOL_FRAME}"/><child link="{PREFIX}pad_link"/>'
        f"{origin_xml(np.eye(4))}</joint>",
        f'<link name="{PAD_FRAME}"/>',
        f'<joint name="wiper_pad_joint" type="fixed"><parent link="{PREFIX}{ROBOT_TOOL_FRAME}"/>'
        f'<child link="{PAD_FRAME}"/>{origin_xml(pad)}</joint>',
        "</robot>",
    ]
    return "\n".join(parts)


def _cross_rows(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``u x v`` row by row (n, 3), written out (numpy's cross costs more than the rest here)."""
    return np.stack(
        (
            u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
            u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
            u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0],
        ),
        axis=1,
    )


def pad_frames(points_m: np.ndarray, normals: np.ndarray, along: np.ndarray) -> np.ndarray:
    """4x4 world poses (n, 4, 4) of the pad's face on each of ``points_m`` (n, 3) [m]: its z
    axis along ``-normals`` (the skin's outward normals), its x axis along ``along`` (made
    normal to z)."""
    z = -np.asarray(normals, dtype=float)
    z = z / np.sqrt((z * z).sum(axis=1))[:, None]
    along = np.asarray(along, dtype=float)
    x = along - (along * z).sum(axis=1)[:, None] * z
    x = x / np.sqrt((x * x).sum(axis=1))[:, None]
    T = np.zeros((len(z), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, _cross_rows(z, x), z
    T[:, :3, 3] = points_m
    T[:, 3, 3] = 1.0
    return T


def pad_frame(point_m: np.ndarray, normal: np.ndarray, along: np.ndarray) -> np.ndarray:
    """4x4 world pose of the pad's face on ``point_m`` [m]: its z axis along ``-normal`` (the
    skin's outward normal), its x axis along ``along`` (made normal to z)."""
    rows = (np.asarray(v, dtype=float)[None] for v in (point_m, normal, along))
    return pad_frames(*rows)[0]


_FIRST_BATCH = 8  # states `WiperModel.leading_free` checks in its first batch
# kept beyond the margin by the bounding stage's box and capsule tests [m]: coal's GJK decides a
# contact to about 1e-6 m, so a pair that close to the margin goes on to coal
_SHAPE_SLACK_M = 1e-5


class WiperModel:
    """The wiper of ``task`` in ``scene``: kinematics, IK for pad poses, collisions.

    Args:
        scene: The scene (its robot model is the wiper's).
        task: The bathing task (the wiper's base and tool).
    """

    def __init__(self, scene: Scene, task: BathingTask) -> None:
        res = robot_resources(scene.robot.urdf, scene.robot.srdf)
        self.urdf_text = wiper_urdf(scene, task)
        self.model = pin.buildModelFromXML(self.urdf_text)
        self.data = self.model.createData()
        self.geometry = collision_geometry(self.model, self.urdf_text, res)
        self.geometry_data = pin.GeometryData(self.geometry)
        _bound(self.geometry)
        # the scene models whose objects are bounded (held weakly: a freed model's id can be
        # a new model's)
        self._bounded: weakref.WeakSet[CoupledModel] = weakref.WeakSet()
        self.parts = [
            self.model.frames[o.parentFrame].name.removeprefix(PREFIX)
            for o in self.geometry.geometryObjects
        ]
        joints = [o.parentJoint for o in self.geometry.geometryObjects]
        # its own parts that can meet: two joints apart or more along the chain (a link and the
        # next one share a joint's axis and always touch there)
        self.self_pairs = [
            (a, b)
            for a in range(len(joints))
            for b in range(a + 1, len(joints))
            if abs(joints[a] - joints[b]) >= 2
        ]
        objects = self.geometry.geometryObjects
        # the kinematics of `object_poses`: the model's joints, each object's joint and
        # placement on it
        self._kinematics = TreeKinematics(
            KinematicTree.from_pinocchio(
                self.model,
                np.arange(self.model.nq),
                self.model.lowerPositionLimit,
                self.model.upperPositionLimit,
            )
        )
        self._object_joint = np.array([o.parentJoint for o in objects], dtype=int)
        self._object_rotation = np.array([o.placement.rotation for o in objects])
        self._object_translation = np.array([o.placement.translation for o in objects])
        self._geometries = [o.geometry for o in objects]
        self._face = [p in ("plate", "pad_link") for p in self.parts]  # the tool's face
        self._requests: dict[float, coal.CollisionRequest] = {}
        self._touching, self._result = coal.CollisionRequest(), coal.CollisionResult()
        self._local_centres = np.array([np.asarray(o.geometry.aabb_center) for o in objects])
        self._radii = np.array([o.geometry.aabb_radius for o in objects])
        # the self pairs as arrays, for their bounding spheres all at once
        pairs = np.array(self.self_pairs, dtype=int).reshape(-1, 2)
        self._pair_a, self._pair_b = pairs[:, 0], pairs[:, 1]
        self._pair_tool = np.array(
            [self.parts[a] in TOOL_PARTS or self.parts[b] in TOOL_PARTS for a, b in pairs], bool
        )
        self._pair_radii = self._radii[self._pair_a] + self._radii[self._pair_b]
        self._pad = self.parts.index("pad_link")
        self.frame_pad = self.model.getFrameId(PAD_FRAME)
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.rest = np.array(task.wiper.rest_rad)
        self.clearance_m = task.wiper.clearance_m
        if np.any(self.rest < self.lower) or np.any(self.rest > self.upper):
            raise SceneError("outside the robot's joint limits", key="wiper.rest_deg")
        q0 = np.zeros(self.model.nq)
        pin.framesForwardKinematics(self.model, self.data, q0)
        T_world_base = self.data.oMf[self.model.getFrameId(PREFIX + "base_link")].homogeneous
        T_world_pad = self.data.oMf[self.frame_pad].homogeneous
        T_world_tool = self.data.oMf[self.model.getFrameId(PREFIX + ROBOT_TOOL_FRAME)].homogeneous
        self.ik = RobotIK.from_frames(
            T_world_base, np.linalg.inv(T_world_pad) @ T_world_tool, self.lower, self.upper
        )

    def pad_pose(self, q: np.ndarray) -> pin.SE3:
        """World pose of the pad's face (``wiper_pad``) at joint angles ``q`` (6)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return pin.SE3(self.data.oMf[self.frame_pad])

    def poses_on(
        self, point_m: np.ndarray, normal: np.ndarray, rolls: int, seed: np.ndarray
    ) -> list[np.ndarray]:
        """Joint angles (6) that put the pad's face on ``point_m`` [m] with its z axis along
        ``-normal`` (the skin's outward unit normal), at ``rolls`` rolls about the normal: for
        each roll the in-limit branch nearest ``seed``, nearest rolls first."""
        points, normals = np.asarray(point_m)[None], np.asarray(normal)[None]
        return self.poses_on_each(points, normals, rolls, seed)[0]

    def poses_on_each(
        self, points_m: np.ndarray, normals: np.ndarray, rolls: int, seed: np.ndarray
    ) -> list[list[np.ndarray]]:
        """`poses_on` of each point (n, 3) [m] and outward normal (n, 3): the pad frames of
        every roll of every point at once (`pad_frames`), solved in one `RobotIK.nearest_each`
        (the same poses, bit for bit)."""
        z = -np.asarray(normals, dtype=float)
        z = z / np.sqrt((z * z).sum(axis=1))[:, None]
        helper = np.where((np.abs(z[:, 2]) < 0.9)[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
        x0 = _cross_rows(helper, z)
        x0 = x0 / np.sqrt((x0 * x0).sum(axis=1))[:, None]
        y0 = _cross_rows(z, x0)
        turns = [2.0 * math.pi * k / rolls for k in range(rolls)]
        along = np.stack([math.cos(a) * x0 + math.sin(a) * y0 for a in turns], axis=1)
        n = len(z)
        frames = pad_frames(
            np.repeat(points_m, rolls, axis=0),
            np.repeat(normals, rolls, axis=0),
            along.reshape(n * rolls, 3),
        )
        solutions = self.ik.nearest_each(frames, seed)
        out = []
        for i in range(n):
            found = [(s.distance_rad, s.q) for s in solutions[i * rolls : (i + 1) * rolls] if s]
            found.sort(key=lambda f: f[0])
            out.append([q for _, q in found])
        return out

    def scene_at(self, scene_model: CoupledModel, x: np.ndarray) -> SceneAt:
        """The scene's collision objects placed at the holder-and-arm state ``x`` (10), for
        `collisions` at many wiper states."""
        if scene_model not in self._bounded:
            _bound(scene_model.geom_model)
            self._bounded.add(scene_model)
        m = scene_model
        m.forward(x)
        pin.updateGeometryPlacements(m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(x))
        objects = m.geom_model.geometryObjects
        # the wiper's own capsules, where the scene carries them for the holder's plans
        # (`toolkit.bathing.scene_with_wiper`), are not obstacles of the wiper
        keep = [j for j in range(len(objects)) if not m.owners[j].startswith(PREFIX)]
        placed = [m.geom_data.oMg[j] for j in keep]
        geometries = [objects[j].geometry for j in keep]
        boxes = [k for k, g in enumerate(geometries) if isinstance(g, coal.Box)]
        capsules = [k for k, g in enumerate(geometries) if isinstance(g, coal.Capsule)]
        ends = [
            [placed[k].act(np.array([0.0, 0.0, z * geometries[k].halfLength])) for z in (-1, 1)]
            for k in capsules
        ]
        return SceneAt(
            geometries=geometries,
            transforms=[coal.Transform3s(M.rotation, M.translation) for M in placed],
            owners=[m.owners[j] for j in keep],
            centres_m=np.array([_centre(objects[j], M) for j, M in zip(keep, placed, strict=True)]),
            radii_m=np.array([g.aabb_radius for g in geometries]),
            skin=np.array([m.owners[j].startswith("human_") for j in keep]),
            box_columns=np.array(boxes, dtype=int),
            box_rotations=np.array([placed[k].rotation for k in boxes]).reshape(-1, 3, 3),
            box_centres_m=np.array([placed[k].translation for k in boxes]).reshape(-1, 3),
            box_half_m=np.array([geometries[k].halfSide for k in boxes]).reshape(-1, 3),
            capsule_columns=np.array(capsules, dtype=int),
            capsule_ends_m=np.array(ends).reshape(-1, 2, 3),
            capsule_radii_m=np.array([geometries[k].radius for k in capsules]),
        )

    def collisions(
        self,
        q: np.ndarray,
        scene: SceneAt,
        first: bool = False,
        skin: bool | str = True,
        margin_m: float | None = None,
        near_skin: bool | str = False,
    ) -> list[WiperCollision]:
        """What the wiper at ``q`` (6) collides with in ``scene`` (`scene_at`) and in itself:
        every contact, or pair nearer than ``margin_m`` [m] (default: the task's clearance,
        what plans keep; 0 for a state as it is), but, with ``skin``, the pad's on the arm's
        skin (``skin`` a link's name: on that segment's skin only, the pad wiping it; without,
        that one too: a move between strokes); with ``first``, only the first
        found (the scene first, the tool's parts before the links from the flange down, then
        the wiper's own pairs: its links against each other at no margin, its tool against its
        links at the margin). With ``skin`` or ``near_skin`` (a stroke's approach and retreat)
        the tool's face, the pad and the plate, is checked against the skin at no margin: it is
        meant to come near it (given a link's name, that segment's skin only; the other's at
        the margin)."""
        pin.updateGeometryPlacements(
            self.model, self.data, self.geometry, self.geometry_data, np.asarray(q, dtype=float)
        )
        placements = [(M.rotation, M.translation) for M in self.geometry_data.oMg]
        rotations = np.array([R for R, _ in placements])
        translations = np.array([t for _, t in placements])
        return self._collisions_placed(
            rotations, translations, scene, first, skin, margin_m, near_skin
        )

    def first_free_each(
        self, groups: list[tuple[np.ndarray, bool | str]], scene: SceneAt
    ) -> list[tuple[int, list[WiperCollision]]]:
        """For each group ``(Q, skin)`` of wiper states (n, 6), in order: the index of the first
        that `collisions` (``first=True``, that ``skin``) finds free (-1 if none), and the first
        collision of its first state (empty where that one is free). The parts of every state
        are placed, and their bounding spheres tested, all at once; the exact tests then run
        state by state, as `collisions` runs them, up to each group's first free state."""
        if not sum(len(Q) for Q, _ in groups):
            return [(-1, []) for _ in groups]
        placed = self._placed(np.concatenate([Q for Q, _ in groups]), scene)
        out = []
        row = 0
        for Q, skin in groups:
            found, hits0 = -1, []
            for k, hits in enumerate(self._hits(placed, range(row, row + len(Q)), scene, skin)):
                if not hits:
                    found = k
                    break
                if k == 0:
                    hits0 = hits
            out.append((found, hits0))
            row += len(Q)
        return out

    def leading_free(self, Q: np.ndarray, scene: SceneAt, skin: bool | str = False) -> int:
        """How many of the wiper states ``Q`` (n, 6), from the first on, `collisions`
        (``first=True``, ``skin``) finds free: ``n`` where all are. Checked in batches (8
        states, then twice as many each time) placed and bounded at once, state by state
        within a batch up to the first collision."""
        Q = np.asarray(Q, dtype=float).reshape(-1, 6)
        start, size = 0, _FIRST_BATCH
        while start < len(Q):
            batch = Q[start : start + size]
            placed = self._placed(batch, scene)
            for k, hits in enumerate(self._hits(placed, range(len(batch)), scene, skin)):
                if hits:
                    return start + k
            start, size = start + len(batch), 2 * size
        return len(Q)

    def _placed(self, Q: np.ndarray, scene: SceneAt) -> tuple[np.ndarray, ...]:
        """The parts of states ``Q`` (n, 6) placed (`object_poses`) and their bounding stage
        against ``scene`` at the clearance (`_spheres`): rotations, translations, the pairs
        whose spheres meet and the wiper's own that do."""
        rotations, translations = self.object_poses(Q)
        _, meet, near = self._spheres(rotations, translations, scene, self.clearance_m)
        return rotations, translations, meet, near

    def _hits(
        self, placed: tuple[np.ndarray, ...], rows: range, scene: SceneAt, skin: bool | str
    ) -> Iterator[list[WiperCollision]]:
        """`collisions` (``first=True``, ``skin``) of the states ``rows`` of ``placed``
        (`_placed`), one after the other, as they are asked for."""
        rotations, translations, meet, near = placed
        if skin:  # the pad on the skin: where it is meant to be
            meet[rows.start : rows.stop, self._pad] &= ~self._on_skin(scene, skin)
        for k in rows:
            yield self._exact(
                rotations[k], translations[k], meet[k], near[k], scene, True, skin, False,
                self.clearance_m,
            )  # fmt: skip

    def object_poses(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The world rotations (n, K, 3, 3) and positions (n, K, 3) [m] of the wiper's K
        collision objects at states ``Q`` (n, 6): `TreeKinematics` on stacked rows (what
        `pinocchio.updateGeometryPlacements` computes for one state, to rounding: products in
        another order)."""
        R_joint, p_joint = self._kinematics.joint_transforms(np.asarray(Q, dtype=float))
        Rj, pj = R_joint[:, self._object_joint], p_joint[:, self._object_joint]
        rotations = Rj @ self._object_rotation
        translations = pj + np.einsum("nkij,kj->nki", Rj, self._object_translation)
        return rotations, translations

    def _on_skin(self, scene: SceneAt, skin: bool | str) -> np.ndarray:
        """Which of ``scene``'s objects are the skin the pad may touch: all the arm's, or one
        segment's (``skin`` a link's name)."""
        return scene.skin if skin is True else np.array([o == skin for o in scene.owners])

    def _spheres(
        self,
        rotations: np.ndarray,
        translations: np.ndarray,
        scene: SceneAt,
        margin: float,
        shapes: bool = True,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The bounding-sphere stage of `collisions` for the parts placed at ``rotations``
        (..., K, 3, 3) and ``translations`` (..., K, 3): the spheres' centres (..., K, 3), which
        of them meet a scene object's (or come within ``margin``; (..., K, S)), and which of
        the wiper's own pairs meet (the robot's links at no margin, its tool at ``margin``).
        With ``shapes``, a sphere that meets a box's or a capsule's bounding sphere is tested
        against the box or capsule itself (exactly: a part inside its sphere cannot come
        nearer), so that coal is asked about fewer pairs and finds the same collisions."""
        centres = np.einsum("...ij,...j->...i", rotations, self._local_centres) + translations
        diff = centres[..., :, None, :] - scene.centres_m
        gaps = np.sqrt((diff**2).sum(axis=-1))
        meet = gaps <= scene.radii_m + self._radii[:, None] + margin
        if shapes and len(scene.box_columns):  # the spheres against the boxes themselves
            offset = centres[..., :, None, :] - scene.box_centres_m  # (..., K, B, 3)
            local = np.einsum("bji,...bj->...bi", scene.box_rotations, offset)
            outside = np.maximum(np.abs(local) - scene.box_half_m, 0.0)
            gap = np.sqrt((outside**2).sum(axis=-1))
            meet[..., scene.box_columns] &= gap <= self._radii[:, None] + margin + _SHAPE_SLACK_M
        if shapes and len(scene.capsule_columns):  # and against the capsules
            a, b = scene.capsule_ends_m[:, 0], scene.capsule_ends_m[:, 1]
            axis = b - a
            offset = centres[..., :, None, :] - a  # (..., K, C, 3)
            along = (offset * axis).sum(axis=-1) / np.maximum((axis * axis).sum(axis=-1), 1e-30)
            t = np.clip(along, 0.0, 1.0)  # the axis' point nearest the centre
            gap = np.sqrt(((offset - t[..., None] * axis) ** 2).sum(axis=-1))
            reach = scene.capsule_radii_m + self._radii[:, None] + margin + _SHAPE_SLACK_M
            meet[..., scene.capsule_columns] &= gap <= reach
        reach = self._pair_radii + np.where(self._pair_tool, margin, 0.0)
        d = centres[..., self._pair_a, :] - centres[..., self._pair_b, :]
        near = (d * d).sum(axis=-1) <= reach**2
        return centres, meet, near

    def _collisions_placed(
        self,
        rotations: np.ndarray,
        translations: np.ndarray,
        scene: SceneAt,
        first: bool = False,
        skin: bool | str = True,
        margin_m: float | None = None,
        near_skin: bool | str = False,
    ) -> list[WiperCollision]:
        """`collisions` with the wiper's objects at world ``rotations`` (K, 3, 3) and
        ``translations`` (K, 3) [m]."""
        margin = self.clearance_m if margin_m is None else float(margin_m)
        # one state: the boxes and capsules' own tests cost more than the coal calls they save
        _, meet, near = self._spheres(rotations, translations, scene, margin, shapes=False)
        if skin:  # the pad on the skin: where it is meant to be
            meet[self._pad] &= ~self._on_skin(scene, skin)
        return self._exact(
            rotations, translations, meet, near, scene, first, skin, near_skin, margin
        )

    def _exact(
        self,
        rotations: np.ndarray,
        translations: np.ndarray,
        meet: np.ndarray,
        near: np.ndarray,
        scene: SceneAt,
        first: bool,
        skin: bool | str,
        near_skin: bool | str,
        margin: float,
    ) -> list[WiperCollision]:
        """The exact stage of `collisions`: coal on the pairs whose spheres meet (``meet``:
        parts against scene objects, ``near``: the wiper's own pairs)."""
        out = []
        request = self._requests.get(margin)
        if request is None:  # (requests are only read by coal: one per margin serves)
            request = self._requests[margin] = coal.CollisionRequest()
            request.security_margin = margin
        touching, result = self._touching, self._result  # the plate on the skin: at no margin
        geometries = self._geometries
        placed: dict[int, coal.Transform3s] = {}
        rows, cols = np.nonzero(meet[::-1])  # the tool's parts (last in the model) first
        wiped = skin if isinstance(skin, str) else near_skin
        for i, j in zip((len(geometries) - 1 - rows).tolist(), cols.tolist(), strict=True):
            if i not in placed:
                placed[i] = coal.Transform3s(rotations[i], translations[i])
            result.clear()
            # on a stroke the plate is the pad's thickness off the skin, by design
            face = (skin or near_skin) and self._face[i] and scene.skin[j]
            if face and isinstance(wiped, str):  # the other segment: kept at the margin
                face = scene.owners[j] == wiped
            req = touching if face else request
            T = scene.transforms[j]
            if coal.collide(geometries[i], placed[i], scene.geometries[j], T, req, result):
                out.append(WiperCollision(self.parts[i], scene.owners[j]))
                if first:
                    return out
        # the wiper folded into itself: the robot's links run close by design (no margin), its
        # tool keeps the margin from them
        for k in np.flatnonzero(near):
            a, b, tool = int(self._pair_a[k]), int(self._pair_b[k]), bool(self._pair_tool[k])
            result.clear()
            for i in (a, b):
                if i not in placed:
                    placed[i] = coal.Transform3s(rotations[i], translations[i])
            req = request if tool else touching
            if coal.collide(geometries[a], placed[a], geometries[b], placed[b], req, result):
                out.append(WiperCollision(self.parts[a], PREFIX + self.parts[b]))
                if first:
                    return out
        return out
