"""A cheap, conservative, batched stand-in for the coal distances of the coupled model.

Bodies become capsules: each UR5 collision mesh is cut into up to three pieces along its principal
axis (every triangle goes to the piece holding its centroid; a further piece is used when it saves
at least 10 % of the total capsule volume), and each piece is bounded by the smallest capsule,
along one of the piece's three principal axes, that covers all its triangles' vertices; the
gripper cylinder is bounded by the capsule on its axis; the arm's capsules are taken exactly. Each
capsule thus contains its part of the body. Distances, per primitive pair:

- capsule to capsule (robot self-pairs, robot to arm): exact segment-to-segment distance minus
  both radii;
- capsule to a sphere or capsule obstacle: exact, the same way;
- capsule to a box or cylinder obstacle: the capsule is covered by a row of spheres along its axis
  (radius ``sqrt(r^2 + (d/2)^2)`` for centres ``d`` apart, so their union contains the capsule),
  and each sphere's distance is the obstacle's exact signed distance at its centre minus its radius.

The proxy distance of a collision pair that `CoupledModel` checks is the smallest over its
primitive pairs. Since the proxy bodies contain the real ones, a proxy distance never exceeds
coal's (it is smaller by the bounding slack: 1 cm at the median, a few centimetres on the bulkier
UR5 links); it is negative inside. With a cutoff, primitive pairs whose bounding spheres are
farther apart than it keep that cheap lower bound instead (`CollisionProxy.clearance`). The MPPI
costs and the vector field use the proxy; executed states are still checked against the meshes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import coal
import numpy as np

from planners.batched_kinematics import BatchedKinematics
from toolkit.model import ROBOT_LINKS, CoupledModel

MAX_PIECES = 3  # capsules per robot mesh at most


@dataclass(frozen=True)
class Capsule:
    """A capsule fixed to a joint: segment ``a``-``b`` (3,) in the joint frame [m], radius [m]."""

    owner: str
    joint: int
    a: np.ndarray
    b: np.ndarray
    radius_m: float

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.b - self.a))

    @property
    def volume_m3(self) -> float:
        r = self.radius_m
        return math.pi * r * r * self.length_m + 4.0 / 3.0 * math.pi * r**3


def fit_capsule(points: np.ndarray, axis: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """The capsule along ``axis`` (default: the principal axis) covering all ``points``.

    The radius is the largest distance of a point from the axis line; the segment's ends are then
    pulled in as far as every point stays covered. Returns ``(a, b, radius)``.
    """
    centre = points.mean(axis=0)
    if axis is None:
        _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
        axis = vt[0]
    t = (points - centre) @ axis
    rho = np.linalg.norm((points - centre) - np.outer(t, axis), axis=1)
    r = float(rho.max())
    slack = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
    ta, tb = float(np.min(t + slack)), float(np.max(t - slack))
    if ta > tb:  # a blob: a single sphere
        ta = tb = 0.5 * (ta + tb)
    a, b = centre + ta * axis, centre + tb * axis
    r = float(np.max(_point_segment_distance(points, a, b)))  # exact cover (rounding)
    return a, b, np.float64(r * (1.0 + 1e-9) + 1e-12)


def fit_mesh_capsules(
    vertices: np.ndarray, triangles: np.ndarray, max_pieces: int = MAX_PIECES
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Capsules covering every triangle of a mesh (see the module docstring)."""
    centre = vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(vertices - centre, full_matrices=False)
    axis = vt[0]
    t_tri = ((vertices[triangles].mean(axis=1)) - centre) @ axis
    best, best_volume = None, math.inf
    for k in range(1, max_pieces + 1):
        edges = np.linspace(t_tri.min(), t_tri.max(), k + 1)
        piece = np.clip(np.searchsorted(edges, t_tri, side="right") - 1, 0, k - 1)
        caps = []
        for i in range(k):
            tris = triangles[piece == i]
            if len(tris) == 0:
                continue
            pts = vertices[np.unique(tris)]
            _, _, axes = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)
            caps.append(min((fit_capsule(pts, u) for u in axes), key=_capsule_volume))
        volume = sum(_capsule_volume(c) for c in caps)
        if volume < 0.9 * best_volume:  # another piece must save at least 10 %
            best, best_volume = caps, volume
    assert best is not None
    return [(a, b, float(r)) for a, b, r in best]


def _capsule_volume(capsule: tuple[np.ndarray, np.ndarray, float]) -> float:
    a, b, r = capsule
    return float(math.pi * r * r * np.linalg.norm(b - a) + 4.0 / 3.0 * math.pi * r**3)


