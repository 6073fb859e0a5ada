"""The MuJoCo model of a scene: the exported URDF plus the scene's physics data.

One source of truth: the kinematics and collision geometry are `toolkit.system_urdf`'s (the file
``m4c export-urdf`` writes), compiled by MuJoCo directly (the ``.dae`` visuals dropped; MuJoCo
reads the STL collision meshes). Added from the scene's ``[physics]`` table:

- arm segment masses, centres of mass and inertias (anthropometric fractions of body mass and
  segment length; the hand is a point mass on the forearm beyond the wrist);
- the shoulder as one ball joint (`toolkit.physics.shoulder`: the planning model's three hinges
  are Euler angles with a singularity a real shoulder does not have), the elbow a hinge within
  its range of motion; passive stiffness toward the rest pose and damping at both;
- the grasp, a compliant weld between ``grasp_robot`` and ``grasp_human`` (time constant and
  damping ratio: a cuff on soft tissue);
- the robot on joint PD control (a position and a velocity actuator per joint), gravity
  compensated as the UR5's own controller does.

Contacts act only between the person's arm and the body and furniture (the bed carries an arm a
spasm presses into it); the robot has none: the executor checks every collision itself (coal, the
planner's own test) at every monitor tick.

A `SecondRobot` (bed bathing's wiper) joins the same model on joint PD control of its own
(gravity compensated too), at rest from a reset; of its geometry only the links it names touch
the person's arm, each on a spring of its own (a foam pad, with its own friction), and nothing
else of it touches anything.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from toolkit.errors import ArgumentError
from toolkit.geometry.tree import KinematicTree
from toolkit.human_arm import GRASP_HUMAN_FRAME
from toolkit.model import GRASP_ROBOT_FRAME, JOINT_NAMES, system_urdf
from toolkit.physics.shoulder import ShoulderAngles
from toolkit.scene import Scene

ARM_LINKS: tuple[str, str] = ("human_upper_arm", "human_forearm")
_COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>'


@dataclass(frozen=True)
class SecondRobot:
    """Another robot in the scene's simulation (bed bathing's wiper).

    Attributes:
        urdf: Its URDF text in the world frame: a ``world`` link and the robot fixed to it,
            meshes by path on this machine; no link or joint name of the system's.
        joints: Its actuated joints, in order.
        rest_rad: Where it stands after a reset, per joint [rad].
        kp_nm_rad, kd_nms_rad: Its joints' PD gains [N m/rad], [N m s/rad].
        touching: Its links whose geometry touches the person's arm (its only contacts).
            Each rides on a spring along its own z axis, compressed toward its parent by a
            push on its face (a foam pad): stiffness, damping, its mass, and how far it
            compresses at most.
        spring_n_m, damping_ns_m, mass_kg, travel_m: That spring [N/m], [N s/m], the touching
            link's mass [kg], its travel [m].
        friction: The touching geometry's sliding friction coefficient on the skin.
    """

    urdf: str
    joints: tuple[str, ...]
    rest_rad: tuple[float, ...]
    kp_nm_rad: tuple[float, ...]
    kd_nms_rad: tuple[float, ...]
    touching: tuple[str, ...]
    spring_n_m: float = 1000.0
    damping_ns_m: float = 20.0
    mass_kg: float = 0.05
    travel_m: float = 0.015
    friction: float = 0.4


@dataclass(frozen=True)
class SecondRobotModel:
    """Where a `SecondRobot` lives in the compiled model.

    Attributes:
        qpos, dofs: ``qpos`` / ``qvel`` addresses of its joints.
        position_actuators, velocity_actuators: Actuator ids of its joints.
        rest_rad: Its joint angles after a reset [rad].
        touch_geoms: Geom ids of its links that touch the arm.
        arm_geoms: Geom ids of the person's arm.
    """

    qpos: np.ndarray
    dofs: np.ndarray
    position_actuators: np.ndarray
    velocity_actuators: np.ndarray
    rest_rad: np.ndarray
    touch_geoms: np.ndarray
    arm_geoms: np.ndarray

    @cached_property
    def touch_set(self) -> frozenset[int]:
        return frozenset(int(g) for g in self.touch_geoms)

    @cached_property
    def arm_set(self) -> frozenset[int]:
        return frozenset(int(g) for g in self.arm_geoms)


@dataclass(frozen=True)
class PhysicsModel:
    """A compiled MuJoCo model and where our state lives in it.

    Attributes:
        model: The compiled `mujoco.MjModel`.
        robot_qpos, robot_dofs: ``qpos`` / ``qvel`` addresses of the robot's 6 joints.
        shoulder_qpos: ``qpos`` address of the shoulder ball joint's quaternion (4 values).
        arm_dofs: ``qvel`` addresses of the shoulder's 3 rotation speeds and the elbow's.
        elbow_qpos: ``qpos`` address of the elbow.
        shoulder: Converts between the ball joint and the three shoulder angles.
        position_actuators, velocity_actuators: Actuator ids of the robot's 6 joints.
        weld: Equality id of the grasp weld.
        grasp_bodies: Body ids of ``grasp_robot`` and ``grasp_human``.
        arm_mass_kg: Total mass of the arm (upper arm, forearm, hand) [kg].
        second: The second robot's addresses, or None.
    """

    model: mujoco.MjModel
    robot_qpos: np.ndarray
    robot_dofs: np.ndarray
    shoulder_qpos: int
    arm_dofs: np.ndarray
    elbow_qpos: int
    shoulder: ShoulderAngles
    position_actuators: np.ndarray
    velocity_actuators: np.ndarray
    weld: int
    grasp_bodies: tuple[int, int]
    arm_mass_kg: float
    second: SecondRobotModel | None = None


def _urdf_for_mujoco(scene: Scene, second: SecondRobot | None) -> str:
    text = system_urdf(scene, mesh_filename=str)
    if second is not None:  # its links and joints beside the system's, under the same world
        body = second.urdf[second.urdf.index(">", second.urdf.index("<robot")) + 1 :]
        body = re.sub(r'<link name="world"\s*/>', "", body.replace("</robot>", ""), count=1)
        i = text.rindex("</robot>")
        text = text[:i] + body + text[i:]
    text = re.sub(r"<visual>.*?</visual>", "", text, flags=re.S)
    i = text.index(">", text.index("<robot")) + 1
    return text[:i] + _COMPILER + text[i:]


def _segment_inertia(
    mass: float, length: float, r_transverse: float, r_axial: float
) -> list[float]:
    """Principal inertias of a segment along its link's z axis [kg m^2]."""
    it = mass * (r_transverse * length) ** 2
    return [it, it, mass * (r_axial * length) ** 2]


