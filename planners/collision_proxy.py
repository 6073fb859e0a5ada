"""A cheap, conservative, batched stand-in for the coal distances of the coupled model.

Every robot collision body (the UR5's meshes, the gripper cylinder) is bounded by one capsule
fitted to its vertices (principal axis, the smallest radius that covers every vertex); the arm's
capsules are taken exactly. Each capsule is then covered by a row of spheres along its axis, of
radius ``sqrt(r^2 + (d/2)^2)`` for centres ``d`` apart, so the union of spheres contains the
capsule, which contains the body. Obstacles (boxes, spheres, cylinders, capsules) keep their exact
signed distance functions. For each collision pair that `CoupledModel` checks, the proxy distance
is the smallest sphere-to-obstacle, sphere-to-arm-capsule or sphere-to-sphere distance; since the
proxy bodies contain the real ones, a proxy distance never exceeds coal's (it may be smaller by the
bounding slack, a few centimetres on the bulkier UR5 links). The proxy is used for the MPPI costs
and the vector field; executed states are still checked against the full meshes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import coal
import numpy as np

from planners.batched_kinematics import BatchedKinematics
from toolkit.model import ROBOT_LINKS, CoupledModel


@dataclass(frozen=True)
class Capsule:
    """A capsule in a joint frame: segment ``a``-``b`` (3,) [m] and radius [m]."""

    owner: str
    joint: int
    a: np.ndarray
    b: np.ndarray
    radius_m: float


def fit_capsule(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The capsule along the points' principal axis with the smallest radius covering them all.

    The radius is the largest distance of a point from the axis; the segment's ends are then
    pulled in as far as every point stays covered. Returns ``(a, b, radius)``.
    """
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    u = vt[0]
    t = (points - centre) @ u
    rho = np.linalg.norm((points - centre) - np.outer(t, u), axis=1)
    r = float(rho.max())
    slack = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
    ta, tb = float(np.min(t + slack)), float(np.max(t - slack))
    if ta > tb:  # a blob: a single sphere
        ta = tb = 0.5 * (ta + tb)
    a, b = centre + ta * u, centre + tb * u
    r = float(np.max(_point_segment_distance(points, a, b)))  # exact cover (rounding)
    return a, b, r * (1.0 + 1e-9)


