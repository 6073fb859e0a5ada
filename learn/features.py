"""The checker's scene features: forward kinematics and collision distances, as network inputs.

The geometry itself is computed by the PyTorch backend of `toolkit.geometry`
(`TorchKinematics`, `TorchDistances`); this module only turns it into features, and builds the
`TorchDistances` of the batched validity test's conservative model (`capsule_distances`) for the
cheap ``capsule`` features; the ``fast`` features' geometry is `learn.fast_distances`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from learn.fast_distances import FastDistances
from toolkit.geometry.collision_set import ROUND
from toolkit.geometry.numpy_distances import NumpyDistances
from toolkit.geometry.torch_distances import KINDS, TorchDistances
from toolkit.geometry.torch_kinematics import TorchKinematics

if TYPE_CHECKING:
    from toolkit.model import CoupledModel

CONTACT_FEATURES = 38  # width of `contact_features`
CAPSULE_PAIRS = 24  # collision pairs the ``capsule`` features measure (`informative_pairs`)
FAST_PAIRS = 28  # collision pairs the ``fast`` features measure by capsules (besides tables)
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


def fast_features(
    kin: TorchKinematics, distances: FastDistances, x: torch.Tensor, z: torch.Tensor
) -> torch.Tensor:
    """The ``fast`` network inputs of states ``x`` (N, 10) [rad], in float32, as a transposed
    view (N, `fast_feature_count`): ``z`` (N, k), then sin and cos of the joint angles (20),
    `contact_features` (38), the world positions of the capsule model's segment ends (in
    decimetres) and `distance_features` of the pair distances of ``distances`` (a
    `FastDistances`). Computed components first (every array (..., N)), so that each op runs
    over contiguous rows of the batch; the grasp errors in float64 (see below)."""
    # one forward kinematics in float64: the grasp errors from it (in float32 the chain leaves
    # ~1e-7 of noise on the manifold, whose log would be a feature of rounding), everything
    # else from its float32 copy
    rot64, pos64 = kin.frames(x.to(torch.float64))  # (3, 3, J + 1, N), (3, J + 1, N)
    Rg, pg = kin.grasp_frames(rot64, pos64)  # (3, 3, 2, N), (3, 2, N)
    x, rot, pos = x.to(torch.float32), rot64.to(torch.float32), pos64.to(torch.float32)
    d, ends = distances(x, rot, pos)
    dp = pg[:, 1] - pg[:, 0]  # (3, N)
    Rr, Rh = Rg[:, :, 0], Rg[:, :, 1]

    def rel(i: int, j: int) -> torch.Tensor:  # (R_r^T R_h)[i, j]
        return Rr[0, i] * Rh[0, j] + Rr[1, i] * Rh[1, j] + Rr[2, i] * Rh[2, j]

    w = 0.5 * torch.stack([rel(2, 1) - rel(1, 2), rel(0, 2) - rel(2, 0), rel(1, 0) - rel(0, 1)])
    logs = [
        torch.log10((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() + 1e-6)[None] for v in (dp, w)
    ]
    dp, w, logs = dp.float(), w.float(), [v.float() for v in logs]
    xt = x.T
    rows = [
        z.T.to(torch.float32),
        torch.sin(xt),
        torch.cos(xt),
        pos[:, 1:].transpose(0, 1).reshape(-1, len(x)) * 10.0,  # joint origins, joint-major
        dp * 100.0,
        w,
        *logs,
        ends * 10.0,
    ]
    d = torch.cat([d, _min_rows(d)])  # the pairs, and their minimum
    for low, high in DISTANCE_SCALES_M:  # as `distance_features`, a row per pair
        half = 0.5 * (high - low)
        rows.append((d.clamp(low, high) - (low + half)) / half)
    return torch.cat(rows, dim=0).T


def _min_rows(d: torch.Tensor) -> torch.Tensor:
    """The minimum (1, N) over the rows of ``d`` (P, N), by elementwise minima (a reduction
    over the first axis runs several times slower)."""
    out = d[0]
    for row in d[1:]:
        out = torch.minimum(out, row)
    return out[None]


def fast_feature_count(distances: FastDistances) -> int:
    """Width of `fast_features` with ``distances`` (without ``z``)."""
    return 20 + CONTACT_FEATURES + distances.end_count + distance_feature_count(distances.pairs)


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


def capsule_distances(distances: NumpyDistances, pairs: Sequence[int]) -> TorchDistances:
    """The conservative model of `toolkit.batched_validity` over collision pairs ``pairs``, as a
    `TorchDistances` (its buffers go into checkpoints).

    Moving bodies are their bounding capsules: against each other and against round obstacles
    the capsules' segment distances, against boxes and cylinders the sphere covers of
    `NumpyDistances.capsule_spheres` (points with per-point radii) against the exact shape. Every
    distance is that of `NumpyDistances.pair_distances`, never above coal's.
    """
    cs = distances.collision_set
    spheres: dict[int, list[tuple[np.ndarray, float]]] = {}
    for body, centres, radius in distances.capsule_spheres():
        spheres.setdefault(body, []).append((centres, radius))
    segs: list[tuple[np.ndarray, np.ndarray, int, float]] = []
    seg_of: dict[int, list[int]] = {}
    for k, body in enumerate(cs.bodies):
        if not body.obstacle or body.shape in ROUND:
            seg_of[k] = list(range(len(segs), len(segs) + len(body.capsules)))
            segs += [(a, b, body.joint, r) for a, b, r in body.capsules]
    groups, seg_items = [], {}
    for column, k in enumerate(pairs):
        spec = cs.pairs[k]
        a, b = (
            (spec.first, spec.second)
            if cs.bodies[spec.second].obstacle
            else (spec.second, spec.first)
        )
        if not cs.bodies[b].obstacle or cs.bodies[b].shape in ROUND:
            seg_items[column] = [(i, j) for i in seg_of[a] for j in seg_of[b]]
            continue
        points = np.concatenate([c for c, _ in spheres[a]])
        offset = np.concatenate([np.full(len(c), r) for c, r in spheres[a]])
        groups.append(
            (KINDS.index(cs.bodies[b].shape), column, points, offset, cs.bodies[a], cs.bodies[b])
        )
    groups.sort(key=lambda g: (g[0], g[1]))
    width = max((len(g[2]) for g in groups), default=1)
    w = max((len(v) for v in seg_items.values()), default=1)
    padded = [v + [v[0]] * (w - len(v)) for v in seg_items.values()]
    kinds = [g[0] for g in groups]
    f64, i64 = torch.float64, torch.int64

    def tensor(values: object, dtype: torch.dtype = f64) -> torch.Tensor:
        return torch.as_tensor(np.array(values), dtype=dtype)

    def pad(a: np.ndarray) -> np.ndarray:  # to ``width`` rows, by repeating the last
        return np.pad(a, ((0, width - len(a)),) + ((0, 0),) * (a.ndim - 1), "edge")

    return TorchDistances(
        {
            "points": tensor(
                [np.pad(g[2], ((0, width - len(g[2])), (0, 0)), "edge") for g in groups]
            ).reshape(-1, width, 3),
            "offset": tensor(
                [np.pad(g[3], (0, width - len(g[3])), "edge") for g in groups]
            ).reshape(-1, width),
            "point_joint": tensor([g[4].joint for g in groups], i64),
            "body_joint": tensor([g[5].joint for g in groups], i64),
            "placement": tensor([g[5].placement for g in groups]).reshape(-1, 4, 4),
            "size": tensor([g[5].size for g in groups]).reshape(-1, 3),
            "pair": tensor([g[1] for g in groups], i64),
            "kind_start": tensor([int(np.searchsorted(kinds, k)) for k in range(len(KINDS))], i64),
            "seg_a": tensor([s[0] for s in segs]).reshape(-1, 3),
            "seg_b": tensor([s[1] for s in segs]).reshape(-1, 3),
            "seg_joint": tensor([s[2] for s in segs], i64),
            "seg_radius": tensor([s[3] for s in segs]),
            "pair_count": torch.tensor(len(pairs)),
            "seg_pair": tensor(list(seg_items), i64),
            "seg_item_a": tensor([[i for i, _ in v] for v in padded], i64).reshape(len(padded), w),
            "seg_item_b": tensor([[j for _, j in v] for v in padded], i64).reshape(len(padded), w),
        }
    )


def informative_pairs(
    distances: NumpyDistances, x: np.ndarray, count: int, near_m: float = 0.05
) -> list[int]:
    """The ``count`` collision pairs whose conservative distance is below ``near_m`` in the most
    states of ``x`` (N, 10) (ties: pair order), in pair order."""
    near = (distances.pair_distances(x, cutoff_m=near_m) < near_m).mean(axis=0)
    order = np.argsort(-near, kind="stable")[:count]
    return sorted(int(k) for k in order)


def fast_features_of(
    model: CoupledModel, x_valid: np.ndarray, count: int = FAST_PAIRS
) -> FastDistances:
    """The ``fast`` features' distances for ``model``: the ``count`` pairs most often near
    contact in valid states ``x_valid`` (N, 10) (`informative_pairs`: the pairs whose contact
    bounds the valid set), and every robot self-pair that a table can hold
    (`FastDistances.from_model`)."""
    distances = NumpyDistances.from_model(model)
    return FastDistances.from_model(
        model, informative_pairs(distances, x_valid, count), tables=True
    )


def capsule_features_of(
    model: CoupledModel, x: np.ndarray, count: int = CAPSULE_PAIRS
) -> TorchDistances:
    """The ``capsule`` features' distances for ``model``: its conservative model over the
    ``count`` pairs most often near contact in states ``x`` (N, 10) (`informative_pairs`)."""
    distances = NumpyDistances.from_model(model)
    return capsule_distances(distances, informative_pairs(distances, x, count))
