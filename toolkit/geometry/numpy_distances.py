"""NumPy backend: cheap, conservative, batched distances of a `CollisionSet`'s pairs.

Every moving body is replaced by its bounding capsules (they contain it); obstacles keep their
exact shapes. Per primitive pair:

- capsule to capsule (robot self-pairs, robot to arm), and capsule to a sphere or capsule
  obstacle: exact segment-to-segment distance minus both radii;
- capsule to a box or cylinder obstacle: the capsule is covered by a row of spheres along its axis
  (radius ``sqrt(r^2 + (d/2)^2)`` for centres ``d`` apart, so their union contains the capsule),
  and each sphere's distance is the obstacle's exact signed distance at its centre minus its radius.

A pair's distance is the smallest over its primitive pairs. Since the bounding bodies contain the
real ones, it never exceeds coal's; it is negative inside. With a cutoff, primitive pairs whose
bounding spheres are farther apart than it keep that cheap lower bound instead (`clearance`).

The other way round, `witness_distance` bounds from above the distance of a body to a solid
primitive (an obstacle, an arm capsule, the gripper cylinder): points on the body (on a mesh's
triangles, a round body's axis less its radius, a cylinder's surface) are measured with the
primitive's exact signed distance, and the smallest is at least the bodies' distance (negative
where a point is inside the primitive).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from toolkit.geometry.collision_set import ROUND, Body, CollisionSet, farthest_points
from toolkit.geometry.lie import dot
from toolkit.geometry.numpy_kinematics import NumpyKinematics
from toolkit.geometry.ops import NUMPY
from toolkit.geometry.primitives import segment_distance, signed_distance

if TYPE_CHECKING:
    from toolkit.geometry.described import Described

WITNESS_POINTS = 12  # points per body in `witness_distance`
Poses = dict[int, tuple[np.ndarray, np.ndarray]]  # joint id -> (R (N, 3, 3), p (N, 3)) [m]


def _rows_of(poses: Poses, joint: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A joint's poses at ``rows`` (identity for the world, joint 0)."""
    if joint == 0:
        return np.broadcast_to(np.eye(3), (len(rows), 3, 3)), np.zeros((len(rows), 3))
    R, p = poses[joint]
    return R[rows], p[rows]


def _aligned(o: Body) -> bool:
    """Whether an obstacle's frame has the world's axes."""
    return bool(np.allclose(o.placement[:3, :3], np.eye(3), rtol=0.0, atol=1e-15))


def _sdf(o: Body, c: np.ndarray, aligned: bool | None = None) -> np.ndarray:
    """Signed distance [m] of points ``c`` (3, ...) (component-major, in the body's joint frame:
    the world for an obstacle) to a primitive body (``aligned``: `_aligned` of it, if known)."""
    R, p = o.placement[:3, :3], o.placement[:3, 3]
    rel = [c[k] - p[k] for k in range(3)]
    if _aligned(o) if aligned is None else aligned:
        q = rel
    else:  # q = R^T (c - p)
        q = [R[0, i] * rel[0] + R[1, i] * rel[1] + R[2, i] * rel[2] for i in range(3)]
    return signed_distance(o.shape, q, o.size, NUMPY)


