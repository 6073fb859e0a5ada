"""Batched, differentiable signed distances of the model's collision pairs, in PyTorch.

The checker's collision features. Unlike the planners' conservative `CollisionProxy`, these aim
to be close to coal's distances, from either side:

- a robot mesh is a set of points on its surface (its triangles' barycentric grids at
  ``segment_spacing_m``, thinned to ``mesh_points`` by farthest-point sampling); against a
  primitive (an obstacle, the gripper's cylinder, an arm capsule), the pair's distance is the
  smallest signed distance of a point to the primitive (never below the true distance while
  apart; with 128 points, above it by up to 3 mm at the median and 1.3 cm at the 99th
  percentile on the longest UR5 links, over 30,000 supine states). Inside, a shallow overlap
  between sampled points can still read positive (about one colliding mesh-gripper state in
  ten, by up to 1 cm, on random seated states), which the network has to learn around;
- a round body (an arm capsule, a sphere) against a box or cylinder: the smallest signed
  distance of points along its segment (``segment_spacing_m`` apart) minus its radius;
- round against round: exact segment-to-segment distance minus both radii;
- a cylinder against a box: 128 points on it, most on its rims (a face meets them first), the
  rest on side lines and cap rings;
- mesh against mesh (robot self-pairs): the segment distance of their proxy capsules (these
  bound the meshes, so that distance is low by their slack).

All distances are in metres, negative inside; gradients flow to the joint angles through the
joint poses of `learn.torch_kinematics.TorchKinematics.poses`. Everything the module needs is in
its buffers, so it reloads from a checkpoint's state dict alone
(`DistanceFeatures.from_state_dict`).
"""

from __future__ import annotations

import math

import coal
import numpy as np
import torch
from torch import nn

from planners.batched_kinematics import BatchedKinematics
from planners.collision_proxy import CollisionProxy
from toolkit.model import CoupledModel

KINDS: tuple[str, ...] = ("box", "sphere", "cylinder", "capsule", "mesh")
_BOX, _SPHERE, _CYLINDER, _CAPSULE, _MESH = range(len(KINDS))
_ROUND = (_SPHERE, _CAPSULE)
_EPS = 1e-12  # inside square roots, so that gradients stay finite at zero


def farthest_points(points: np.ndarray, k: int) -> np.ndarray:
    """``k`` of ``points`` (M, 3) by farthest-point sampling, starting from the one farthest from
    their centroid (deterministic); all of them when ``k >= M``."""
    points = np.unique(np.asarray(points, dtype=float), axis=0)
    if k >= len(points):
        return points
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))]
    d = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(k - 1):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return points[chosen]


