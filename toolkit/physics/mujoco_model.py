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
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np

from toolkit.geometry.tree import KinematicTree
from toolkit.human_arm import GRASP_HUMAN_FRAME
from toolkit.model import GRASP_ROBOT_FRAME, JOINT_NAMES, system_urdf
from toolkit.physics.shoulder import ShoulderAngles
from toolkit.scene import Scene

ARM_LINKS: tuple[str, str] = ("human_upper_arm", "human_forearm")
_COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="true"/></mujoco>'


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


def _urdf_for_mujoco(scene: Scene) -> str:
    text = re.sub(r"<visual>.*?</visual>", "", system_urdf(scene, mesh_filename=str), flags=re.S)
    i = text.index(">", text.index("<robot")) + 1
    return text[:i] + _COMPILER + text[i:]


def _segment_inertia(
    mass: float, length: float, r_transverse: float, r_axial: float
) -> list[float]:
    """Principal inertias of a segment along its link's z axis [kg m^2]."""
    it = mass * (r_transverse * length) ** 2
    return [it, it, mass * (r_axial * length) ** 2]


def build_physics_model(scene: Scene, tree: KinematicTree) -> PhysicsModel:
    """Compile the MuJoCo model of ``scene`` (``tree``: its planning model's kinematic tree).

    Raises:
        SceneError: the scene has no ``[physics]`` table.
    """
    scene.require("physics")
    p = scene.physics
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(scene))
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
    for g in spec.geoms:  # contacts between the arm (1) and the body and furniture (2) only
        body = g.parent.name if g.parent is not None else ""
        arm, obstacle = body.startswith("human_"), body.startswith("obstacle_")
        g.contype = 1 if arm else 2 if obstacle else 0
        g.conaffinity = 2 if arm else 1 if obstacle else 0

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
    for i, name in enumerate(JOINT_NAMES[:6]):
        spec.joint(name).limited = mujoco.mjtLimited.mjLIMITED_FALSE  # the plan keeps the limits
        a = spec.add_actuator(name=f"{name}_position", target=name)
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.set_to_position(kp=p.robot_kp_nm_rad[i])
        v = spec.add_actuator(name=f"{name}_velocity", target=name)
        v.trntype = mujoco.mjtTrn.mjTRN_JOINT
        v.set_to_velocity(kv=p.robot_kd_nms_rad[i])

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
    )


def _actuator_names() -> list[str]:
    return [f"{n}_{kind}" for n in JOINT_NAMES[:6] for kind in ("position", "velocity")]