def build_physics_model(
    scene: Scene, tree: KinematicTree, second: SecondRobot | None = None
) -> PhysicsModel:
    """Compile the MuJoCo model of ``scene`` (``tree``: its planning model's kinematic tree),
    with a ``second`` robot beside its own.

    Raises:
        SceneError: the scene has no ``[physics]`` table.
        ArgumentError: the second robot's joints, rest or gains do not match.
    """
    scene.require("physics")
    p = scene.physics
    if second is not None:
        _check_second(second)
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(scene, second))
    if second is not None:
        for kind, names in (("joint", second.joints), ("body", second.touching)):
            missing = [n for n in names if getattr(spec, kind)(n) is None]
            if missing:
                raise ArgumentError(f"second.{kind}s", f"not in its URDF: {', '.join(missing)}")
    spec.option.timestep = p.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    h = scene.human
    m_up, m_fore, m_hand = (f * p.body_mass_kg for f in p.segment_mass_fractions)
    g_up_t, g_up_a, g_fore_t, g_fore_a = p.gyration_fractions
    upper = spec.body(ARM_LINKS[0])
    upper.mass = m_up
    upper.ipos = [0.0, 0.0, -p.upper_arm_com_fraction * h.upper_arm_length_m]
    upper.fullinertia = [*_segment_inertia(m_up, h.upper_arm_length_m, g_up_t, g_up_a), 0, 0, 0]
    fore = spec.body(ARM_LINKS[1])
    z_fore = p.forearm_com_fraction * h.forearm_length_m
    z_hand = h.forearm_length_m + p.hand_com_from_wrist_m
    mass = m_fore + m_hand
    z_com = (m_fore * z_fore + m_hand * z_hand) / mass
    inertia = _segment_inertia(m_fore, h.forearm_length_m, g_fore_t, g_fore_a)
    shift = m_fore * (z_fore - z_com) ** 2 + m_hand * (z_hand - z_com) ** 2  # parallel axes
    fore.mass = mass
    fore.ipos = [0.0, 0.0, -z_com]
    fore.fullinertia = [inertia[0] + shift, inertia[1] + shift, inertia[2], 0.0, 0.0, 0.0]
    for b in spec.bodies:
        if b.name and not b.name.startswith("human_") and not b.name.startswith("obstacle_"):
            b.gravcomp = 1.0  # the robot's controller compensates its own weight
    touching = set(second.touching) if second is not None else set()
    # contacts between the arm (1) and the body and furniture (2), the arm and the second
    # robot's touching links (4), nothing else
    for g in spec.geoms:
        body = g.parent.name if g.parent is not None else ""
        arm, obstacle = body.startswith("human_"), body.startswith("obstacle_")
        g.contype = 1 if arm else 2 if obstacle else 0
        g.conaffinity = 2 | 4 if arm else 1 if obstacle else 0
        if body in touching:
            g.contype, g.conaffinity = 4, 0
            g.priority = 1  # its friction and softness, not the skin's
            g.friction = [second.friction, 0.005, 0.0001]

    flexion, abduction, rotation, elbow = JOINT_NAMES[6:]
    for name in (flexion, abduction):  # their bodies become fixed to the torso
        spec.delete(spec.joint(name))
    ball = spec.joint(rotation)
    ball.type = mujoco.mjtJoint.mjJNT_BALL
    ball.limited = mujoco.mjtLimited.mjLIMITED_FALSE  # the monitor checks the range of motion
    ball.stiffness = [p.shoulder_stiffness_nm_rad, 0.0, 0.0]  # linear terms only
    ball.damping = [p.shoulder_damping_nms_rad, 0.0, 0.0]
    hinge = spec.joint(elbow)
    hinge.stiffness = [p.elbow_stiffness_nm_rad, 0.0, 0.0]
    hinge.damping = [p.elbow_damping_nms_rad, 0.0, 0.0]
    hinge.springref = float(h.rest_rad[3])
    # the plan keeps the limits
    _add_joint_pd(spec, JOINT_NAMES[:6], p.robot_kp_nm_rad, p.robot_kd_nms_rad)

    if second is not None:
        for link in second.touching:  # on its spring
            b = spec.body(link)
            b.mass = second.mass_kg
            b.fullinertia = [1e-5, 1e-5, 1e-5, 0.0, 0.0, 0.0]
            j = b.add_joint(name=f"{link}_spring", type=mujoco.mjtJoint.mjJNT_SLIDE)
            j.axis = [0.0, 0.0, 1.0]
            j.stiffness = [second.spring_n_m, 0.0, 0.0]
            j.damping = [second.damping_ns_m, 0.0, 0.0]
            j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            j.range = [-second.travel_m, 0.0]
        _add_joint_pd(spec, second.joints, second.kp_nm_rad, second.kd_nms_rad)

    weld = spec.add_equality(name="grasp")
    weld.type = mujoco.mjtEq.mjEQ_WELD
    weld.objtype = mujoco.mjtObj.mjOBJ_BODY
    weld.name1, weld.name2 = GRASP_ROBOT_FRAME, GRASP_HUMAN_FRAME
    # MuJoCo's default weld data has anchor (0, 1, 0): zero it, identity relative pose, then the
    # rotation residual's weight.
    weld.data = [0.0] * 6 + [1.0, 0.0, 0.0, 0.0] + [p.grasp_torque_scale, 0.0]
    weld.solref = [p.grasp_time_constant_s, p.grasp_damping_ratio]

    model = spec.compile()
    names = (*JOINT_NAMES[:6], rotation, elbow)
    jid = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names}
    act = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in _actuator_names()]
    shoulder = ShoulderAngles(tree)
    q_ball = model.jnt_qposadr[jid[rotation]]
    model.qpos_spring[q_ball : q_ball + 4] = shoulder.quaternion(np.asarray(h.rest_rad[:3]))
    d_ball = model.jnt_dofadr[jid[rotation]]
    return PhysicsModel(
        model=model,
        robot_qpos=np.array([model.jnt_qposadr[jid[n]] for n in JOINT_NAMES[:6]]),
        robot_dofs=np.array([model.jnt_dofadr[jid[n]] for n in JOINT_NAMES[:6]]),
        shoulder_qpos=int(q_ball),
        arm_dofs=np.array([d_ball, d_ball + 1, d_ball + 2, model.jnt_dofadr[jid[elbow]]]),
        elbow_qpos=int(model.jnt_qposadr[jid[elbow]]),
        shoulder=shoulder,
        position_actuators=np.array(act[0::2]),
        velocity_actuators=np.array(act[1::2]),
        weld=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "grasp"),
        grasp_bodies=tuple(
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
            for n in (GRASP_ROBOT_FRAME, GRASP_HUMAN_FRAME)
        ),
        arm_mass_kg=m_up + m_fore + m_hand,
        second=None if second is None else _second_model(model, second),
    )