def _point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = float(ab @ ab)
    t = np.zeros(len(points)) if den == 0.0 else np.clip((points - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=-1)


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distances between segments ``p1``-``q1`` and ``p2``-``q2`` (..., 3) [m], shape (...).

    Closest points by clamping the line parameters (Ericson, Real-Time Collision Detection,
    5.1.9); a zero-length segment is a point.
    """
    return _segment_distance3(
        *(np.moveaxis(np.asarray(v, dtype=float), -1, 0) for v in (p1, q1, p2, q2))
    )


def _dot3(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _segment_distance3(
    p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray
) -> np.ndarray:
    """`segment_distance` on component-major arrays (3, ...)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.maximum(_dot3(d1, d1), 1e-300)
    e = np.maximum(_dot3(d2, d2), 1e-300)
    f = _dot3(d2, r)
    c = _dot3(d1, r)
    b = _dot3(d1, d2)
    rr = _dot3(r, r)
    denom = a * e - b * b  # >= 0; zero for parallel segments
    ok = denom > 1e-12 * a * e
    s = np.clip(np.where(ok, b * f - c * e, 0.0) / np.where(ok, denom, 1.0), 0.0, 1.0)
    t = (b * s + f) / e
    s = np.where(t < 0.0, np.clip(-c / a, 0.0, 1.0), s)
    s = np.where(t > 1.0, np.clip((b - c) / a, 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    # |r + s d1 - t d2|^2, expanded
    d2_sq = rr + s * s * a + t * t * e + 2.0 * (s * c - t * f - s * t * b)
    return np.sqrt(np.maximum(d2_sq, 0.0))


@dataclass(frozen=True)
class _Obstacle:
    name: str
    shape: str
    R: np.ndarray  # world rotation of the primitive
    p: np.ndarray  # world position [m]
    size: np.ndarray  # box: half sides; sphere: (r,); cylinder/capsule: (r, half length)


def _sdf(o: _Obstacle, c: np.ndarray) -> np.ndarray:
    """Signed distance [m] of points ``c`` (3, ...) (component-major) to a box or cylinder."""
    rel = [c[k] - o.p[k] for k in range(3)]
    if np.allclose(o.R, np.eye(3), rtol=0.0, atol=1e-15):
        q = rel
    else:  # q = R^T (c - p)
        q = [o.R[0, i] * rel[0] + o.R[1, i] * rel[1] + o.R[2, i] * rel[2] for i in range(3)]
    if o.shape == "box":
        d = [np.abs(q[k]) - o.size[k] for k in range(3)]
    else:  # cylinder along z
        r, h = o.size
        d = [np.sqrt(q[0] * q[0] + q[1] * q[1]) - r, np.abs(q[2]) - h]
    outside = sum(np.maximum(dk, 0.0) ** 2 for dk in d)
    inside = d[0]
    for dk in d[1:]:
        inside = np.maximum(inside, dk)
    return np.sqrt(outside) + np.minimum(inside, 0.0)


class CollisionProxy:
    """Batched proxy distances [m] of the model's collision pairs (see the module docstring).

    Args:
        model: The coupled model (its collision geometry, owners and checked pairs).
        kinematics: Batched kinematics of the same model.
        sphere_spacing: Distance between sphere centres along a capsule, as a fraction of its
            radius, for box and cylinder obstacles (smaller: tighter cover, more spheres).
    """

    def __init__(
        self, model: CoupledModel, kinematics: BatchedKinematics, sphere_spacing: float = 0.75
    ) -> None:
        self.model = model
        self.kinematics = kinematics
        owners = model.owners
        capsules: list[Capsule] = []
        obstacles: dict[str, _Obstacle] = {}
        for gid, obj in enumerate(model.geom_model.geometryObjects):
            name = owners[gid]
            g = obj.geometry
            R, p = np.array(obj.placement.rotation), np.array(obj.placement.translation)
            joint = int(obj.parentJoint)
            if name in ROBOT_LINKS or name.startswith("human_"):
                if isinstance(g, coal.Cylinder | coal.Capsule):
                    a, b = np.array([[0, 0, -g.halfLength], [0, 0, g.halfLength]]) @ R.T + p
                    capsules.append(Capsule(name, joint, a, b, float(g.radius)))
                elif isinstance(g, coal.BVHModelBase):
                    verts = np.asarray(g.vertices()) @ R.T + p
                    tris = np.array(
                        [[g.tri_indices(i)[k] for k in range(3)] for i in range(g.num_tris)]
                    )
                    for a, b, r in fit_mesh_capsules(verts, tris):
                        capsules.append(Capsule(name, joint, a, b, r))
                else:  # pragma: no cover - the UR5 has meshes, the gripper a cylinder
                    raise NotImplementedError(f"body geometry {type(g).__name__} of {name}")
            else:
                if joint != 0:  # pragma: no cover - obstacles are fixed to the world
                    raise NotImplementedError(f"obstacle {name} moves")
                if isinstance(g, coal.Box):
                    shape, size = "box", np.array(g.halfSide)
                elif isinstance(g, coal.Sphere):
                    shape, size = "sphere", np.array([g.radius])
                elif isinstance(g, coal.Cylinder):
                    shape, size = "cylinder", np.array([g.radius, g.halfLength])
                elif isinstance(g, coal.Capsule):
                    shape, size = "capsule", np.array([g.radius, g.halfLength])
                else:  # pragma: no cover
                    raise NotImplementedError(f"obstacle geometry {type(g).__name__}")
                if name in obstacles:  # pragma: no cover - one primitive per obstacle
                    raise NotImplementedError(f"obstacle {name} has several primitives")
                obstacles[name] = _Obstacle(name, shape, R, p, size)
        self.capsules = tuple(capsules)
        self.obstacles = tuple(obstacles.values())
        self._joints = tuple(sorted({c.joint for c in capsules if c.joint > 0}))
        self._cap_a = np.array([c.a for c in capsules])
        self._cap_b = np.array([c.b for c in capsules])
        self._cap_r = np.array([c.radius_m for c in capsules])
        self._cap_by_joint = {
            j: np.array([k for k, c in enumerate(capsules) if c.joint == j])
            for j in sorted({c.joint for c in capsules})
        }
        self._build_spheres(sphere_spacing)
        self._build_pairs()

    def _build_spheres(self, spacing: float) -> None:
        """Sphere covers of the capsules (used against box and cylinder obstacles).

        Stored padded: capsule ``k`` has spheres at parameters ``_sphere_t[k]`` along its
        segment with radii ``_sphere_r[k]`` (S_max,), its last sphere repeated as padding.
        """
        ts, rs = [], []
        for cap in self.capsules:
            n = max(1, math.ceil(cap.length_m / (spacing * cap.radius_m))) + 1
            d = cap.length_m / (n - 1)
            ts.append(np.linspace(0.0, 1.0, n))
            rs.append(math.sqrt(cap.radius_m**2 + (0.5 * d) ** 2))
        s_max = max(len(t) for t in ts)
        self._sphere_t = np.array([np.pad(t, (0, s_max - len(t)), mode="edge") for t in ts])
        self._sphere_r = np.array(rs)
        self.sphere_count = sum(len(t) for t in ts)
        # bounding sphere of each capsule: its segment's midpoint, radius half length + radius
        self._bound_r = np.array([0.5 * c.length_m + c.radius_m for c in self.capsules])
        # ... and of its sphere cover (whose end spheres stick out of the capsule)
        self._cover_bound_r = np.array(
            [0.5 * c.length_m + r for c, r in zip(self.capsules, self._sphere_r, strict=True)]
        )

    def _build_pairs(self) -> None:
        caps_of: dict[str, list[int]] = {}
        for k, c in enumerate(self.capsules):
            caps_of.setdefault(c.owner, []).append(k)
        obstacle_index = {o.name: k for k, o in enumerate(self.obstacles)}
        cc, cs, cb = [], [], []  # capsule-capsule, capsule-round obstacle, capsule-box/cylinder
        groups = []  # per model pair: list of (kind, index)
        for cp in self.model.pairs:
            a, b = cp.first, cp.second
            items = []
            if a in obstacle_index or b in obstacle_index:
                o_name, body = (a, b) if a in obstacle_index else (b, a)
                o = obstacle_index[o_name]
                for k in caps_of[body]:
                    if self.obstacles[o].shape in ("sphere", "capsule"):
                        cs.append((k, o))
                        items.append((1, len(cs) - 1))
                    else:
                        cb.append((k, o))
                        items.append((2, len(cb) - 1))
            else:
                for ka in caps_of[a]:
                    for kb in caps_of[b]:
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
        seg = []
        for o in self.obstacles:
            h = o.size[1] if o.shape == "capsule" else 0.0
            seg.append((o.p - h * o.R[:, 2], o.p + h * o.R[:, 2], o.size[0]))
        self._obs_a = np.array([s[0] for s in seg]).reshape(-1, 3)
        self._obs_b = np.array([s[1] for s in seg]).reshape(-1, 3)
        self._obs_r = np.array([s[2] for s in seg])
        # bounding sphere of each obstacle (centre, radius)
        self._obs_bound_r = np.array(
            [o.size[0] + (o.size[1] if o.shape == "capsule" else 0.0) for o in self.obstacles]
        )

    # -- evaluation ------------------------------------------------------------------------------
    def _segments3(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World end points of every capsule's segment, as (3, C, N) arrays [m]."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        poses = self.kinematics._walk(x, self._joints)
        n = x.shape[0]
        A = np.empty((3, len(self.capsules), n))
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

    def capsule_segments(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World end points (N, C, 3) and (N, C, 3) [m] of every proxy capsule's segment."""
        A, B = self._segments3(x)
        return A.transpose(2, 1, 0), B.transpose(2, 1, 0)

    def control_points(self, x: np.ndarray) -> np.ndarray:
        """Capsule segment end points (N, 2C, 3) [m]: the bodies' control points."""
        A, B = self.capsule_segments(x)
        return np.concatenate([A, B], axis=1)

    def _pair_distances_t(self, x: np.ndarray, cutoff_m: float = math.inf) -> np.ndarray:
        """Proxy distances (P, N) [m], pairs first.

        Per primitive pair and state, a lower bound from bounding spheres (the capsule's, and the
        obstacle's or its exact signed distance at the capsule's midpoint) is computed first; only
        where it is below ``cutoff_m`` is the exact proxy distance computed, elsewhere the bound
        (then at least ``cutoff_m``, and never above the exact value) is returned.
        """
        A, B = self._segments3(x)
        n = A.shape[2]
        mid = 0.5 * (A + B)
        Rb = self._bound_r
        rows = []
        # capsule - capsule
        i, j = self._cc[:, 0], self._cc[:, 1]
        dm = mid[:, i] - mid[:, j]
        d = np.sqrt(_dot3(dm, dm)) - (Rb[i] + Rb[j])[:, None]
        near = np.nonzero(d < cutoff_m)
        if near[0].size:
            ii, jj, s = i[near[0]], j[near[0]], near[1]
            d[near] = (
                _segment_distance3(A[:, ii, s], B[:, ii, s], A[:, jj, s], B[:, jj, s])
                - self._cap_r[ii]
                - self._cap_r[jj]
            )
        rows.append(d)
        # capsule - sphere or capsule obstacle
        if len(self._cs):
            i, o = self._cs[:, 0], self._cs[:, 1]
            dm = mid[:, i] - np.array([self.obstacles[k].p for k in o]).T[:, :, None]
            d = np.sqrt(_dot3(dm, dm)) - (Rb[i] + self._obs_bound_r[o])[:, None]
            near = np.nonzero(d < cutoff_m)
            if near[0].size:
                ii, oo, s = i[near[0]], o[near[0]], near[1]
                d[near] = (
                    _segment_distance3(
                        A[:, ii, s], B[:, ii, s], self._obs_a[oo].T, self._obs_b[oo].T
                    )
                    - self._cap_r[ii]
                    - self._obs_r[oo]
                )
            rows.append(d)
        # capsule - box or cylinder: sphere covers against the exact signed distance
        if len(self._cb):
            d = np.empty((len(self._cb), n))
            for o in np.unique(self._cb[:, 1]):
                items = np.flatnonzero(self._cb[:, 1] == o)
                caps = self._cb[items, 0]
                obstacle = self.obstacles[o]
                d[items] = _sdf(obstacle, mid[:, caps]) - self._cover_bound_r[caps][:, None]
                near = np.nonzero(d[items] < cutoff_m)
                if near[0].size:
                    k, s = caps[near[0]], near[1]
                    a, ab = A[:, k, s], B[:, k, s] - A[:, k, s]  # (3, M)
                    t = self._sphere_t[k].T  # (S_max, M)
                    centres = a[:, None, :] + t[None] * ab[:, None, :]
                    exact = (_sdf(obstacle, centres) - self._sphere_r[k]).min(axis=0)
                    d[items[near[0]], near[1]] = exact
            rows.append(d)
        d = np.concatenate(rows, axis=0)[self._order]
        return np.minimum.reduceat(d, self._pair_start, axis=0)

    def pair_distances(self, x: np.ndarray, cutoff_m: float = math.inf) -> np.ndarray:
        """Proxy distance (N, P) [m] of each model collision pair, in `CoupledModel.pairs` order.

        ``cutoff_m``: see `clearance`.
        """
        return self._pair_distances_t(x, cutoff_m).T

    def clearance(
        self, x: np.ndarray, cutoff_m: float = math.inf, pairs: np.ndarray | None = None
    ) -> np.ndarray:
        """Smallest proxy distance (N,) [m] over the model's collision pairs (or ``pairs``).

        With a finite ``cutoff_m``, pairs whose bounding spheres are at least that far apart
        count with that lower bound instead of their exact proxy distance (much cheaper; the
        result is exact wherever it is below the cutoff, and at least the cutoff elsewhere).
        ``pairs`` (indices into `CoupledModel.pairs`) restricts the minimum.
        """
        d = self._pair_distances_t(x, cutoff_m)
        return (d if pairs is None else d[pairs]).min(axis=0)

    def pairs_without(self, kind: str) -> np.ndarray:
        """Indices of the model's collision pairs that involve no obstacle of this ``kind``."""
        names = {o.name for o in self.model.scene.obstacles if o.kind == kind}
        return np.array(
            [
                k
                for k, p in enumerate(self.model.pairs)
                if p.first not in names and p.second not in names
            ],
            dtype=int,
        )
