"""Manip4Care+ core: the coupled UR5-human-arm model, contact constraint, validity, projectors."""

from toolkit.casadi_functions import casadi_functions
from toolkit.constraint import ContactConstraint, ContactError
from toolkit.errors import (
    ArgumentError,
    CheckpointError,
    DatasetError,
    OffManifoldError,
    OutputPathError,
    PhysicsError,
    ProjectionError,
    SceneError,
    StateError,
    TimingError,
    ToolkitError,
    UnknownNameError,
)
from toolkit.human_arm import human_arm_urdf
from toolkit.model import JOINT_NAMES, CoupledModel, export_urdf, system_urdf
from toolkit.projectors import PROJECTOR_NAMES, ProjectionResult, Projector
from toolkit.robot_ik import RobotIK
from toolkit.scene import BUILTIN_SCENES, Scene, load_scene, parse_scene
from toolkit.system import CoupledSystem
from toolkit.validity import ValidityChecker, ValidityResult

__all__ = [
    "BUILTIN_SCENES",
    "JOINT_NAMES",
    "PROJECTOR_NAMES",
    "ArgumentError",
    "CheckpointError",
    "ContactConstraint",
    "ContactError",
    "CoupledModel",
    "CoupledSystem",
    "DatasetError",
    "OffManifoldError",
    "OutputPathError",
    "PhysicsError",
    "ProjectionError",
    "ProjectionResult",
    "Projector",
    "RobotIK",
    "Scene",
    "SceneError",
    "StateError",
    "TimingError",
    "ToolkitError",
    "UnknownNameError",
    "ValidityChecker",
    "ValidityResult",
    "casadi_functions",
    "export_urdf",
    "human_arm_urdf",
    "load_scene",
    "parse_scene",
    "system_urdf",
]
