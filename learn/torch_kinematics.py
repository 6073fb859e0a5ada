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

    @staticmethod
    def _rotation(axis: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        c, s = torch.cos(q)[:, None, None], torch.sin(q)[:, None, None]
        a = axis
        K = torch.zeros(3, 3, dtype=q.dtype)
        K[0, 1], K[0, 2], K[1, 0] = -a[2], a[1], a[2]
        K[1, 2], K[2, 0], K[2, 1] = -a[0], -a[1], a[0]
        eye = torch.eye(3, dtype=q.dtype)
        return c * eye + s * K + (1 - c) * torch.outer(a, a)

    def poses(self, x: torch.Tensor) -> torch.Tensor:
        """World poses (N, J + 1, 4, 4) of every joint, indexed by Pinocchio joint id (0: world)."""
        n = x.shape[0]
        world = [torch.eye(4, dtype=x.dtype).expand(n, 4, 4)]
        for k, parent in enumerate(self.parents):
            M = self.placements[k].to(x.dtype)
            T = world[parent] @ M
            R = self._rotation(self.axes[k].to(x.dtype), x[:, self.state_index[k]])
            T = torch.cat([torch.cat([T[:, :3, :3] @ R, T[:, :3, 3:]], dim=2), T[:, 3:, :]], dim=1)
            world.append(T)
        return torch.stack(world, dim=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint origins (N, 10, 3) [m] and grasp frame poses (N, 2, 4, 4) in the world."""
        world = self.poses(x)
        origins = world[:, 1:, :3, 3]
        grasp = torch.stack(
            [
                world[:, j] @ self.frame_placements[i].to(x.dtype)
                for i, j in enumerate(self.frame_joints)
            ],
            dim=1,
        )
        return origins, grasp


CONTACT_FEATURES = 38  # width of `contact_features`


def contact_features(kin: TorchKinematics, x: torch.Tensor) -> torch.Tensor:
    """Features of a state for the contact-aware checker (N, 38).

    Joint origins in the world (30, in decimetres), the grasp position error ``p_h - p_r`` in
    the world (3, in centimetres), the rotation error ``vee(R_r^T R_h - R_h^T R_r) / 2`` (3),
    and log10 of both error norms (2).
    """
    origins, grasp = kin(x)
    T_r, T_h = grasp[:, 0], grasp[:, 1]
    dp = T_h[:, :3, 3] - T_r[:, :3, 3]
    Rrel = T_r[:, :3, :3].transpose(1, 2) @ T_h[:, :3, :3]
    A = 0.5 * (Rrel - Rrel.transpose(1, 2))
    w = torch.stack([A[:, 2, 1], A[:, 0, 2], A[:, 1, 0]], dim=1)
    log_p = torch.log10(torch.linalg.norm(dp, dim=1, keepdim=True) + 1e-6)
    log_r = torch.log10(torch.linalg.norm(w, dim=1, keepdim=True) + 1e-6)
    return torch.cat([origins.reshape(len(x), -1) * 10.0, dp * 100.0, w, log_p, log_r], dim=1)
