"""One description of the coupled model's geometry, and the backends that evaluate it.

`KinematicTree` (joints, frames, chains) and `CollisionSet` (bodies, bounding capsules, surface
points, checked pairs) are extracted once from `toolkit.CoupledModel` (its ``tree`` and
``collision_set``). The backends only walk and measure them: NumPy, batched
(`NumpyKinematics`, whose forward kinematics `TreeKinematics` walks any tree, and
`NumpyDistances`); PyTorch, differentiable (`TorchKinematics`, `TorchDistances`, imported
from their modules so that ``import toolkit`` does not load torch); CasADi, symbolic
(`toolkit.geometry.casadi_kinematics`). The log maps (`lie`) and primitive distances
(`primitives`) are written once for all of them (`ops`). `PairTable` tabulates the exact
distance of the robot self-pairs two joints apart over their two angles.
"""

from toolkit.geometry.collision_set import Body, CollisionSet, PairSpec
from toolkit.geometry.numpy_distances import NumpyDistances
from toolkit.geometry.numpy_kinematics import IKResult, NumpyKinematics, TreeKinematics
from toolkit.geometry.pair_table import PairTable, build_pair_table
from toolkit.geometry.tree import FrameSpec, KinematicTree, joint_axis

__all__ = [
    "Body",
    "CollisionSet",
    "FrameSpec",
    "IKResult",
    "KinematicTree",
    "NumpyDistances",
    "NumpyKinematics",
    "PairSpec",
    "PairTable",
    "TreeKinematics",
    "build_pair_table",
    "joint_axis",
]