def _add_joint_pd(spec: mujoco.MjSpec, joints, kp_nm_rad, kd_nms_rad) -> None:
    """Each of ``joints`` unlimited, on a position and a velocity actuator (``NAME_position``,
    ``NAME_velocity``) with its gains."""
    for i, name in enumerate(joints):
        spec.joint(name).limited = mujoco.mjtLimited.mjLIMITED_FALSE
        a = spec.add_actuator(name=f"{name}_position", target=name)
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.set_to_position(kp=kp_nm_rad[i])
        v = spec.add_actuator(name=f"{name}_velocity", target=name)
        v.trntype = mujoco.mjtTrn.mjTRN_JOINT
        v.set_to_velocity(kv=kd_nms_rad[i])


def _check_second(second: SecondRobot) -> None:
    n = len(second.joints)
    for name in ("rest_rad", "kp_nm_rad", "kd_nms_rad"):
        values = np.asarray(getattr(second, name), dtype=float)
        if values.shape != (n,) or not np.all(np.isfinite(values)):
            raise ArgumentError(f"second.{name}", f"expected {n} finite numbers")
    springs = (second.spring_n_m, second.damping_ns_m, second.mass_kg, second.travel_m)
    if not all(v > 0.0 for v in springs) or not second.friction >= 0.0:
        raise ArgumentError(
            "second", "needs a positive spring, damping, mass, travel; friction >= 0"
        )


