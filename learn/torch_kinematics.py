"""Batched, differentiable forward kinematics in PyTorch, built from the Pinocchio model.

Walks the model's joints (parents before children): ``oMi = oMi[parent] * jointPlacement *
Rot(axis, q)``, then frame placements. Used for the checker's contact features and their input
gradients; tested against Pinocchio.
"""

from __future__ import annotations

import numpy as np
import torch

from toolkit.model import JOINT_NAMES, CoupledModel, joint_axis


class TorchKinematics(torch.nn.Module):
    """World positions of every joint origin and poses of ``grasp_robot`` / ``grasp_human``."""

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
    def from_model(cls, model: CoupledModel) -> TorchKinematics:
        """The kinematics of a `CoupledModel` (joint tree, placements, axes, grasp frames)."""
        pm = model.model
        state_of_q = {int(pm.joints[pm.getJointId(n)].idx_q): i for i, n in enumerate(JOINT_NAMES)}
        joints = range(1, pm.njoints)
        frames = [pm.frames[f] for f in (model.frame_grasp_robot, model.frame_grasp_human)]
        return cls(
            parents=[int(pm.parents[j]) for j in joints],
            state_index=[state_of_q[int(pm.joints[j].idx_q)] for j in joints],
            frame_joints=[int(f.parentJoint) for f in frames],
            placements=np.stack([pm.jointPlacements[j].homogeneous for j in joints]),
            axes=np.stack([joint_axis(pm.joints[j]) for j in joints]),
            frame_placements=np.stack([f.placement.homogeneous for f in frames]),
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
        """Joint origins (N, 10, 3) [m] and grasp frame poses (N, 2, 4, 4) in the world (from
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


CONTACT_FEATURES = 38  # width of `contact_features`


def contact_features(
    kin: TorchKinematics, x: torch.Tensor, poses: torch.Tensor | None = None
) -> torch.Tensor:
    """Features of a state for the contact-aware checker (N, 38).

    Joint origins in the world (30, in decimetres), the grasp position error ``p_h - p_r`` in
    the world (3, in centimetres), the rotation error ``vee(R_r^T R_h - R_h^T R_r) / 2`` (3),
    and log10 of both error norms (2).
    """
    origins, grasp = kin(x, poses)
    T_r, T_h = grasp[:, 0], grasp[:, 1]
    dp = T_h[:, :3, 3] - T_r[:, :3, 3]
    Rrel = T_r[:, :3, :3].transpose(1, 2) @ T_h[:, :3, :3]
    A = 0.5 * (Rrel - Rrel.transpose(1, 2))
    w = torch.stack([A[:, 2, 1], A[:, 0, 2], A[:, 1, 0]], dim=1)
    log_p = torch.log10(torch.linalg.norm(dp, dim=1, keepdim=True) + 1e-6)
    log_r = torch.log10(torch.linalg.norm(w, dim=1, keepdim=True) + 1e-6)
    return torch.cat([origins.reshape(len(x), -1) * 10.0, dp * 100.0, w, log_p, log_r], dim=1)
