"""Bed bathing: a second robot wipes the arm that the scene's robot holds and repositions.

`load_bathing_task` reads a task (``urdf/bathing/NAME.toml``): the wiper's base, its tool, the
skin targets' layout and the pad's force band; `skin_targets` lays the targets out on the arm;
`WiperModel` is the wiper (kinematics, IK for the pad on the skin, collisions) and
`reach_targets` says which targets it can wipe with the arm at one pose.
"""

from toolkit.bathing.obstacles import scene_with_wiper, wiper_obstacles
from toolkit.bathing.physics import bathing_physics
from toolkit.bathing.reach import ROLLS, Reach, reach_targets
from toolkit.bathing.targets import REGIONS, SkinTargets, skin_targets, targets_in_world
from toolkit.bathing.task import (
    BathingTask,
    ForceSpec,
    TargetSpec,
    ToolSpec,
    WiperSpec,
    load_bathing_task,
)
from toolkit.bathing.wiper import PAD_FRAME, SceneAt, WiperCollision, WiperModel, wiper_urdf

__all__ = [
    "PAD_FRAME",
    "REGIONS",
    "ROLLS",
    "BathingTask",
    "ForceSpec",
    "Reach",
    "SceneAt",
    "SkinTargets",
    "TargetSpec",
    "ToolSpec",
    "WiperCollision",
    "WiperModel",
    "WiperSpec",
    "bathing_physics",
    "load_bathing_task",
    "reach_targets",
    "scene_with_wiper",
    "skin_targets",
    "targets_in_world",
    "wiper_obstacles",
    "wiper_urdf",
]
