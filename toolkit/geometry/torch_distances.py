"""PyTorch backend: batched, differentiable signed distances of a `CollisionSet`'s pairs.

Unlike the conservative NumPy backend, these aim to be close to coal's distances, from either
side. A ``points`` pair is the smallest signed distance of the first body's surface points to
the second's exact shape (minus the first's radius when it is round): a robot mesh's 128 points
never read below the true distance while apart, and above it by millimetres; inside, a shallow
overlap between sampled points can still read positive. A ``segments`` pair is the distance of
the two bodies' capsules (exact for round bodies; for meshes, their bounding capsules, low by
their slack). All distances are in metres, negative inside; gradients flow to the joint angles
through the joint poses of `TorchKinematics.poses`. Everything is in buffers, so the module
reloads from a checkpoint's state dict alone (`TorchDistances.from_state_dict`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from toolkit.geometry.collision_set import ROUND, CollisionSet
from toolkit.geometry.ops import torch_ops
from toolkit.geometry.primitives import segment_distance, signed_distance

KINDS: tuple[str, ...] = ("box", "sphere", "cylinder", "capsule", "mesh")
_OPS = torch_ops()


def _components(v: torch.Tensor) -> tuple[torch.Tensor, ...]:
    return v[..., 0], v[..., 1], v[..., 2]


class TorchDistances(nn.Module):
    """Signed distances (N, P) [m] of a collision set's pairs (see the module docstring).

    ``points`` pairs are "groups" (sorted by the primitive's kind, padded to a common point
    count); ``segments`` pairs are sets of segment pairs. Build with `from_collision_set`;
    reload with `from_state_dict`.
    """

    BUFFERS: tuple[str, ...] = (
        "points",  # (G, K, 3) points in the point body's joint frame [m] (padded by repetition)
        "offset",  # (G, K) radius subtracted from each point's distance [m]
        "point_joint",  # (G,) Pinocchio joint id of the point body
        "body_joint",  # (G,) ... and of the primitive
        "placement",  # (G, 4, 4) primitive frame in its joint's frame
        "size",  # (G, 3) box: half sides; sphere: r; cylinder / capsule: r, half length [m]
        "pair",  # (G,) index of the collision pair
        "kind_start",  # (len(KINDS),) first group of each primitive kind (groups sorted by kind)
        "seg_a",  # (S, 3) segment ends in their joint's frame [m]
        "seg_b",  # (S, 3)
        "seg_joint",  # (S,)
        "seg_radius",  # (S,) [m]
        "seg_pair",  # (R,) collision pairs made of segment pairs ...
        "seg_item_a",  # (R, W) ... their segment pairs (padded by repetition)
        "seg_item_b",  # (R, W)
        "pair_count",  # () number of collision pairs
    )
    CHUNK = 1024  # states per evaluation chunk (bounds the memory of the point arrays)
    # precision of the point distances: float32 resolves 1e-7 m here at half the cost; float64
    # for finite-difference checks
    point_dtype: torch.dtype = torch.float32

    def __init__(self, tensors: dict[str, torch.Tensor]) -> None:
        super().__init__()
        missing = [n for n in self.BUFFERS if n not in tensors]
        if missing:
            raise ValueError(f"distance features lack {missing}")
        for name in self.BUFFERS:
            self.register_buffer(name, torch.as_tensor(tensors[name]).clone())
        self.pairs = int(self.pair_count)
        columns = torch.cat([self.pair, self.seg_pair])
        if sorted(columns.tolist()) != list(range(self.pairs)):
            raise ValueError("distance features must cover every collision pair exactly once")
        self.register_buffer("_order", torch.argsort(columns), persistent=False)
        starts = [*self.kind_start.tolist(), len(self.pair)]
        self._slices = [
            (KINDS[kind], starts[kind], starts[kind + 1])
            for kind in range(len(KINDS) - 1)
            if starts[kind + 1] > starts[kind]
        ]

    @classmethod
    def from_collision_set(cls, collision_set: CollisionSet) -> TorchDistances:
        """The distances of ``collision_set``'s pairs, in its order."""
        bodies = collision_set.bodies
        segs, seg_index = [], []
        for body in bodies:  # segments of meshes (bounding capsules) and round bodies (exact)
            used = body.capsules if body.shape in ("mesh", *ROUND) else ()
            seg_index.append(list(range(len(segs), len(segs) + len(used))))
            segs += [(a, b, body.joint, r) for a, b, r in used]
        groups, seg_items = [], {}
        for k, pair in enumerate(collision_set.pairs):
            if pair.kind == "segments":
                items = [(i, j) for i in seg_index[pair.first] for j in seg_index[pair.second]]
                if not items:
                    raise ValueError(f"pair {collision_set.names(pair)} has no capsules")
                seg_items[k] = items
                continue
            a, b = bodies[pair.first], bodies[pair.second]
            groups.append((KINDS.index(b.shape), k, a, b))
        if not groups:
            raise ValueError("the collision set has no pair of a body against a primitive")
        groups.sort(key=lambda g: (g[0], g[1]))
        width = max(len(a.points) for _, _, a, _ in groups)
        f64, i64 = torch.float64, torch.int64

        def tensor(values: list, dtype: torch.dtype = f64) -> torch.Tensor:
            return torch.as_tensor(np.array(values), dtype=dtype)

        kinds = [g[0] for g in groups]
        w = max((len(v) for v in seg_items.values()), default=1)
        padded = [v + [v[0]] * (w - len(v)) for v in seg_items.values()]
        return cls(
            {
                "points": tensor(
                    [
                        np.pad(a.points, ((0, width - len(a.points)), (0, 0)), "edge")
                        for *_, a, _ in groups
                    ]
                ),
                "offset": tensor([np.full(width, a.radius_m) for *_, a, _ in groups]),
                "point_joint": tensor([a.joint for *_, a, _ in groups], i64),
                "body_joint": tensor([b.joint for *_, b in groups], i64),
                "placement": tensor([b.placement for *_, b in groups]),
                "size": tensor([b.size for *_, b in groups]),
                "pair": tensor([k for _, k, _, _ in groups], i64),
                "kind_start": tensor(
                    [int(np.searchsorted(kinds, k)) for k in range(len(KINDS))], i64
                ),
                "seg_a": tensor([s[0] for s in segs]).reshape(-1, 3),
                "seg_b": tensor([s[1] for s in segs]).reshape(-1, 3),
                "seg_joint": tensor([s[2] for s in segs], i64),
                "seg_radius": tensor([s[3] for s in segs]),
                "pair_count": torch.tensor(len(collision_set.pairs)),
                "seg_pair": tensor(list(seg_items), i64),
                "seg_item_a": tensor([[i for i, _ in v] for v in padded], i64).reshape(
                    len(padded), w
                ),
                "seg_item_b": tensor([[j for _, j in v] for v in padded], i64).reshape(
                    len(padded), w
                ),
            }
        )

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor], prefix: str) -> TorchDistances:
        """Rebuild from a state dict whose buffers are under ``prefix`` (e.g. ``"distances."``)."""
        return cls({n: state[prefix + n] for n in cls.BUFFERS if prefix + n in state})

    def forward(self, poses: torch.Tensor) -> torch.Tensor:
        """Signed distances (N, P) [m] of the collision pairs, given the joint poses (N, J + 1,
        4, 4) of `TorchKinematics.poses`."""
        chunks = [poses[i : i + self.CHUNK] for i in range(0, len(poses), self.CHUNK)]
        return (
            torch.cat([self._distances(c) for c in chunks])
            if len(chunks) > 1
            else self._distances(poses)
        )

    def _distances(self, poses: torch.Tensor) -> torch.Tensor:
        # points in `point_dtype` (the bulk of the work); segment pairs in float64, whose
        # parallel-segment test needs the precision
        values = []
        if len(self.pair):
            P = poses.to(self.point_dtype)
            Tp = P[:, self.point_joint]  # (N, G, 4, 4)
            Tb = P[:, self.body_joint] @ self.placement.to(self.point_dtype)
            Rb_t = Tb[..., :3, :3].transpose(-1, -2)
            R = Rb_t @ Tp[..., :3, :3]  # point frame -> primitive frame
            t = (Rb_t @ (Tp[..., :3, 3] - Tb[..., :3, 3])[..., None]).squeeze(-1)
            q = self.points.to(self.point_dtype) @ R.transpose(-1, -2) + t[:, :, None, :]
            size = self.size.to(self.point_dtype)[None, :, None, :]
            d = torch.cat(
                [
                    signed_distance(k, _components(q[:, a:b]), _components(size[:, a:b]), _OPS)
                    for k, a, b in self._slices
                ],
                dim=1,
            )
            d = (d - self.offset.to(self.point_dtype)).min(dim=-1).values
            values.append(d.to(poses.dtype))
        if len(self.seg_pair):
            T = poses.to(torch.float64)[:, self.seg_joint]  # (N, S, 4, 4)
            A, B = (
                (T[..., :3, :3] @ local.to(torch.float64)[..., None]).squeeze(-1) + T[..., :3, 3]
                for local in (self.seg_a, self.seg_b)
            )
            ia, ib = self.seg_item_a, self.seg_item_b
            d = segment_distance(
                *(_components(v) for v in (A[:, ia], B[:, ia], A[:, ib], B[:, ib])), _OPS
            )
            d = d - (self.seg_radius[ia] + self.seg_radius[ib]).to(torch.float64)
            values.append(d.min(dim=-1).values.to(poses.dtype))
        return torch.cat(values, dim=1)[:, self._order]
