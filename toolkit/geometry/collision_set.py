"""`CollisionSet`: the coupled model's collision bodies and checked pairs, extracted once.

Each coal geometry of `CoupledModel` becomes a `Body` in its parent joint's frame: its exact shape
(a UR5 mesh, the gripper's cylinder, the arm's capsules, the scene's primitives), the capsules
that bound it (fitted to a mesh, see `fit_mesh_capsules`; the axis capsule of a cylinder; exact
for round shapes), and points on its surface. The backends measure distances from these alone:
the NumPy one over the bounding capsules (conservative), the PyTorch one over the surface points
(close to coal's). Each checked pair records which of the two ways its backends measure it.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import coal
import numpy as np

MAX_PIECES = 3  # bounding capsules per robot mesh at most
MESH_POINTS = 128  # surface points kept per robot mesh (and box)
SPACING_M = 0.01  # spacing of surface points [m]
ROUND: tuple[str, ...] = ("sphere", "capsule")
Capsule = tuple[np.ndarray, np.ndarray, float]  # segment ends (3,), (3,) [m] and radius [m]


def _point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = float(ab @ ab)
    t = np.zeros(len(points)) if den == 0.0 else np.clip((points - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=-1)


def capsule_volume_m3(capsule: Capsule) -> float:
    """Volume of a capsule [m^3]."""
    a, b, r = capsule
    return float(math.pi * r * r * np.linalg.norm(b - a) + 4.0 / 3.0 * math.pi * r**3)


def fit_capsule(points: np.ndarray, axis: np.ndarray | None = None) -> Capsule:
    """The capsule along ``axis`` (default: the principal axis) covering all ``points``.

    The radius is the largest distance of a point from the axis line; the segment's ends are then
    pulled in as far as every point stays covered.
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
    return a, b, r * (1.0 + 1e-9) + 1e-12


def fit_mesh_capsules(
    vertices: np.ndarray, triangles: np.ndarray, max_pieces: int = MAX_PIECES
) -> list[Capsule]:
    """Capsules covering every triangle of a mesh.

    The mesh is cut into up to ``max_pieces`` pieces along its principal axis (every triangle
    goes to the piece holding its centroid; a further piece is used when it saves at least 10 %
    of the total volume), and each piece is bounded by the smallest capsule, along one of its
    three principal axes, covering all its triangles' vertices.
    """
    centre = vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(vertices - centre, full_matrices=False)
    t_tri = ((vertices[triangles].mean(axis=1)) - centre) @ vt[0]
    best, best_volume = [], math.inf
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
            caps.append(min((fit_capsule(pts, u) for u in axes), key=capsule_volume_m3))
        volume = sum(capsule_volume_m3(c) for c in caps)
        if volume < 0.9 * best_volume:  # another piece must save at least 10 %
            best, best_volume = caps, volume
    return best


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