def _point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = float(ab @ ab)
    t = np.zeros(len(points)) if den == 0.0 else np.clip((points - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=-1)


def _segment_distance_batched(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances of points ``c`` (N, S, 3) to segments ``a``-``b`` (N, 3) [m], (N, S)."""
    ab = b - a
    den = np.maximum(np.einsum("ni,ni->n", ab, ab), 1e-300)
    t = np.clip(np.einsum("nsi,ni->ns", c - a[:, None], ab) / den[:, None], 0.0, 1.0)
    return np.linalg.norm(c - (a[:, None] + t[..., None] * ab[:, None]), axis=-1)


@dataclass(frozen=True)
class _Obstacle:
    name: str
    shape: str
    R: np.ndarray  # world rotation of the primitive
    p: np.ndarray  # world position [m]
    size: np.ndarray  # box: half sides; sphere: (r,); cylinder/capsule: (r, half length)


def _sdf(o: _Obstacle, c: np.ndarray) -> np.ndarray:
    """Signed distance [m] of points ``c`` (..., 3) to an obstacle (negative inside)."""
    q = (c - o.p) @ o.R  # local coordinates: R^T (c - p)
    if o.shape == "sphere":
        return np.linalg.norm(q, axis=-1) - o.size[0]
    if o.shape == "box":
        d = np.abs(q) - o.size
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
        return outside + np.minimum(d.max(axis=-1), 0.0)
    r, h = o.size
    if o.shape == "cylinder":
        d = np.stack([np.hypot(q[..., 0], q[..., 1]) - r, np.abs(q[..., 2]) - h], axis=-1)
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
        return outside + np.minimum(d.max(axis=-1), 0.0)
    z = np.clip(q[..., 2], -h, h)  # capsule
    return np.linalg.norm(q - np.stack([0 * z, 0 * z, z], axis=-1), axis=-1) - r


class CollisionProxy:
    """Batched proxy distances [m] of the model's collision pairs (see the module docstring).

    Args:
        model: The coupled model (its collision geometry, owners and checked pairs).
        kinematics: Batched kinematics of the same model.
        sphere_spacing: Distance between sphere centres along a capsule, as a fraction of its
            radius (smaller: tighter cover, more spheres).
    """

    def __init__(
        self, model: CoupledModel, kinematics: BatchedKinematics, sphere_spacing: float = 0.75
    ) -> None:
        self.model = model
        self.kinematics = kinematics
        gm = model.geom_model
        owners = model.owners
        capsules: list[Capsule] = []
        obstacles: dict[str, _Obstacle] = {}
        for gid, obj in enumerate(gm.geometryObjects):
            name = owners[gid]
            g = obj.geometry
            M = obj.placement
            R, p = np.array(M.rotation), np.array(M.translation)
            if name in ROBOT_LINKS:
                if isinstance(g, coal.Cylinder):
                    pts = np.array([[0, 0, -g.halfLength], [0, 0, g.halfLength]])
                    a, b = pts @ R.T + p
                    capsules.append(Capsule(name, int(obj.parentJoint), a, b, float(g.radius)))
                elif isinstance(g, coal.BVHModelBase):
                    verts = np.asarray(g.vertices()) @ R.T + p
                    a, b, r = fit_capsule(verts)
                    capsules.append(Capsule(name, int(obj.parentJoint), a, b, r))
                else:  # pragma: no cover - the UR5 has meshes and the gripper a cylinder
                    raise NotImplementedError(f"robot geometry {type(g).__name__}")
            elif name.startswith("human_"):
                if not isinstance(g, coal.Capsule):  # pragma: no cover
                    raise NotImplementedError(f"arm geometry {type(g).__name__}")
                a, b = np.array([[0, 0, -g.halfLength], [0, 0, g.halfLength]]) @ R.T + p
                capsules.append(Capsule(name, int(obj.parentJoint), a, b, float(g.radius)))
            else:
                if obj.parentJoint != 0:  # pragma: no cover - obstacles are fixed to the world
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
        self._build_spheres(sphere_spacing)
        self._build_pairs(obstacles)

    # -- construction ----------------------------------------------------------------------------
    def _build_spheres(self, spacing: float) -> None:
        centres, radii, owner_of, joint_of = [], [], [], []
        owner_names: list[str] = []
        for cap in sorted(self.capsules, key=lambda c: c.owner):
            if cap.owner not in owner_names:
                owner_names.append(cap.owner)
            length = float(np.linalg.norm(cap.b - cap.a))
            n = max(1, math.ceil(length / (spacing * cap.radius_m))) + 1
            d = length / (n - 1)
            r = math.sqrt(cap.radius_m**2 + (0.5 * d) ** 2)
            for t in np.linspace(0.0, 1.0, n):
                centres.append(cap.a + t * (cap.b - cap.a))
                radii.append(r)
                owner_of.append(owner_names.index(cap.owner))
                joint_of.append(cap.joint)
        self.owner_names = tuple(owner_names)
        self.sphere_centres_local = np.array(centres)
        self.sphere_radii = np.array(radii)
        self.sphere_owner = np.array(owner_of)
        self.sphere_joint = np.array(joint_of)
        self._owner_start = np.array(
            [int(np.flatnonzero(self.sphere_owner == k)[0]) for k in range(len(owner_names))]
        )
        self._joints = tuple(sorted(set(joint_of)))
        self._by_joint = {j: np.flatnonzero(self.sphere_joint == j) for j in self._joints}

    def _build_pairs(self, obstacles: dict[str, _Obstacle]) -> None:
        owner_index = {n: k for k, n in enumerate(self.owner_names)}
        self.obstacles = tuple(obstacles.values())
        obstacle_index = {o.name: k for k, o in enumerate(self.obstacles)}
        human_caps = [c for c in self.capsules if c.owner.startswith("human_")]
        human_index = {c.owner: k for k, c in enumerate(human_caps)}
        self._human_caps = tuple(human_caps)
        body_obstacle, body_human, self_pairs = [], [], []
        self.pair_names: list[str] = []
        kinds = []
        for cp in self.model.pairs:
            a, b = cp.first, cp.second
            if a in obstacle_index or b in obstacle_index:
                o, body = (a, b) if a in obstacle_index else (b, a)
                body_obstacle.append((owner_index[body], obstacle_index[o]))
                kinds.append((0, len(body_obstacle) - 1))
            elif a.startswith("human_") or b.startswith("human_"):
                h, r = (a, b) if a.startswith("human_") else (b, a)
                body_human.append((owner_index[r], human_index[h]))
                kinds.append((1, len(body_human) - 1))
            else:
                self_pairs.append((owner_index[a], owner_index[b]))
                kinds.append((2, len(self_pairs) - 1))
            self.pair_names.append(str(cp))
        self._body_obstacle = np.array(body_obstacle, dtype=int).reshape(-1, 2)
        self._body_human = np.array(body_human, dtype=int).reshape(-1, 2)
        # sphere index pairs of every robot self-pair, grouped by pair for reduceat
        ii, jj, starts = [], [], []
        for oa, ob in self_pairs:
            sa = np.flatnonzero(self.sphere_owner == oa)
            sb = np.flatnonzero(self.sphere_owner == ob)
            starts.append(len(ii))
            ii.extend(np.repeat(sa, len(sb)))
            jj.extend(np.tile(sb, len(sa)))
        self._self_i, self._self_j = np.array(ii, dtype=int), np.array(jj, dtype=int)
        self._self_starts = np.array(starts, dtype=int)
        # column of each model pair in the concatenation [body-obstacle, body-human, self]
        offset = (0, len(body_obstacle), len(body_obstacle) + len(body_human))
        self._order = np.array([offset[k] + i for k, i in kinds], dtype=int)
        self._robot_spheres = np.flatnonzero(
            np.isin(self.sphere_owner, [owner_index[n] for n in ROBOT_LINKS if n in owner_index])
        )

    # -- evaluation ------------------------------------------------------------------------------
    def sphere_centres(self, x: np.ndarray) -> np.ndarray:
        """World centres (N, S, 3) [m] of the proxy spheres (grouped by owner)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        poses = self.kinematics._walk(x, self._joints)
        out = np.empty((x.shape[0], len(self.sphere_radii), 3))
        for j, idx in self._by_joint.items():
            if j == 0:  # pragma: no cover - no body is fixed to the world
                out[:, idx] = self.sphere_centres_local[idx]
                continue
            Rj, pj = poses[j]
            out[:, idx] = pj[:, None, :] + np.einsum(
                "nij,sj->nsi", Rj, self.sphere_centres_local[idx]
            )
        return out

    def pair_distances(self, x: np.ndarray) -> np.ndarray:
        """Proxy distance (N, P) [m] of every model collision pair, in `CoupledModel.pairs` order."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        c = self.sphere_centres(x)
        r = self.sphere_radii
        cols = []
        if len(self._body_obstacle):
            d = np.stack([_sdf(o, c) for o in self.obstacles], axis=-1) - r[None, :, None]
            per_owner = np.minimum.reduceat(d, self._owner_start, axis=1)  # (N, owners, O)
            cols.append(per_owner[:, self._body_obstacle[:, 0], self._body_obstacle[:, 1]])
        if len(self._body_human):
            R, p = self.kinematics.joint_transforms(x, tuple(c.joint for c in self._human_caps))
            dh = []
            for cap in self._human_caps:
                Rj, pj = R[:, cap.joint], p[:, cap.joint]
                a, b = pj + Rj @ cap.a, pj + Rj @ cap.b
                dh.append(_segment_distance_batched(c, a, b) - r[None] - cap.radius_m)
            per_owner = np.minimum.reduceat(np.stack(dh, axis=-1), self._owner_start, axis=1)
            cols.append(per_owner[:, self._body_human[:, 0], self._body_human[:, 1]])
        if len(self._self_i):
            d = (
                np.linalg.norm(c[:, self._self_i] - c[:, self._self_j], axis=-1)
                - r[self._self_i]
                - r[self._self_j]
            )
            cols.append(np.minimum.reduceat(d, self._self_starts, axis=1))
        return np.concatenate(cols, axis=1)[:, self._order]

    def clearance(self, x: np.ndarray) -> np.ndarray:
        """Smallest proxy distance (N,) [m] over the model's collision pairs."""
        return self.pair_distances(x).min(axis=1)