def surface_points(vertices: np.ndarray, triangles: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points on a triangle mesh: each triangle's barycentric grid with edges at most
    ``spacing_m`` (so the corners, and points inside long faces)."""
    out = [vertices]
    for tri in vertices[triangles]:
        longest = max(np.linalg.norm(tri[i] - tri[(i + 1) % 3]) for i in range(3))
        n = math.ceil(longest / spacing_m)
        if n < 2:
            continue
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        w = np.stack([i[keep], j[keep], n - i[keep] - j[keep]], axis=1) / n
        out.append(w @ tri)
    return np.concatenate(out)


def _cylinder_points(
    radius: float, half_length: float, per_rim: int = 28, lines: int = 10, heights: int = 5
) -> np.ndarray:
    """128 points on a cylinder along z (its own frame): ``per_rim`` on each rim (where a solid's
    face meets it first), ``lines`` side lines at ``heights`` inner heights, and each cap's
    centre and a ring of ``lines`` at half the radius."""

    def ring(n: int, rho: float, z: float) -> np.ndarray:
        a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        return np.stack([rho * np.cos(a), rho * np.sin(a), np.full(n, z)], axis=1)

    pts = [ring(per_rim, radius, z) for z in (-half_length, half_length)]
    pts += [
        ring(lines, radius, z) for z in np.linspace(-half_length, half_length, heights + 2)[1:-1]
    ]
    for z in (-half_length, half_length):
        pts += [np.array([[0.0, 0.0, z]]), ring(lines, 0.5 * radius, z)]
    return np.concatenate(pts)


def _box_points(half: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points over the whole surface of a box (its own frame), about ``spacing_m`` apart on
    each face (corners and edges included)."""
    half = np.asarray(half, dtype=float)
    axes = [np.linspace(-h, h, max(2, math.ceil(2.0 * h / spacing_m) + 1)) for h in half]
    faces = []
    for k in range(3):
        i, j = [m for m in range(3) if m != k]
        u, v = np.meshgrid(axes[i], axes[j], indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.zeros((u.size, 3))
            face[:, i], face[:, j], face[:, k] = u.ravel(), v.ravel(), sign * half[k]
            faces.append(face)
    return np.unique(np.concatenate(faces), axis=0)


def segment_distance(
    p1: torch.Tensor, q1: torch.Tensor, p2: torch.Tensor, q2: torch.Tensor
) -> torch.Tensor:
    """Distances between segments ``p1``-``q1`` and ``p2``-``q2`` (..., 3), shape (...).

    Closest points by clamping the line parameters (Ericson, Real-Time Collision Detection,
    5.1.9), as in `planners.collision_proxy.segment_distance`; differentiable almost everywhere.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = (d1 * d1).sum(-1).clamp_min(1e-30)
    e = (d2 * d2).sum(-1).clamp_min(1e-30)
    f = (d2 * r).sum(-1)
    c = (d1 * r).sum(-1)
    b = (d1 * d2).sum(-1)
    denom = a * e - b * b
    ok = denom > 1e-12 * a * e
    s = torch.where(ok, (b * f - c * e) / torch.where(ok, denom, torch.ones_like(denom)), 0.0)
    s = s.clamp(0.0, 1.0)
    t = (b * s + f) / e
    s = torch.where(t < 0.0, (-c / a).clamp(0.0, 1.0), s)
    s = torch.where(t > 1.0, ((b - c) / a).clamp(0.0, 1.0), s)
    t = t.clamp(0.0, 1.0)
    gap = r + s[..., None] * d1 - t[..., None] * d2
    return torch.sqrt((gap * gap).sum(-1) + _EPS)


def _signed_distance(kind: int, q: torch.Tensor, size: torch.Tensor) -> torch.Tensor:
    """Signed distance [m] of points ``q`` (..., 3), given in the primitive's frame; ``size``
    (..., 3) broadcasts against ``q``."""
    if kind == _SPHERE:
        return torch.sqrt((q * q).sum(-1) + _EPS) - size[..., 0]
    if kind == _CAPSULE:
        r, h = size[..., 0], size[..., 1]
        axial = torch.minimum(torch.maximum(q[..., 2], -h), h)
        off = torch.stack([q[..., 0], q[..., 1], q[..., 2] - axial], dim=-1)
        return torch.sqrt((off * off).sum(-1) + _EPS) - r
    if kind == _BOX:
        d = q.abs() - size
    else:  # cylinder along z
        radial = torch.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + _EPS)
        d = torch.stack([radial - size[..., 0], q[..., 2].abs() - size[..., 1]], dim=-1)
    sq = (d.clamp_min(0.0) ** 2).sum(-1)
    positive = sq > 0.0
    outside = torch.where(positive, torch.sqrt(torch.where(positive, sq, 1.0)), 0.0)
    return outside + d.max(dim=-1).values.clamp_max(0.0)


class DistanceFeatures(nn.Module):
    """Signed distances (N, P) [m] of a `CoupledModel`'s collision pairs (see module docstring).

    Each pair is one item: either points of one body against the signed distance of a
    primitive ("groups", sorted by the primitive's kind, padded to a common point count), or a
    set of segment pairs (round bodies, and the proxy capsules of meshes). Build with
    `from_model`; reload with `from_state_dict`.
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
            (kind, starts[kind], starts[kind + 1])
            for kind in range(len(KINDS) - 1)
            if starts[kind + 1] > starts[kind]
        ]

    @classmethod
    def from_model(
        cls,
        model: CoupledModel,
        mesh_points: int = 128,
        segment_spacing_m: float = 0.01,
    ) -> DistanceFeatures:
        """The distance features of ``model``'s collision pairs (in `CoupledModel.pairs` order).

        ``mesh_points``: points kept per robot mesh (farthest-point sampled from its surface at
        ``segment_spacing_m``); ``segment_spacing_m``: spacing of points along round bodies.
        """
        if mesh_points < 1 or not segment_spacing_m > 0:
            raise ValueError("mesh_points must be >= 1 and segment_spacing_m positive")
        proxy = CollisionProxy(model, BatchedKinematics(model))
        bodies: dict[str, dict] = {}
        for gid, obj in enumerate(model.geom_model.geometryObjects):
            owner = model.owners[gid]
            if owner in bodies:  # pragma: no cover - one geometry per body in our models
                raise NotImplementedError(f"{owner} has several geometries")
            bodies[owner] = cls._body(obj, owner, proxy, mesh_points, segment_spacing_m)
        groups: list[dict] = []
        segs: list[tuple[np.ndarray, np.ndarray, int, float]] = []
        seg_index: dict[str, list[int]] = {}
        for name, body in bodies.items():
            seg_index[name] = list(range(len(segs), len(segs) + len(body["segments"])))
            segs += [(a, b, body["joint"], r) for a, b, r in body["segments"]]
        seg_items: dict[int, list[tuple[int, int]]] = {}
        for k, cp in enumerate(model.pairs):
            a, b = bodies[cp.first], bodies[cp.second]
            ka, kb = a["kind"], b["kind"]
            if (ka == _MESH and kb == _MESH) or (ka in _ROUND and kb in _ROUND):
                seg_items[k] = [(i, j) for i in seg_index[cp.first] for j in seg_index[cp.second]]
                continue
            # points of one body against the other's signed distance: a mesh's, else a round
            # body's (with its radius), else (two solids) the moving one's
            if not (ka == _MESH or (kb != _MESH and ka in _ROUND)) and (
                kb == _MESH or kb in _ROUND or a["joint"] == 0
            ):
                a, b = b, a
            groups.append(
                {
                    "kind": b["kind"],
                    "points": a["points"],
                    "offset": np.full(len(a["points"]), a["radius"]),
                    "point_joint": a["joint"],
                    "body_joint": b["joint"],
                    "placement": b["placement"],
                    "size": b["size"],
                    "pair": k,
                }
            )
        if not groups:
            raise ValueError("the model has no pair of a body against a primitive")
        empty = [model.pairs[k] for k, v in seg_items.items() if not v]
        if empty:
            raise ValueError(f"pairs without proxy capsules: {empty}")
        groups.sort(key=lambda g: (g["kind"], g["pair"]))
        width = max(len(g["points"]) for g in groups)
        f64, i64 = torch.float64, torch.int64

        def column(field: str, dtype: torch.dtype) -> torch.Tensor:
            return torch.as_tensor(np.array([g[field] for g in groups]), dtype=dtype)

        kinds = [g["kind"] for g in groups]
        tensors = {
            "points": torch.as_tensor(
                np.array(
                    [
                        np.pad(g["points"], ((0, width - len(g["points"])), (0, 0)), "edge")
                        for g in groups
                    ]
                ),
                dtype=f64,
            ),
            "offset": torch.as_tensor(
                np.array(
                    [np.pad(g["offset"], (0, width - len(g["offset"])), "edge") for g in groups]
                ),
                dtype=f64,
            ),
            "point_joint": column("point_joint", i64),
            "body_joint": column("body_joint", i64),
            "placement": column("placement", f64),
            "size": column("size", f64),
            "pair": column("pair", i64),
            "kind_start": torch.as_tensor(
                [int(np.searchsorted(kinds, k)) for k in range(len(KINDS))], dtype=i64
            ),
            "seg_a": torch.as_tensor(np.array([s[0] for s in segs]).reshape(-1, 3), dtype=f64),
            "seg_b": torch.as_tensor(np.array([s[1] for s in segs]).reshape(-1, 3), dtype=f64),
            "seg_joint": torch.as_tensor([s[2] for s in segs], dtype=i64),
            "seg_radius": torch.as_tensor([s[3] for s in segs], dtype=f64),
            "pair_count": torch.tensor(len(model.pairs)),
        }
        w = max((len(v) for v in seg_items.values()), default=1)
        padded = [v + [v[0]] * (w - len(v)) for v in seg_items.values()]
        tensors["seg_pair"] = torch.as_tensor(list(seg_items), dtype=i64)
        tensors["seg_item_a"] = torch.as_tensor([[i for i, _ in v] for v in padded], dtype=i64)
        tensors["seg_item_b"] = torch.as_tensor([[j for _, j in v] for v in padded], dtype=i64)
        tensors["seg_item_a"] = tensors["seg_item_a"].reshape(len(padded), w)
        tensors["seg_item_b"] = tensors["seg_item_b"].reshape(len(padded), w)
        return cls(tensors)

    @staticmethod
    def _body(
        obj: object, owner: str, proxy: CollisionProxy, mesh_points: int, spacing_m: float
    ) -> dict:
        """One body's kind, primitive, points and segments, in its joint's frame."""
        g, joint = obj.geometry, int(obj.parentJoint)
        M = obj.placement.homogeneous
        R, p = M[:3, :3], M[:3, 3]
        body = {"joint": joint, "placement": M, "size": np.zeros(3), "radius": 0.0}
        if isinstance(g, coal.BVHModelBase):
            verts = np.asarray(g.vertices()) @ R.T + p
            tris = np.array([[g.tri_indices(i)[k] for k in range(3)] for i in range(g.num_tris)])
            body["kind"] = _MESH
            body["points"] = farthest_points(surface_points(verts, tris, spacing_m), mesh_points)
            body["segments"] = [(c.a, c.b, c.radius_m) for c in proxy.capsules if c.owner == owner]
            return body
        if isinstance(g, coal.Box):
            kind, size = _BOX, np.array(g.halfSide)
            local = farthest_points(_box_points(size, spacing_m), mesh_points)
        elif isinstance(g, coal.Sphere):
            kind, size, local = _SPHERE, np.array([g.radius, 0.0, 0.0]), np.zeros((1, 3))
        elif isinstance(g, coal.Cylinder):
            kind, size = _CYLINDER, np.array([g.radius, g.halfLength, 0.0])
            local = _cylinder_points(g.radius, g.halfLength)
        elif isinstance(g, coal.Capsule):
            kind, size = _CAPSULE, np.array([g.radius, g.halfLength, 0.0])
            n = max(2, math.ceil(2 * g.halfLength / spacing_m) + 1)
            local = np.outer(np.linspace(-g.halfLength, g.halfLength, n), [0.0, 0.0, 1.0])
        else:  # pragma: no cover
            raise NotImplementedError(f"geometry {type(g).__name__} of {owner}")
        body.update(kind=kind, size=size, points=local @ R.T + p, segments=[])
        if kind in _ROUND:
            h = float(size[1]) if kind == _CAPSULE else 0.0
            body["radius"] = float(size[0])
            body["segments"] = [(p - h * R[:, 2], p + h * R[:, 2], float(size[0]))]
        return body

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor], prefix: str) -> DistanceFeatures:
        """Rebuild from a state dict whose buffers are under ``prefix`` (e.g. ``"distances."``)."""
        return cls({n: state[prefix + n] for n in cls.BUFFERS if prefix + n in state})

    def forward(self, poses: torch.Tensor) -> torch.Tensor:
        """Signed distances (N, P) [m] of the collision pairs, given the joint poses (N, J + 1,
        4, 4) of `TorchKinematics.poses`."""
        if poses.shape[0] > self.CHUNK:
            return torch.cat(
                [
                    self._distances(poses[i : i + self.CHUNK])
                    for i in range(0, len(poses), self.CHUNK)
                ]
            )
        return self._distances(poses)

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
                [_signed_distance(k, q[:, a:b], size[:, a:b]) for k, a, b in self._slices], dim=1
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
            d = segment_distance(A[:, ia], B[:, ia], A[:, ib], B[:, ib])
            d = d - (self.seg_radius[ia] + self.seg_radius[ib]).to(torch.float64)
            values.append(d.min(dim=-1).values.to(poses.dtype))
        return torch.cat(values, dim=1)[:, self._order]


DISTANCE_SCALES_M: tuple[tuple[float, float], ...] = ((-0.1, 0.3), (-0.03, 0.03), (-0.005, 0.005))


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
