"""`PairTable`: exact mesh distances of a two-joint robot self-pair, tabulated over its two angles.

Some robot self-pairs sit a few millimetres apart on every state while their bounding capsules
overlap (base - upper arm, forearm - wrist 2, wrist 1 - wrist 3 on the UR5), so the capsule bound
never clears them. When the two bodies are two joints apart on one chain (body A on joint ``i``,
B on joint ``j``, ``j``'s parent ``k``, ``k``'s parent ``i``), their relative pose depends on the
two angles ``q_k``, ``q_j`` alone, with period 2 pi in each. The table holds coal's exact distance
of the two meshes on a regular periodic grid of those angles, built once.

Why its bound is conservative. The distance of two point sets does not change under a common
rigid motion. Turning joint ``k`` by ``delta`` (``q_j`` held) moves, in A's frame, every point of
B on a circle about ``k``'s axis; equivalently it moves every point of A about that axis as seen
from B. A point at distance ``r`` from the axis moves by the chord ``2 r sin(|delta|/2) <= r
|delta|``, so the set distance changes by at most ``L_k |delta|`` where ``L_k`` is the largest such
``r`` over either body's vertices (the farthest point of a triangle from a line is a vertex).
A's vertices keep their distance from ``k``'s axis whatever the angles; B's do not (they turn
with ``q_j``), and for them ``|b - c| + dist(c, axis_k)`` bounds it for any point ``c`` on ``j``'s
axis (which ``q_j`` leaves fixed). Joint ``j`` likewise, with the roles swapped. ``L_k`` is the
smaller of the two bounds, from the mesh vertices. Going from the nearest grid node to the state
(first ``q_k``, then ``q_j``, each bound holding for any value of the other angle):

    coal distance(q) >= table[node] - L_k |q_k - node_k| - L_j |q_j - node_j|

up to coal's accuracy (about 1e-6 m, which the batched test's band covers). The grid has about
``nodes`` nodes, spaced in each angle inversely to its lever, so the subtracted slack is at most
``pi (L_k / N_k + L_j / N_j)``: 14 mm, 11 mm and 6 mm for the UR5's three pairs at 3,000 nodes.

A table costs one coal distance per node (0.25-0.4 ms), about a second for 3,000 nodes. It is kept
in the process (with its levers) per content (so the scenes, which share the robot, build it once)
and on disk (`cache_dir`), named by a SHA-256 of everything it is computed from (the meshes'
vertices and triangles, the placements, the axes, the node count) and a format version, so a stored
table is only ever read back for the very same inputs; a file that does not load as a finite array
of the grid's shape, or whose values differ from coal's at a few spread nodes (recomputed on every
load), is rebuilt.
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import coal
import numpy as np

from toolkit.errors import ArgumentError

if TYPE_CHECKING:
    from collections.abc import Callable

    from toolkit.geometry.described import Described

TWO_PI = 2.0 * math.pi
NODES = 3000  # grid nodes of a table, about
FORMAT = b"pair-table-2"  # part of the cache key: change it when the tabulation changes
CACHE_ENV = "M4C_CACHE_DIR"  # directory of the stored tables (default ~/.cache/manip4care_plus)


def cache_dir() -> Path:
    """Where tables are stored: ``$M4C_CACHE_DIR``, else ``~/.cache/manip4care_plus``."""
    found = os.environ.get(CACHE_ENV)
    return Path(found) if found else Path.home() / ".cache" / "manip4care_plus"


def _line_distance(points: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Distance [m] of ``points`` (M, 3) from the line through ``origin`` along unit ``axis``."""
    rel = points - origin
    return np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)


def _via_fixed_axis(
    points: np.ndarray, pivot: tuple[np.ndarray, np.ndarray], line: tuple[np.ndarray, np.ndarray]
) -> float:
    """Bound [m] on the distance from ``line`` of ``points`` turned by any angle about ``pivot``
    (both lines as origin, unit axis, in one frame): ``min_c max|p - c| + dist(c, line)`` over
    points ``c`` of ``pivot`` (which the turn leaves fixed)."""
    o, u = pivot
    t = np.linspace(-2.0, 2.0, 801)
    c = o + t[:, None] * u  # (T, 3)
    reach = np.linalg.norm(points[None] - c[:, None], axis=-1).max(axis=1)
    return float(np.min(reach + _line_distance(c, *line)))


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, p
    return M


