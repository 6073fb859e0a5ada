"""URDF of the person's 4-DOF arm (clinical axes), generated from a scene's `HumanSpec`.

Frames: ``human_torso`` is the torso frame placed at the shoulder joint centre (x anterior, y to the
person's left, z superior). Joints, in order: shoulder flexion (about -y: positive raises the arm
forward), shoulder abduction (about the x axis, signed so that positive raises the arm sideways,
away from the body), shoulder external rotation (about the upper-arm axis, signed so that positive
turns a flexed forearm outwards), elbow flexion (about -y at the elbow). At zero the arm hangs along
the body; both segments point along -z of their link frames. The grasp frame ``grasp_human`` sits on
the forearm axis with x toward the wrist and z the gripper's approach direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from toolkit.scene import HUMAN_JOINTS, GraspSpec, HumanSpec

HUMAN_JOINT_NAMES: tuple[str, ...] = tuple(f"human_{j}" for j in HUMAN_JOINTS)
HUMAN_UPPER_ARM_LINK = "human_upper_arm"
HUMAN_FOREARM_LINK = "human_forearm"
GRASP_HUMAN_FRAME = "grasp_human"


@dataclass(frozen=True)
class CapsuleSpec:
    """A capsule on a link: cap centres at ``-start_m`` and ``-end_m`` along the link's z axis."""

    link: str
    radius_m: float
    start_m: float
    end_m: float

    @property
    def length_m(self) -> float:
        """Distance between the two cap centres [m]."""
        return self.end_m - self.start_m

    def placement_in_link(self) -> np.ndarray:
        """4x4 pose of the capsule's centre (axis along z) in its link frame."""
        T = np.eye(4)
        T[2, 3] = -0.5 * (self.start_m + self.end_m)
        return T


def joint_axes(side: str) -> tuple[tuple[float, float, float], ...]:
    """Axes of the four joints, in their parent link frames, for the ``left`` or ``right`` arm."""
    lateral = 1.0 if side == "left" else -1.0
    return ((0.0, -1.0, 0.0), (lateral, 0.0, 0.0), (0.0, 0.0, lateral), (0.0, -1.0, 0.0))


def arm_capsules(human: HumanSpec) -> tuple[CapsuleSpec, CapsuleSpec]:
    """The upper-arm and forearm collision capsules."""
    return (
        CapsuleSpec(
            HUMAN_UPPER_ARM_LINK,
            human.upper_arm_radius_m,
            human.upper_arm_capsule_start_m,
            human.upper_arm_length_m,
        ),
        CapsuleSpec(HUMAN_FOREARM_LINK, human.forearm_radius_m, 0.0, human.forearm_length_m),
    )


def transform_grasp_to_forearm(grasp: GraspSpec) -> np.ndarray:
    """4x4 pose of the ``grasp_human`` frame in the forearm link frame."""
    c, s = math.cos(grasp.roll_about_forearm_rad), math.sin(grasp.roll_about_forearm_rad)
    R0 = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])  # columns x, y, z
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    T = np.eye(4)
    T[:3, :3] = R0 @ Rx
    T[2, 3] = -grasp.distance_from_elbow_m
    return T


def rpy_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw (URDF convention) of a rotation matrix [rad].

    Not ``pin.rpy.matrixToRpy``: that one (Eigen's ``eulerAngles``) rounds differently and splits
    gimbal lock the other way; the URDF's last bits change and with them the planned paths.
    """
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-12:
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def origin_xml(T: np.ndarray) -> str:
    """``<origin>`` element of a 4x4 transform, printed to full double precision."""
    rpy = rpy_from_matrix(T[:3, :3])
    xyz = " ".join(repr(float(v)) for v in T[:3, 3])
    return f'<origin xyz="{xyz}" rpy="{" ".join(repr(float(v)) for v in rpy)}"/>'


def capsule_collision_xml(capsule: CapsuleSpec) -> str:
    """A capsule written as URDF collision elements: one cylinder and two spheres (exact union)."""
    centre = capsule.placement_in_link()
    caps = []
    for z in (-capsule.start_m, -capsule.end_m):
        T = np.eye(4)
        T[2, 3] = z
        caps.append(
            f'<collision>{origin_xml(T)}<geometry><sphere radius="{capsule.radius_m!r}"/>'
            "</geometry></collision>"
        )
    cylinder = (
        f'<collision>{origin_xml(centre)}<geometry><cylinder radius="{capsule.radius_m!r}" '
        f'length="{capsule.length_m!r}"/></geometry></collision>'
    )
    return cylinder + "".join(caps)


def _link(name: str, body: str = "") -> str:
    inertial = (
        '<inertial><mass value="0.001"/><origin xyz="0 0 0"/>'
        '<inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>'
    )
    return f"<link name={quoteattr(name)}>{inertial}{body}</link>"


def _joint(
    name: str,
    kind: str,
    parent: str,
    child: str,
    T: np.ndarray,
    axis: tuple[float, float, float] | None = None,
    limits: tuple[float, float] | None = None,
) -> str:
    parts = [
        f'<joint name={quoteattr(name)} type="{kind}">',
        f"<parent link={quoteattr(parent)}/><child link={quoteattr(child)}/>",
        origin_xml(T),
    ]
    if axis is not None:
        parts.append(f'<axis xyz="{axis[0]!r} {axis[1]!r} {axis[2]!r}"/>')
    if limits is not None:
        parts.append(
            f'<limit lower="{limits[0]!r}" upper="{limits[1]!r}" effort="100" velocity="3.0"/>'
        )
    parts.append("</joint>")
    return "".join(parts)


def human_arm_elements(human: HumanSpec, grasp: GraspSpec, parent: str) -> list[str]:
    """URDF link and joint elements of the arm, its torso frame attached to ``parent``."""
    link_names = (
        "human_torso",
        "human_shoulder_flexion_link",
        "human_shoulder_abduction_link",
        HUMAN_UPPER_ARM_LINK,
        HUMAN_FOREARM_LINK,
    )
    upper, fore = arm_capsules(human)
    bodies = {
        HUMAN_UPPER_ARM_LINK: capsule_collision_xml(upper),
        HUMAN_FOREARM_LINK: capsule_collision_xml(fore),
    }
    out = [_link(n, bodies.get(n, "")) for n in link_names]
    out.append(_joint("human_base_joint", "fixed", parent, "human_torso", human.shoulder.matrix()))
    elbow = np.eye(4)
    elbow[2, 3] = -human.upper_arm_length_m
    origins = (np.eye(4), np.eye(4), np.eye(4), elbow)
    for i, (name, axis) in enumerate(zip(HUMAN_JOINT_NAMES, joint_axes(human.side), strict=True)):
        out.append(
            _joint(
                name,
                "revolute",
                link_names[i],
                link_names[i + 1],
                origins[i],
                axis,
                (human.rom_lower_rad[i], human.rom_upper_rad[i]),
            )
        )
    out.append(_link(GRASP_HUMAN_FRAME))
    out.append(
        _joint(
            "grasp_human_joint",
            "fixed",
            HUMAN_FOREARM_LINK,
            GRASP_HUMAN_FRAME,
            transform_grasp_to_forearm(grasp),
        )
    )
    return out


def human_arm_urdf(human: HumanSpec, grasp: GraspSpec, name: str = "human_arm") -> str:
    """A standalone URDF of the arm, rooted at a ``world`` link (the scene's world frame)."""
    body = "\n  ".join([_link("world"), *human_arm_elements(human, grasp, "world")])
    return f'<?xml version="1.0"?>\n<robot name={quoteattr(name)}>\n  {body}\n</robot>\n'
