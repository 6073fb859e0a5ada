"""Physics of a task: the MuJoCo model of a scene, named disturbances, the simulation."""

from toolkit.physics.disturbance import DEFAULT_DISTURBANCE, DISTURBANCES, Disturbance
from toolkit.physics.mujoco_model import (
    PhysicsModel,
    SecondRobot,
    SecondRobotModel,
    build_physics_model,
)
from toolkit.physics.simulation import Simulation

__all__ = [
    "DEFAULT_DISTURBANCE",
    "DISTURBANCES",
    "Disturbance",
    "PhysicsModel",
    "SecondRobot",
    "SecondRobotModel",
    "Simulation",
    "build_physics_model",
]
