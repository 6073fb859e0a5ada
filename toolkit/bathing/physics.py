"""The bathing task's MuJoCo model: the scene's, with the wiper beside the holder.

The wiper (`toolkit.bathing.wiper_urdf`) joins the scene's physics model as its second robot
(`toolkit.physics.SecondRobot`): on joint PD control with the holder's gains, gravity
compensated, at its rest after a reset. Only its pad touches the person, and only the arm: a
cloth over foam, the pad riding on a spring along the tool's axis (`PAD_SPRING_N_M`: 5 N
compress it 5 mm) with the sliding friction of cloth on skin (`PAD_FRICTION`).
"""

from __future__ import annotations

from toolkit.bathing.task import BathingTask
from toolkit.bathing.wiper import PREFIX, WiperModel, wiper_urdf
from toolkit.geometry.tree import KinematicTree
from toolkit.model import JOINT_NAMES
from toolkit.physics import PhysicsModel, SecondRobot, build_physics_model
from toolkit.scene import Scene

PAD_LINK = PREFIX + "pad_link"
PAD_SPRING_N_M = 1000.0  # the foam behind the cloth: 5 N at 5 mm [N/m]
PAD_DAMPING_NS_M = 15.0  # about critically damped with the pad's mass [N s/m]
PAD_MASS_KG = 0.05  # the pad riding on its spring [kg]
PAD_TRAVEL_M = 0.012  # how far the foam compresses at most [m]
PAD_FRICTION = 0.4  # cloth on skin, sliding


def wiper_joint_names() -> tuple[str, ...]:
    """The wiper's six joints, in the holder's order."""
    return tuple(PREFIX + n for n in JOINT_NAMES[:6])


def bathing_physics(
    scene: Scene, tree: KinematicTree, task: BathingTask, wiper: WiperModel
) -> PhysicsModel:
    """The MuJoCo model of ``scene`` (``tree``: its planning model's) with the wiper of ``task``.

    Raises:
        SceneError: the scene has no ``[physics]`` table.
    """
    scene.require("physics")
    gains = scene.physics
    second = SecondRobot(
        urdf=wiper_urdf(scene, task, mesh_filename=str),
        joints=wiper_joint_names(),
        rest_rad=tuple(float(v) for v in wiper.rest),
        kp_nm_rad=tuple(gains.robot_kp_nm_rad),
        kd_nms_rad=tuple(gains.robot_kd_nms_rad),
        touching=(PAD_LINK,),
        spring_n_m=PAD_SPRING_N_M,
        damping_ns_m=PAD_DAMPING_NS_M,
        mass_kg=PAD_MASS_KG,
        travel_m=PAD_TRAVEL_M,
        friction=PAD_FRICTION,
    )
    return build_physics_model(scene, tree, second)
