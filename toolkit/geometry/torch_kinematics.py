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
        # joints about a coordinate axis +-e_k: (k, the other two axes in cyclic order, sign)
        self._coordinate: list[tuple[int, int, int, float] | None] = []
        for axis in self.axes.tolist():
            k = int(np.argmax(np.abs(axis)))
            exact = sorted(np.abs(axis)) == [0.0, 0.0, 1.0]
            self._coordinate.append(
                (k, (k + 1) % 3, (k + 2) % 3, float(np.sign(axis[k]))) if exact else None
            )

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

    def frames(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World rotations (3, 3, J + 1, N) and origins (3, J + 1, N) [m] of every joint,
        indexed by Pinocchio joint id (0: world), in the dtype of ``x``, components first.

        Components first, every product has a constant factor (a placement, an axis' skew
        matrix) and runs as one (3, 3) @ (3, 3N) product, and every sum over the batch is
        contiguous: ``R = R_parent P (I + s K + (1 - c) K^2)``, ``p = p_parent + R_parent t``;
        about a coordinate axis, ``R_parent P`` has two of its columns turned instead.
        """
        n, dt = x.shape[0], x.dtype
        q = x[:, self._state_index_t].T  # (J, N) joint angles in tree order
        s, c = torch.sin(q), torch.cos(q)
        c1 = 1.0 - c
        P = self.placements.to(dt)
        K, K2 = self._skew.to(dt), self._skew2.to(dt)

        def times(R: torch.Tensor, C: torch.Tensor) -> torch.Tensor:  # R (3, 3, N) @ C (3, 3)
            return torch.matmul(C.T, R)

        rot = [torch.eye(3, dtype=dt)[..., None].expand(3, 3, n)]
        pos = [torch.zeros(3, n, dtype=dt)]
        for k, parent in enumerate(self.parents):
            Rp, pp = rot[parent], pos[parent]
            M = times(Rp, P[k, :3, :3]) if parent else P[k, :3, :3, None].expand(3, 3, n)
            axis = self._coordinate[k]
            if axis is None:
                rot.append(M + s[k] * times(M, K[k]) + c1[k] * times(M, K2[k]))
            else:  # M Rot(e_a, q): column a kept, columns i, j turned by the angle
                _, i, j, sign = axis
                sk = s[k] * sign
                cols = [M[:, 0], M[:, 1], M[:, 2]]
                cols[i], cols[j] = c[k] * M[:, i] + sk * M[:, j], c[k] * M[:, j] - sk * M[:, i]
                rot.append(torch.stack(cols, dim=1))
            t = P[k, :3, 3]
            pos.append(
                pp + Rp[:, 0] * t[0] + Rp[:, 1] * t[1] + Rp[:, 2] * t[2]
                if parent
                else t[:, None].expand(3, n)
            )
        return torch.stack(rot, dim=2), torch.stack(pos, dim=1)

    def grasp_frames(
        self, rot: torch.Tensor, pos: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """World rotations (3, 3, 2, N) and positions (3, 2, N) [m] of ``grasp_robot`` and
        ``grasp_human``, from the joint frames of `frames` (components first)."""
        P = self.frame_placements.to(rot.dtype)
        R, p = [], []
        for i, j in enumerate(self.frame_joints):
            Rj, t = rot[:, :, j], P[i, :3, 3]
            R.append(torch.matmul(P[i, :3, :3].T, Rj))
            p.append(pos[:, j] + Rj[:, 0] * t[0] + Rj[:, 1] * t[1] + Rj[:, 2] * t[2])
        return torch.stack(R, dim=2), torch.stack(p, dim=1)

    def poses(self, x: torch.Tensor) -> torch.Tensor:
        """World poses (N, J + 1, 4, 4) of every joint, indexed by Pinocchio joint id (0: world)."""
        rot, pos = self.frames(x)
        R, p = rot.permute(3, 2, 0, 1), pos.permute(2, 1, 0)
        bottom = torch.zeros(*R.shape[:2], 1, 4, dtype=x.dtype)
        bottom[..., 3] = 1.0
        return torch.cat([torch.cat([R, p[..., None]], dim=-1), bottom], dim=-2)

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
