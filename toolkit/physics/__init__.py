"""Physics of a task: the MuJoCo model of a scene, named disturbances, the simulation."""

from toolkit.physics.disturbance import DEFAULT_DISTURBANCE, DISTURBANCES, Disturbance
from toolkit.physics.mujoco_model import PhysicsModel, build_physics_model
from toolkit.physics.simulation import Simulation

__all__ = [
    "DEFAULT_DISTURBANCE",
    "DISTURBANCES",
    "Disturbance",
    "PhysicsModel",
    "Simulation",
    "build_physics_model",
]