def cylinder_points(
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


def box_points(half: np.ndarray, spacing_m: float) -> np.ndarray:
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


@cache
def _box_samples(half: tuple[float, float, float], spacing_m: float, k: int) -> np.ndarray:
    """``k`` farthest points of `box_points` (read-only; a scene's boxes are sampled once per
    process, however many systems are built of it)."""
    points = farthest_points(box_points(np.array(half), spacing_m), k)
    points.flags.writeable = False
    return points


@dataclass(frozen=True)
class Body:
    """One collision body, in its parent joint's frame.

    Attributes:
        name: Its owner: a link of the robot or the arm, or an obstacle's name.
        joint: Pinocchio id of its parent joint (0: fixed to the world).
        shape: ``mesh``, ``box``, ``sphere``, ``cylinder`` or ``capsule``.
        placement: The shape's frame in the joint's frame (4, 4) [m].
        size: box: half sides; sphere: ``(r, 0, 0)``; cylinder and capsule (along z):
            ``(r, half length, 0)`` [m]; zeros for a mesh.
        capsules: Capsules that contain it (exact for round shapes; none for a box).
        points: Points on its surface (K, 3) [m] (a round body: points on its axis).
        radius_m: What a point's distance loses: a round body's radius, else 0 [m].
        obstacle: True for the scene's obstacles, False for the robot's and the arm's links.
    """

    name: str
    joint: int
    shape: str
    placement: np.ndarray
    size: np.ndarray
    capsules: tuple[Capsule, ...]
    points: np.ndarray
    radius_m: float
    obstacle: bool


@dataclass(frozen=True)
class PairSpec:
    """A checked pair of bodies (indices into `CollisionSet.bodies`).

    ``kind``: ``segments`` (two meshes, or two round bodies: the distance of their capsules) or
    ``points`` (the points of ``first`` against the exact shape of ``second``).
    """

    first: int
    second: int
    kind: str


_MESH_FITS: dict[bytes, tuple[list, np.ndarray]] = {}


def _mesh_fit(
    verts: np.ndarray, tris: np.ndarray, mesh_points: int, spacing_m: float
) -> tuple[list, np.ndarray]:
    """Bounding capsules and surface points of a mesh (in its joint's frame), computed once per
    process for the same vertices, triangles and settings (every scene has the same robot)."""
    settings = np.array([mesh_points, spacing_m], dtype=float)
    digest = hashlib.sha256(verts.tobytes() + tris.astype(np.int64).tobytes() + settings.tobytes())
    key = digest.digest()
    found = _MESH_FITS.get(key)
    if found is None:
        points = farthest_points(surface_points(verts, tris, spacing_m), mesh_points)
        points.flags.writeable = False
        found = _MESH_FITS[key] = (fit_mesh_capsules(verts, tris), points)
    return found


def _body(obj: object, name: str, obstacle: bool, mesh_points: int, spacing_m: float) -> Body:
    """The `Body` of one coal geometry object (the one place its coal type is looked at)."""
    g, M = obj.geometry, np.array(obj.placement.homogeneous)
    R, p = M[:3, :3], M[:3, 3]
    radius, size, caps = 0.0, np.zeros(3), []
    if isinstance(g, coal.BVHModelBase):
        shape = "mesh"
        verts = np.asarray(g.vertices()) @ R.T + p
        tris = np.array([[g.tri_indices(i)[k] for k in range(3)] for i in range(g.num_tris)])
        caps, points = _mesh_fit(verts, tris, mesh_points, spacing_m)
        return Body(name, int(obj.parentJoint), shape, M, size, tuple(caps), points, 0.0, obstacle)
    if isinstance(g, coal.Box):
        shape, size = "box", np.array(g.halfSide, dtype=float)
        local = _box_samples(tuple(map(float, size)), spacing_m, mesh_points)
    elif isinstance(g, coal.Sphere):
        shape, size, local = "sphere", np.array([g.radius, 0.0, 0.0]), np.zeros((1, 3))
    elif isinstance(g, coal.Cylinder):
        shape, size = "cylinder", np.array([g.radius, g.halfLength, 0.0])
        local = cylinder_points(g.radius, g.halfLength)
    elif isinstance(g, coal.Capsule):
        shape, size = "capsule", np.array([g.radius, g.halfLength, 0.0])
        n = max(2, math.ceil(2 * g.halfLength / spacing_m) + 1)
        local = np.outer(np.linspace(-g.halfLength, g.halfLength, n), [0.0, 0.0, 1.0])
    else:
        raise NotImplementedError(f"geometry {type(g).__name__} of {name}")
    if shape != "box":
        h = float(size[1]) if shape != "sphere" else 0.0
        caps = [(p - h * R[:, 2], p + h * R[:, 2], float(size[0]))]
        radius = float(size[0]) if shape in ROUND else 0.0
    points = local @ R.T + p
    return Body(name, int(obj.parentJoint), shape, M, size, tuple(caps), points, radius, obstacle)


def _pair_kind(bodies: tuple[Body, ...], i: int, j: int) -> PairSpec:
    a, b = bodies[i], bodies[j]
    if (a.shape == "mesh" and b.shape == "mesh") or (a.shape in ROUND and b.shape in ROUND):
        return PairSpec(i, j, "segments")
    # points of one body against the other's exact shape: a mesh's points, else a round body's
    # (with its radius), else (two solids) the moving one's
    a_points = a.shape == "mesh" or (b.shape != "mesh" and a.shape in ROUND)
    b_points = b.shape == "mesh" or b.shape in ROUND or a.joint == 0
    if not a_points and b_points:
        i, j = j, i
    return PairSpec(i, j, "points")


@dataclass(frozen=True)
class CollisionSet:
    """The bodies and checked pairs of a `CoupledModel` (see the module docstring).

    Attributes:
        bodies: One per collision geometry, in ``geom_model`` order.
        pairs: The checked pairs, in `CoupledModel.pairs` order.
    """

    bodies: tuple[Body, ...]
    pairs: tuple[PairSpec, ...]

    @classmethod
    def from_geometry(
        cls,
        geom_model: Any,
        owners: Mapping[int, str],
        moving_links: Iterable[str],
        pairs: Iterable[Any],
        mesh_points: int = MESH_POINTS,
        spacing_m: float = SPACING_M,
    ) -> CollisionSet:
        """The collision set of the Pinocchio geometry model ``geom_model``: ``owners`` names
        each geometry's body, ``moving_links`` the bodies that move with the state (the others
        are obstacles), ``pairs`` the checked pairs (``.first``, ``.second``: owner names)
        (`toolkit.CoupledModel.collision_set` caches the default)."""
        if mesh_points < 1 or not spacing_m > 0:
            raise ValueError("mesh_points must be >= 1 and spacing_m positive")
        moving = set(moving_links)
        bodies = []
        for gid, obj in enumerate(geom_model.geometryObjects):
            name = owners[gid]
            if name in (b.name for b in bodies):
                raise NotImplementedError(f"{name} has several geometries")
            if name not in moving and obj.parentJoint != 0:
                raise NotImplementedError(f"obstacle {name} moves")
            bodies.append(_body(obj, name, name not in moving, mesh_points, spacing_m))
        bodies = tuple(bodies)
        index = {b.name: k for k, b in enumerate(bodies)}
        pairs = tuple(_pair_kind(bodies, index[p.first], index[p.second]) for p in pairs)
        return cls(bodies, pairs)

    def names(self, pair: PairSpec) -> tuple[str, str]:
        """Owner names of a pair's bodies."""
        return self.bodies[pair.first].name, self.bodies[pair.second].name