def _turn(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` about unit ``axis`` (Rodrigues)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


@dataclass(frozen=True)
class PairTable:
    """Tabulated exact distance of one two-joint mesh pair (see the module docstring).

    Attributes:
        pair: Index into `CollisionSet.pairs`.
        columns: State columns of the two angles (``q_k``, ``q_j``).
        distance_m: Coal's distance (N_k, N_j) [m] at angles ``(a * 2 pi / N_k, b * 2 pi / N_j)``.
        lever_m: Lipschitz constants (L_k, L_j) of the distance in the two angles [m/rad].
    """

    pair: int
    columns: tuple[int, int]
    distance_m: np.ndarray
    lever_m: tuple[float, float]

    def lower_bound(self, X: np.ndarray) -> np.ndarray:
        """A lower bound (N,) [m] on coal's distance of the pair at states ``X`` (N, 10)."""
        out = np.zeros(len(X))
        index = []
        for k, column in enumerate(self.columns):
            n = self.distance_m.shape[k]
            h = TWO_PI / n
            node = np.rint(X[:, column] / h)
            out -= self.lever_m[k] * np.abs(X[:, column] - node * h)
            index.append(node.astype(np.int64) % n)
        return out + self.distance_m[index[0], index[1]]


def _chain(model: Described, joint_a: int, joint_b: int) -> tuple[int, int, int] | None:
    """(i, k, j) when one joint is the other's grandparent (``i`` the ancestor), else None."""
    tree = model.tree
    for i, j in ((joint_a, joint_b), (joint_b, joint_a)):
        if j > 0 and tree.parent(j) > 0 and tree.parent(tree.parent(j)) == i:
            return i, tree.parent(j), j
    return None


def two_joint_pair(model: Described, pair: int) -> bool:
    """Whether pair ``pair``'s bodies are two joints apart on one chain (their distance then
    depends on two angles only: `tabulate` can hold it)."""
    cs = model.collision_set
    a, b = (cs.bodies[k] for k in (cs.pairs[pair].first, cs.pairs[pair].second))
    return _chain(model, a.joint, b.joint) is not None


def tabulable(model: Described, pair: int) -> bool:
    """Whether pair ``pair`` is two meshes two joints apart (so a `PairTable` can bound it)."""
    cs = model.collision_set
    a, b = (cs.bodies[k] for k in (cs.pairs[pair].first, cs.pairs[pair].second))
    return a.shape == b.shape == "mesh" and two_joint_pair(model, pair)


def _relative(model: Described, pair: int) -> tuple[Any, ...]:
    """What `_tabulate` needs of a `two_joint_pair`: the coal geometries of body A (on the
    ancestor joint ``i``) and B, and in A's frame ``k``'s joint placement (angles zero), ``j``'s
    in ``k``'s and B's in ``j``'s, and the two joint axes."""
    cs, tree = model.collision_set, model.tree
    ga, gb = cs.pairs[pair].first, cs.pairs[pair].second  # body index == geometry index
    i, k, j = _chain(model, cs.bodies[ga].joint, cs.bodies[gb].joint)
    if cs.bodies[ga].joint != i:
        ga, gb = gb, ga
    objs = model.geom_model.geometryObjects
    Ak = np.round(np.linalg.inv(cs.bodies[ga].placement) @ tree.placements[k - 1], 12)
    Jj, PB = tree.placements[j - 1], cs.bodies[gb].placement
    return objs[ga].geometry, objs[gb].geometry, Ak, Jj, PB, tree.axes[k - 1], tree.axes[j - 1]


def table_columns(model: Described, pair: int) -> tuple[int, int]:
    """State columns of the two angles a `tabulable` pair's distance depends on."""
    cs = model.collision_set
    _, k, j = _chain(
        model, *(cs.bodies[b].joint for b in (cs.pairs[pair].first, cs.pairs[pair].second))
    )
    return model.tree.column(k), model.tree.column(j)


_BUILT: dict[str, tuple[tuple[float, float], np.ndarray]] = {}  # key -> (levers, table)


def _levers(
    va: np.ndarray, vb: np.ndarray, Ak: np.ndarray, Jj: np.ndarray, uk: np.ndarray, uj: np.ndarray
) -> tuple[float, float]:
    """Lipschitz constants (L_k, L_j) [m/rad] from the vertices of A (its mesh frame) and B
    (``j``'s frame) (see the module docstring)."""
    # in frame k: k's axis through the origin, j's through Jj's origin
    line_k, line_j = (np.zeros(3), uk), (Jj[:3, 3], Jj[:3, :3] @ uj)
    a_in_k = (va - Ak[:3, 3]) @ Ak[:3, :3]
    b_in_k = vb @ Jj[:3, :3].T + Jj[:3, 3]
    return (
        min(float(_line_distance(a_in_k, *line_k).max()), _via_fixed_axis(b_in_k, line_j, line_k)),
        min(
            float(_line_distance(vb, np.zeros(3), uj).max()),
            _via_fixed_axis(a_in_k, line_k, line_j),
        ),
    )


def build_pair_table(model: Described, pair: int, nodes: int = NODES) -> PairTable:
    """The table of pair ``pair`` (a `tabulable` one) on about ``nodes`` grid nodes (at least 8
    per angle), from the process's or the disk's cache if there (see the module docstring)."""
    if not tabulable(model, pair):
        raise ArgumentError("pair", f"{model.pairs[pair]} is not two meshes two joints apart")
    if nodes < 64:
        raise ArgumentError("nodes", f"must be at least 64, got {nodes}")
    geo_a, geo_b, Ak, Jj, PB, uk, uj = _relative(model, pair)
    triangles = [
        [g.tri_indices(t)[c] for t in range(g.num_tris) for c in range(3)] for g in (geo_a, geo_b)
    ]
    digest = hashlib.sha256(FORMAT)
    vertices = (np.asarray(geo_a.vertices()), np.asarray(geo_b.vertices()))
    for v in (*vertices, Ak, Jj, PB, uk, uj, nodes, *triangles):
        digest.update(np.ascontiguousarray(v, dtype=float).tobytes())
    key = digest.hexdigest()
    found = _BUILT.get(key)
    if found is None:
        lever = _levers(vertices[0], vertices[1] @ PB[:3, :3].T + PB[:3, 3], Ak, Jj, uk, uj)
        scale = math.sqrt(nodes / max(lever[0] * lever[1], 1e-12))
        shape = tuple(max(8, math.ceil(L * scale)) for L in lever)
        args = (geo_a, geo_b, Ak, Jj, PB, uk, uj)
        grid = tuple(np.arange(n) * (TWO_PI / n) for n in shape)
        table = _cached(key, shape, lambda nodes=None: _tabulate(*args, angles=grid, nodes=nodes))
        found = _BUILT[key] = (lever, table)
    lever, table = found
    return PairTable(pair, table_columns(model, pair), table, lever)


def _cached(key: str, shape: tuple[int, ...], build: Callable[..., np.ndarray]) -> np.ndarray:
    """The stored table named ``key`` if it loads as a finite array of ``shape`` that equals
    coal at `SPOT_CHECKS` spread nodes (``build(nodes)``), else ``build()`` (stored when the
    cache directory is writable)."""
    path = cache_dir() / f"pair-table-{key}.npy"
    try:
        table = np.load(path, allow_pickle=False)
        if table.shape == shape and table.dtype == np.float64 and np.isfinite(table).all():
            flat = np.linspace(0, table.size - 1, SPOT_CHECKS).astype(int)
            nodes = [tuple(int(i) for i in np.unravel_index(f, shape)) for f in flat]
            if np.allclose(build(nodes), table[tuple(np.array(nodes).T)], rtol=0.0, atol=1e-9):
                table.flags.writeable = False
                return table
    except (OSError, ValueError):
        pass
    table = build()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, table, allow_pickle=False)
        os.replace(tmp, path)
    except OSError:
        pass  # not writable: built again next time
    return table


SPOT_CHECKS = 16  # nodes of a stored table recomputed with coal before it is trusted


def _tabulate(
    geo_a: coal.CollisionGeometry,
    geo_b: coal.CollisionGeometry,
    Ak: np.ndarray,
    Jj: np.ndarray,
    PB: np.ndarray,
    uk: np.ndarray,
    uj: np.ndarray,
    angles: tuple[np.ndarray, np.ndarray],
    nodes: list[tuple[int, int]] | None = None,
) -> np.ndarray:
    """Coal's distance of the two bodies at every node ``(angles[0][a], angles[1][b])`` of the
    grid (or at ``nodes`` only, in their order), A at the origin."""
    request, origin = coal.DistanceRequest(), coal.Transform3s()
    shape = (len(angles[0]), len(angles[1]))
    wanted = nodes if nodes is not None else np.ndindex(*shape)
    out = []
    for a, b in wanted:
        Mk = Ak @ _pose(_turn(uk, float(angles[0][a])), np.zeros(3)) @ Jj
        M = Mk @ _pose(_turn(uj, float(angles[1][b])), np.zeros(3)) @ PB
        out.append(
            coal.distance(
                geo_a,
                origin,
                geo_b,
                coal.Transform3s(M[:3, :3], M[:3, 3]),
                request,
                coal.DistanceResult(),
            )
        )
    table = np.array(out) if nodes is not None else np.array(out).reshape(shape)
    table.flags.writeable = False
    return table


def tabulate(model: Described, pair: int, angles_rad: np.ndarray) -> np.ndarray:
    """Coal's distance [m] of a `two_joint_pair` on the grid ``angles_rad`` (G,) x ``angles_rad``
    of its two angles (the order of `table_columns`): table[a, b] at ``q_k = angles_rad[a]``,
    ``q_j = angles_rad[b]`` (any other angle leaves it unchanged)."""
    if not two_joint_pair(model, pair):
        raise ArgumentError("pair", f"{model.pairs[pair]} is not two bodies two joints apart")
    angles = np.asarray(angles_rad, dtype=float)
    setup = _relative(model, pair)
    return _tabulate(*setup[:7], angles=(angles, angles))
