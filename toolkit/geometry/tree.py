"""`KinematicTree`: the coupled model's joints and frames, extracted once from Pinocchio.

Every geometry backend walks this description, not the Pinocchio model: joint ``k`` (Pinocchio id
``k + 1``) sits at ``placements[k]`` in its parent joint's frame and turns by the state's angle
``x[columns[k]]`` about ``axes[k]``; a frame sits at a constant placement in its parent joint's
frame. Parents precede children. All joints are 1-DOF revolute.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from collections.abc import Mapping


_REVOLUTE_AXES = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
}


def joint_axis(joint: pin.JointModel) -> np.ndarray:
    """Unit rotation axis of a revolute Pinocchio joint model, in the joint's frame."""
    name = joint.shortname()
    if name in _REVOLUTE_AXES:
        return np.array(_REVOLUTE_AXES[name])
    if name == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=float)
        return axis / np.linalg.norm(axis)
    raise NotImplementedError(f"joint type {name} is not supported (only revolute joints)")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class FrameSpec:
    """A frame: its parent joint (Pinocchio id, 0 for the world), its placement there (4, 4)
    [m], and the chain of joint ids from the root to the parent joint."""

    joint: int
    placement: np.ndarray
    chain: tuple[int, ...]


@dataclass(frozen=True)
class KinematicTree:
    """Joints and frames of the coupled model (see the module docstring).

    Attributes:
        parents: Parent joint id of each joint (0: the world), (J,).
        columns: State column of each joint's angle, (J,).
        placements: Each joint's placement in its parent joint's frame, (J, 4, 4) [m].
        axes: Each joint's unit rotation axis in its own frame, (J, 3).
        frames: Frames by name (every frame of the Pinocchio model).
        x_lower, x_upper: State limits (10,) [rad].
    """

    parents: tuple[int, ...]
    columns: tuple[int, ...]
    placements: np.ndarray
    axes: np.ndarray
    frames: Mapping[str, FrameSpec]
    x_lower: np.ndarray
    x_upper: np.ndarray

    @classmethod
    def from_pinocchio(
        cls, pm: Any, q_index: np.ndarray, x_lower: np.ndarray, x_upper: np.ndarray
    ) -> KinematicTree:
        """The tree of the Pinocchio model ``pm`` whose configuration entry ``q_index[k]`` is
        state column ``k``, with the state's limits (`toolkit.CoupledModel.tree` caches it)."""
        column_of_idx_q = {int(idx): k for k, idx in enumerate(q_index)}
        joints = range(1, pm.njoints)
        for j in joints:
            if pm.joints[j].nq != 1:
                raise NotImplementedError(f"joint {pm.names[j]} has nq={pm.joints[j].nq}")
        parents = tuple(int(pm.parents[j]) for j in joints)
        tree = cls(
            parents=parents,
            columns=tuple(column_of_idx_q[int(pm.joints[j].idx_q)] for j in joints),
            placements=_frozen([pm.jointPlacements[j].homogeneous for j in joints]),
            axes=_frozen([joint_axis(pm.joints[j]) for j in joints]),
            frames=MappingProxyType({}),
            x_lower=_frozen(x_lower),
            x_upper=_frozen(x_upper),
        )
        frames = {
            f.name: FrameSpec(
                int(f.parentJoint), _frozen(f.placement.homogeneous), tree.chain(f.parentJoint)
            )
            for f in pm.frames
        }
        object.__setattr__(tree, "frames", MappingProxyType(frames))
        return tree

    @property
    def njoints(self) -> int:
        """Number of joints (without the world)."""
        return len(self.parents)

    def parent(self, joint: int) -> int:
        """Parent id of joint id ``joint``."""
        return self.parents[joint - 1]

    def column(self, joint: int) -> int:
        """State column of joint id ``joint``."""
        return self.columns[joint - 1]

    def chain(self, joint: int) -> tuple[int, ...]:
        """Joint ids from the root to ``joint`` (empty for the world)."""
        out = []
        j = int(joint)
        while j > 0:
            out.append(j)
            j = self.parent(j)
        return tuple(reversed(out))

    def ancestors(self, joints: tuple[int, ...]) -> frozenset[int]:
        """Every joint id on the chains of ``joints`` (themselves included)."""
        return frozenset(j for joint in joints for j in self.chain(joint))