def _second_model(model: mujoco.MjModel, second: SecondRobot) -> SecondRobotModel:
    def ids(kind: mujoco.mjtObj, names: list[str]) -> np.ndarray:
        return np.array([mujoco.mj_name2id(model, kind, n) for n in names], dtype=int)

    joints = ids(mujoco.mjtObj.mjOBJ_JOINT, list(second.joints))
    bodies = ids(mujoco.mjtObj.mjOBJ_BODY, list(second.touching))
    arm = ids(mujoco.mjtObj.mjOBJ_BODY, list(ARM_LINKS))
    return SecondRobotModel(
        qpos=model.jnt_qposadr[joints].copy(),
        dofs=model.jnt_dofadr[joints].copy(),
        position_actuators=ids(
            mujoco.mjtObj.mjOBJ_ACTUATOR, [f"{n}_position" for n in second.joints]
        ),
        velocity_actuators=ids(
            mujoco.mjtObj.mjOBJ_ACTUATOR, [f"{n}_velocity" for n in second.joints]
        ),
        rest_rad=np.array(second.rest_rad, dtype=float),
        touch_geoms=np.flatnonzero(np.isin(model.geom_bodyid, bodies)),
        arm_geoms=np.flatnonzero(np.isin(model.geom_bodyid, arm)),
    )


def _actuator_names() -> list[str]:
    return [f"{n}_{kind}" for n in JOINT_NAMES[:6] for kind in ("position", "velocity")]
