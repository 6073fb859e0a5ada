"""PyTorch backend: batched, differentiable forward kinematics over a `KinematicTree`.

``oMi = oMi[parent] * placement * Rot(axis, q)`` for every joint (parents first), then the grasp
frames' placements. Its tensors are buffers, so a checkpoint's state dict carries them, and
`structure` the rest.
"""

from __future__ import annotations

import numpy as np
import torch

from toolkit.geometry.tree import KinematicTree

GRASP_FRAMES: tuple[str, ...] = ("grasp_robot", "grasp_human")


class TorchKinematics(torch.nn.Module):
    """World poses of every joint and of ``grasp_robot`` / ``grasp_human``."""

    def __init__(
        self,
        parents: list[int],
        state_index: list[int],
        frame_joints: list[int],
        placements: np.ndarray,
        axes: np.ndarray,
        frame_placements: np.ndarray,
    ) -> None:
        super().__init__()
        self.parents = [int(p) for p in parents]
        self.state_index = [int(i) for i in state_index]
        self.frame_joints = [int(j) for j in frame_joints]
        self.register_buffer("placements", torch.as_tensor(placements, dtype=torch.float64))
        self.register_buffer("axes", torch.as_tensor(axes, dtype=torch.float64))
        self.register_buffer(
            "frame_placements", torch.as_tensor(frame_placements, dtype=torch.float64)
        )
        # Rodrigues terms of every joint axis, derived (not saved): R = I + s K + (1 - c) K^2
        a = self.axes
        K = torch.zeros(len(a), 3, 3, dtype=torch.float64)
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 0] = -a[:, 2], a[:, 1], a[:, 2]
        K[:, 1, 2], K[:, 2, 0], K[:, 2, 1] = -a[:, 0], -a[:, 1], a[:, 0]
        self.register_buffer("_skew", K, persistent=False)
        self.register_buffer("_skew2", K @ K, persistent=False)
        self._state_index_t = torch.as_tensor(self.state_index)

    @classmethod
    def from_tree(cls, tree: KinematicTree) -> TorchKinematics:
        """The kinematics of a tree (joints, placements, axes, grasp frames)."""
        frames = [tree.frames[name] for name in GRASP_FRAMES]
        return cls(
            parents=list(tree.parents),
            state_index=list(tree.columns),
            frame_joints=[f.joint for f in frames],
            placements=np.array(tree.placements),
            axes=np.array(tree.axes),
            frame_placements=np.stack([f.placement for f in frames]),
        )

    @classmethod
    def from_state_dict(
        cls, structure: dict[str, list[int]], state: dict[str, torch.Tensor], prefix: str
    ) -> TorchKinematics:
        """Rebuild from `structure` and a state dict whose buffers are under ``prefix``."""
        return cls(
            structure["parents"],
            structure["state_index"],
            structure["frame_joints"],
            *(state[prefix + n].numpy() for n in ("placements", "axes", "frame_placements")),
        )

    def structure(self) -> dict[str, list[int]]:
        """The non-tensor part, for checkpoints (the tensors are in the state dict)."""
        return {
            "parents": self.parents,
            "state_index": self.state_index,
            "frame_joints": self.frame_joints,
        }

    def poses(self, x: torch.Tensor) -> torch.Tensor:
        """World poses (N, J + 1, 4, 4) of every joint, indexed by Pinocchio joint id (0: world)."""
        n, dt = x.shape[0], x.dtype
        q = x[:, self._state_index_t]  # (N, J) joint angles in tree order
        s, c = torch.sin(q)[..., None, None], torch.cos(q)[..., None, None]
        R = torch.eye(3, dtype=dt) + s * self._skew.to(dt) + (1.0 - c) * self._skew2.to(dt)
        local = torch.zeros(n, len(self.parents), 4, 4, dtype=dt)
        local[..., :3, :3] = R
        local[..., 3, 3] = 1.0
        local = self.placements.to(dt) @ local  # parent joint -> joint, at its angle
        world = [torch.eye(4, dtype=dt).expand(n, 4, 4)]
        for k, parent in enumerate(self.parents):
            world.append(world[parent] @ local[:, k])
        return torch.stack(world, dim=1)

    def forward(
        self, x: torch.Tensor, poses: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint origins (N, J, 3) [m] and grasp frame poses (N, 2, 4, 4) in the world (from
        the joint ``poses`` of `poses` when given)."""
        world = self.poses(x) if poses is None else poses
        origins = world[:, 1:, :3, 3]
        grasp = torch.stack(
            [
                world[:, j] @ self.frame_placements[i].to(world.dtype)
                for i, j in enumerate(self.frame_joints)
            ],
            dim=1,
        )
        return origins, grasp