class NumpyDistances:
    """Batched conservative distances [m] of a collision set's pairs (see the module docstring).

    Args:
        collision_set: The bodies and pairs.
        kinematics: Batched kinematics of the same model.
        obstacle_kinds: Each obstacle's kind (``body``, ``furniture``, ``mount``), for
            `pairs_without`.
        sphere_spacing: Distance between sphere centres along a capsule, as a fraction of its
            radius, for box and cylinder obstacles (smaller: tighter cover, more spheres).
    """

    def __init__(
        self,
        collision_set: CollisionSet,
        kinematics: NumpyKinematics,
        obstacle_kinds: Mapping[str, str] = MappingProxyType({}),
        sphere_spacing: float = 0.75,
    ) -> None:
        self.collision_set = collision_set
        self.kinematics = kinematics
        self.obstacle_kinds = dict(obstacle_kinds)
        bodies = collision_set.bodies
        caps = [(k, c) for k, b in enumerate(bodies) if not b.obstacle for c in b.capsules]
        self._cap_body = np.array([k for k, _ in caps])
        self._cap_joint = np.array([bodies[k].joint for k, _ in caps])
        self._cap_a = np.array([c[0] for _, c in caps])
        self._cap_b = np.array([c[1] for _, c in caps])
        self._cap_r = np.array([c[2] for _, c in caps])
        self._cap_len = np.linalg.norm(self._cap_b - self._cap_a, axis=1)
        self._joints = tuple(sorted({int(j) for j in self._cap_joint if j > 0}))
        self._cap_by_joint = {
            int(j): np.flatnonzero(self._cap_joint == j) for j in sorted(set(self._cap_joint))
        }
        self.obstacles = tuple(b for b in bodies if b.obstacle)
        self._aligned = tuple(_aligned(o) for o in self.obstacles)
        self._build_spheres(sphere_spacing)
        self._build_pairs()
        self._build_witnesses()

    @classmethod
    def from_model(cls, model: Described) -> NumpyDistances:
        """The distances of a model's collision set (`toolkit.CoupledModel`), over its batched
        kinematics."""
        kinds = {o.name: o.kind for o in model.scene.obstacles}
        return cls(model.collision_set, NumpyKinematics(model.tree), kinds)

    def _build_spheres(self, spacing: float) -> None:
        """Sphere covers of the capsules (used against box and cylinder obstacles).

        Stored padded: capsule ``k`` has spheres at parameters ``_sphere_t[k]`` along its
        segment with radii ``_sphere_r[k]`` (S_max,), its last sphere repeated as padding.
        """
        ts, rs = [], []
        for length, r in zip(self._cap_len, self._cap_r, strict=True):
            n = max(1, math.ceil(length / (spacing * r))) + 1
            ts.append(np.linspace(0.0, 1.0, n))
            rs.append(math.sqrt(r**2 + (0.5 * length / (n - 1)) ** 2))
        s_max = max(len(t) for t in ts)
        self._sphere_t = np.array([np.pad(t, (0, s_max - len(t)), mode="edge") for t in ts])
        self._sphere_r = np.array(rs)
        # bounding sphere of each capsule: its segment's midpoint, radius half length + radius
        self._bound_r = 0.5 * self._cap_len + self._cap_r
        # ... and of its sphere cover (whose end spheres stick out of the capsule)
        self._cover_bound_r = 0.5 * self._cap_len + self._sphere_r

    def _build_pairs(self) -> None:
        bodies = self.collision_set.bodies
        obstacle_index = {id(o): k for k, o in enumerate(self.obstacles)}
        cc, cs, cb = [], [], []  # capsule-capsule, capsule-round obstacle, capsule-box/cylinder
        groups = []  # per pair: list of (kind, index)
        for pair in self.collision_set.pairs:
            a, b = bodies[pair.first], bodies[pair.second]
            items = []
            if a.obstacle or b.obstacle:
                o_body, body = (
                    (pair.first, pair.second) if a.obstacle else (pair.second, pair.first)
                )
                o = obstacle_index[id(bodies[o_body])]
                for k in np.flatnonzero(self._cap_body == body):
                    rows = cs if self.obstacles[o].shape in ROUND else cb
                    rows.append((k, o))
                    items.append((1 if rows is cs else 2, len(rows) - 1))
            else:
                for ka in np.flatnonzero(self._cap_body == pair.first):
                    for kb in np.flatnonzero(self._cap_body == pair.second):
                        cc.append((ka, kb))
                        items.append((0, len(cc) - 1))
            groups.append(items)
        self._cc = np.array(cc, dtype=int).reshape(-1, 2)
        self._cs = np.array(cs, dtype=int).reshape(-1, 2)
        self._cb = np.array(cb, dtype=int).reshape(-1, 2)
        offset = (0, len(cc), len(cc) + len(cs))
        order, starts = [], []
        for items in groups:
            starts.append(len(order))
            order.extend(offset[kind] + i for kind, i in items)
        self._order = np.array(order, dtype=int)
        self._pair_start = np.array(starts, dtype=int)
        # round obstacles as segments in the world (a sphere is a zero-length segment)
        round_caps = [
            o.capsules[0] if o.shape in ROUND else (o.placement[:3, 3],) * 2 + (0.0,)
            for o in self.obstacles
        ]
        self._obs_a = np.array([c[0] for c in round_caps]).reshape(-1, 3)
        self._obs_b = np.array([c[1] for c in round_caps]).reshape(-1, 3)
        self._obs_r = np.array([c[2] for c in round_caps])
        self._obs_p = np.array([o.placement[:3, 3] for o in self.obstacles]).reshape(-1, 3)
        # bounding sphere radius of each round obstacle
        self._obs_bound_r = np.array([o.size[0] + o.size[1] for o in self.obstacles])

    def _build_witnesses(self) -> None:
        """Per pair with a solid primitive (an obstacle, an arm capsule, the gripper cylinder)
        that is not two round bodies: the other body's joint, points on it (its joint frame),
        what they lose (a round body's radius), and the primitive."""
        bodies = self.collision_set.bodies
        self._witness: dict[int, tuple] = {}
        for k, pair in enumerate(self.collision_set.pairs):
            a, b = bodies[pair.first], bodies[pair.second]
            if (a.shape in ROUND and b.shape in ROUND) or a.shape == b.shape == "mesh":
                continue
            # the primitive: the obstacle, else the one that is not a mesh, else the unround one
            solid_b = b.obstacle or a.shape == "mesh" or (not a.obstacle and a.shape in ROUND)
            body, solid = (a, b) if solid_b else (b, a)
            points = farthest_points(body.points, WITNESS_POINTS)
            centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
            reach = float(np.linalg.norm(points - centre, axis=1).max())
            item = (body.joint, points.T.copy(), body.radius_m, solid, _aligned(solid))
            self._witness[k] = (*item, centre, reach)

    @property
    def witness_pairs(self) -> tuple[int, ...]:
        """The pairs `witness_distance` bounds (those with a solid primitive, but for two round
        bodies, whose exact distance is known)."""
        return tuple(self._witness)

    # -- evaluation ------------------------------------------------------------------------------
    def poses(self, x: np.ndarray) -> Poses:
        """World poses of the joints that carry capsules, for ``x`` (N, 10)."""
        return self.kinematics.walk(np.atleast_2d(np.asarray(x, dtype=float)), self._joints)

    def witness_distance(
        self, poses: Poses, pair: int, rows: np.ndarray, cutoff_m: float = math.inf
    ) -> np.ndarray:
        """An upper bound (M,) [m] on the distance of a `witness_pairs` pair at states ``rows``
        of ``poses``: the smallest exact signed distance of one body's points to the other, a
        solid primitive, less the first's radius (negative: the two overlap). Where that is at
        least ``cutoff_m`` (by the points' bounding sphere), +inf instead."""
        joint, points, radius, solid, aligned, centre, reach = self._witness[pair]
        R, p = _rows_of(poses, joint, rows)
        if solid.joint:  # into the moving primitive's joint frame
            Rs, ps = _rows_of(poses, solid.joint, rows)
            RsT = np.swapaxes(Rs, 1, 2)
            R, p = RsT @ R, np.einsum("nij,nj->ni", RsT, p - ps)
        out = np.full(len(rows), np.inf)
        c = np.einsum("nij,j->in", R, centre) + p.T  # (3, M)
        near = np.flatnonzero(_sdf(solid, c, aligned) - reach - radius < cutoff_m)
        if len(near):
            world = R[near] @ points + p[near][:, :, None]  # (m, 3, K)
            out[near] = _sdf(solid, world.transpose(1, 0, 2), aligned).min(axis=1) - radius
        return out

    def _segments3(
        self, x: np.ndarray, poses: Poses | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World end points of every capsule's segment, as (3, C, N) arrays [m]."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        poses = self.poses(x) if poses is None else poses
        n = x.shape[0]
        A = np.empty((3, len(self._cap_r), n))
        B = np.empty_like(A)
        for j, idx in self._cap_by_joint.items():
            if j == 0:  # fixed to the world (the robot's base)
                A[:, idx] = self._cap_a[idx].T[:, :, None]
                B[:, idx] = self._cap_b[idx].T[:, :, None]
                continue
            Rj, pj = poses[j]
            local = np.concatenate([self._cap_a[idx], self._cap_b[idx]], axis=0).T  # (3, 2m)
            world = (Rj.reshape(-1, 3) @ local).reshape(n, 3, -1).transpose(1, 2, 0)
            world = world + pj.T[:, None, :]
            A[:, idx], B[:, idx] = world[:, : len(idx)], world[:, len(idx) :]
        return A, B

    def capsule_spheres(self) -> tuple[tuple[int, np.ndarray, float], ...]:
        """The sphere cover of every moving body's bounding capsule, as measured against boxes
        and cylinders: ``(body index, centres (S, 3) in the body's joint frame [m], radius [m])``
        per capsule."""
        out = []
        for k, r in enumerate(self._sphere_r):
            t = np.unique(self._sphere_t[k])
            centres = self._cap_a[k] + t[:, None] * (self._cap_b[k] - self._cap_a[k])
            out.append((int(self._cap_body[k]), centres, float(r)))
        return tuple(out)

    def capsule_segments(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World end points (N, C, 3) and (N, C, 3) [m] of every bounding capsule's segment."""
        A, B = self._segments3(x)
        return A.transpose(2, 1, 0), B.transpose(2, 1, 0)

    def control_points(self, x: np.ndarray) -> np.ndarray:
        """Capsule segment end points (N, 2C, 3) [m]: the bodies' control points."""
        A, B = self.capsule_segments(x)
        return np.concatenate([A, B], axis=1)

    def _pair_distances_t(
        self, x: np.ndarray, cutoff_m: float = math.inf, poses: Poses | None = None
    ) -> np.ndarray:
        """Distances (P, N) [m], pairs first.

        Per primitive pair and state, a lower bound from bounding spheres (the capsule's, and the
        obstacle's or its exact signed distance at the capsule's midpoint) is computed first; only
        where it is below ``cutoff_m`` is the exact distance computed, elsewhere the bound (then
        at least ``cutoff_m``, and never above the exact value) is returned.
        """
        A, B = self._segments3(x, poses)
        n = A.shape[2]
        mid = 0.5 * (A + B)
        Rb = self._bound_r
        rows = []
        # capsule - capsule
        i, j = self._cc[:, 0], self._cc[:, 1]
        dm = mid[:, i] - mid[:, j]
        d = np.sqrt(dot(dm, dm)) - (Rb[i] + Rb[j])[:, None]
        near = np.nonzero(d < cutoff_m)
        if near[0].size:
            ii, jj, s = i[near[0]], j[near[0]], near[1]
            seg = segment_distance(A[:, ii, s], B[:, ii, s], A[:, jj, s], B[:, jj, s], NUMPY)
            d[near] = seg - self._cap_r[ii] - self._cap_r[jj]
        rows.append(d)
        # capsule - sphere or capsule obstacle
        if len(self._cs):
            i, o = self._cs[:, 0], self._cs[:, 1]
            dm = mid[:, i] - self._obs_p[o].T[:, :, None]
            d = np.sqrt(dot(dm, dm)) - (Rb[i] + self._obs_bound_r[o])[:, None]
            near = np.nonzero(d < cutoff_m)
            if near[0].size:
                ii, oo, s = i[near[0]], o[near[0]], near[1]
                seg = segment_distance(
                    A[:, ii, s], B[:, ii, s], self._obs_a[oo].T, self._obs_b[oo].T, NUMPY
                )
                d[near] = seg - self._cap_r[ii] - self._obs_r[oo]
            rows.append(d)
        # capsule - box or cylinder: sphere covers against the exact signed distance
        if len(self._cb):
            d = np.empty((len(self._cb), n))
            for o in np.unique(self._cb[:, 1]):
                items = np.flatnonzero(self._cb[:, 1] == o)
                caps = self._cb[items, 0]
                obstacle, aligned = self.obstacles[o], self._aligned[o]
                d[items] = (
                    _sdf(obstacle, mid[:, caps], aligned) - self._cover_bound_r[caps][:, None]
                )
                near = np.nonzero(d[items] < cutoff_m)
                if near[0].size:
                    k, s = caps[near[0]], near[1]
                    a, ab = A[:, k, s], B[:, k, s] - A[:, k, s]  # (3, M)
                    t = self._sphere_t[k].T  # (S_max, M)
                    centres = a[:, None, :] + t[None] * ab[:, None, :]
                    exact = (_sdf(obstacle, centres, aligned) - self._sphere_r[k]).min(axis=0)
                    d[items[near[0]], near[1]] = exact
            rows.append(d)
        d = np.concatenate(rows, axis=0)[self._order]
        return np.minimum.reduceat(d, self._pair_start, axis=0)

    def pair_distances(
        self, x: np.ndarray, cutoff_m: float = math.inf, poses: Poses | None = None
    ) -> np.ndarray:
        """Distance (N, P) [m] of each collision pair, in `CollisionSet.pairs` order.

        ``cutoff_m``: see `clearance`; ``poses``: `poses` of ``x``, if already known.
        """
        return self._pair_distances_t(x, cutoff_m, poses).T

    def clearance(
        self, x: np.ndarray, cutoff_m: float = math.inf, pairs: np.ndarray | None = None
    ) -> np.ndarray:
        """Smallest distance (N,) [m] over the collision pairs (or ``pairs``).

        With a finite ``cutoff_m``, pairs whose bounding spheres are at least that far apart
        count with that lower bound instead of their exact distance (much cheaper; the result is
        exact wherever it is below the cutoff, and at least the cutoff elsewhere). ``pairs``
        (indices into `CollisionSet.pairs`) restricts the minimum.
        """
        d = self._pair_distances_t(x, cutoff_m)
        return (d if pairs is None else d[pairs]).min(axis=0)

    def pairs_without(self, kind: str) -> np.ndarray:
        """Indices of the collision pairs that involve no obstacle of this ``kind``."""
        names = {name for name, k in self.obstacle_kinds.items() if k == kind}
        return np.array(
            [
                k
                for k, p in enumerate(self.collision_set.pairs)
                if not names & set(self.collision_set.names(p))
            ],
            dtype=int,
        )
