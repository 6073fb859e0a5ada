"""The checker's scene features: forward kinematics and collision distances, as network inputs.

The geometry itself is computed by the PyTorch backend of `toolkit.geometry`
(`TorchKinematics`, `TorchDistances`); this module only turns it into features.
"""

from __future__ import annotations

import torch

from toolkit.geometry.torch_kinematics import TorchKinematics

CONTACT_FEATURES = 38  # width of `contact_features`
DISTANCE_SCALES_M: tuple[tuple[float, float], ...] = ((-0.1, 0.3), (-0.03, 0.03), (-0.005, 0.005))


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


def distance_features(distances: torch.Tensor) -> torch.Tensor:
    """Network inputs from pair distances (N, P) [m]: the distances and their minimum over the
    pairs, each clipped to every range of `DISTANCE_SCALES_M` and scaled to [-1, 1] there (the
    coarse range sees the layout, the fine ones resolve the last millimetres before contact);
    (N, 3 (P + 1))."""
    d = torch.cat([distances, distances.min(dim=1, keepdim=True).values], dim=1)
    out = []
    for low, high in DISTANCE_SCALES_M:
        half = 0.5 * (high - low)
        out.append((d.clamp(low, high) - (low + half)) / half)
    return torch.cat(out, dim=1)


def distance_feature_count(pairs: int) -> int:
    """Width of `distance_features` for ``pairs`` collision pairs."""
    return len(DISTANCE_SCALES_M) * (pairs + 1)
