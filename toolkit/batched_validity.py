"""`BatchedValidity`: the one-state validity test (`ValidityChecker.is_valid`) for many states at
once, with the same answer.

A batch (N, 10) runs the one-state test's stages in its order, each on the states still standing:

1. joint limits and range of motion: the same comparisons (and, where the tolerances ask for
   it, the room flexion and rotation keep near the shoulder's gimbal: `toolkit.gimbal`);
2. the contact residual: `NumpyKinematics.contact_error` (equal to Pinocchio's to ~1e-15); the
   states within `RESIDUAL_BAND` of a tolerance are recomputed with the one-state formula;
3. collisions. First, pair by pair, *witnesses* (large batches only): a moving body collides
   with a fixed obstacle where one of its points (on a mesh's triangles, a round body's axis
   less its radius, the gripper cylinder's surface) is inside the obstacle or nearer than the
   margin less `BAND_M`, by the obstacle's exact signed distance; coal then reports that
   collision too (the point lies on the body, so the bodies are nearer than the margin). Then, on
   the states no witness decided, per checked pair:

   - *clear* where a lower bound on coal's distance exceeds the scene's
     ``collision_margin_m`` by more than `BAND_M`: the conservative distance of `NumpyDistances`
     (bounding capsules that contain every mesh triangle, the exact round shapes, sphere covers
     against boxes and cylinders), or, for the robot self-pairs two joints apart that the
     capsules leave open (base - upper arm, forearm - wrist 2, wrist 1 - wrist 3), the larger
     `PairTable` bound: coal's exact mesh distance at the nearest node of a grid of the two
     angles less a Lipschitz bound from the mesh vertices' lever arms (see
     `toolkit.geometry.pair_table`);
   - *colliding* where two round bodies' exact distance is below the margin by more than `BAND_M`;
   - otherwise coal decides, with the one-state test's own call (`pin.computeCollision` on the
     model's ``geom_data``, whose requests carry the margin), nearest pair first, until one
     collides.

So a state is declared collision-free only by lower bounds that clear every pair or by coal, and
colliding only by coal, a witness point or an exact distance; `BAND_M` exceeds coal's tolerance
(1e-6 m) a hundredfold, and the float differences of the batched kinematics (~1e-15 m) far more.
`min_distance` (`closest_pairs`: with the pair) gives `CoupledModel.min_distance`, and
`near_pairs` the distances of one state's pairs nearer than a distance, with coal distances only
for the pairs the bounds cannot rule out.
"""

from __future__ import annotations

import copy
import math
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from toolkit.errors import ArgumentError, StateError
from toolkit.geometry.collision_set import ROUND
from toolkit.geometry.numpy_distances import NumpyDistances, Poses
from toolkit.geometry.numpy_kinematics import NumpyKinematics
from toolkit.geometry.pair_table import PairTable, build_pair_table, table_columns, tabulable
from toolkit.gimbal import lacking_gimbal_room
from toolkit.limits import first_joint_outside
from toolkit.validity import REASONS, ROBOT_JOINTS

if TYPE_CHECKING:
    from toolkit.geometry.tree import KinematicTree
    from toolkit.system import CoupledSystem

BAND_M = 1e-4  # distances within this of the collision margin are left to coal [m]
RESIDUAL_BAND = 1e-9  # residuals within this of a tolerance are recomputed one by one [m, rad]
DISTANCE_TOL_M = 1e-4  # slack of the branch and bounds (`closest_pairs`, `near_pairs`) on coal [m]
CHUNK = 4096  # states per evaluation chunk (bounds the memory of the pair arrays)
TABLE_OPEN_SHARE = 0.25  # tabulate a pair the capsules leave to coal on this share of angles
PROBE_NODES = 24  # angles per joint on which that share is measured
WITNESS_MIN_STATES = 256  # smaller batches skip the witnesses (their per-pair overhead dominates)


@dataclass(frozen=True)
class BatchedValidityResult:
    """Validity of a batch of N states, as `ValidityChecker.is_valid` would give one by one.

    Attributes:
        valid: (N,) True where every test passed.
        reason: (N,) the first failing test, one of `REASONS` (``ok`` where valid).
        contact_pos_m: (N,) contact position error [m] (NaN where a limit test failed first).
        contact_rot_rad: (N,) contact orientation error [rad] (NaN likewise).
        coal_pairs: How many (state, pair) collision checks were left to coal.
        coal_by_pair: (P,) how many of them each pair took, in `CollisionSet.pairs` order.
    """

    valid: np.ndarray
    reason: np.ndarray
    contact_pos_m: np.ndarray
    contact_rot_rad: np.ndarray
    coal_pairs: int
    coal_by_pair: np.ndarray

    def __len__(self) -> int:
        return len(self.valid)

    def counts(self) -> dict[str, int]:
        """Number of states per reason (every reason of `REASONS`, zeros included)."""
        return {r: int(np.count_nonzero(self.reason == r)) for r in REASONS}


class _OneWalk(NumpyKinematics):
    """`NumpyKinematics` whose walk of one array can be handed in (`reusing`), so that the
    contact residual and the collisions walk the tree once (a walk of every joint holds any
    subset's poses, computed the same way)."""

    def __init__(self, tree: KinematicTree) -> None:
        super().__init__(tree)
        self._reuse: tuple[np.ndarray, Poses] | None = None

    @contextmanager
    def reusing(self, x: np.ndarray, poses: Poses) -> Iterator[None]:
        """While open, `walk` of this very array ``x`` returns ``poses`` (its walk)."""
        self._reuse = (x, poses)
        try:
            yield
        finally:
            self._reuse = None

    def walk(self, x: np.ndarray, joints: tuple[int, ...] | None = None) -> Poses:
        if self._reuse is not None and x is self._reuse[0]:
            return self._reuse[1]
        return super().walk(x, joints)


class BatchedValidity:
    """The validity test of a `CoupledSystem` for batches of states (see the module docstring).

    Args:
        system: The scene's system; its model's ``data`` and ``geom_data`` are used for the coal
            checks (as the one-state test uses them).

    Building one builds or loads the `PairTable` of each pair it tabulates: about 2.3 s of coal
    the first time on a machine (then read from the disk cache, about 0.2 s in all).
    """

    def __init__(self, system: CoupledSystem) -> None:
        # not the system itself: the registry of built tests holds them while their system lives
        self.constraint = system.constraint
        model = system.model
        self.model = model
        self.tolerances = system.scene.tolerances
        self.margin_m = self.tolerances.collision_margin_m
        self.kinematics = _OneWalk(model.tree)
        kinds = {o.name: o.kind for o in model.scene.obstacles}
        self.distances = NumpyDistances(model.collision_set, self.kinematics, kinds)
        cs = model.collision_set
        bodies = cs.bodies
        self.pair_count = len(cs.pairs)
        self._round = np.array(
            [bodies[p.first].shape in ROUND and bodies[p.second].shape in ROUND for p in cs.pairs]
        )
        self._mesh_mesh = np.array(
            [bodies[p.first].shape == "mesh" and bodies[p.second].shape == "mesh" for p in cs.pairs]
        )
        self.tables = self._tables()
        fixed = [
            bodies[cs.pairs[k].first].obstacle or bodies[cs.pairs[k].second].obstacle
            for k in self.distances.witness_pairs
        ]
        # witnesses against obstacles first, on every state; against moving primitives
        # (arm capsules, the gripper) only where the bounds leave the pair open
        self._witness_pairs = tuple(
            k for k, f in zip(self.distances.witness_pairs, fixed, strict=True) if f
        )
        self._moving_witness = tuple(
            k for k, f in zip(self.distances.witness_pairs, fixed, strict=True) if not f
        )
        # how often each witness pair proved a collision: their order (only), from a first probe
        self._witness_hits = np.zeros(len(self._witness_pairs), dtype=np.int64)
        rng = np.random.default_rng(0)
        self._collides(rng.uniform(model.x_lower, model.x_upper, (WITNESS_MIN_STATES, 10)))

    def rebound(self, system: CoupledSystem) -> BatchedValidity:
        """This test for ``system``, whose collision set (the same object) and margin are this
        one's and whose kinematic tree differs in frames only (a cuff held elsewhere on the
        forearm): the distance bounds, the tables and the witnesses are shared, the walk and
        the residual are ``system``'s. Building anew costs tens of milliseconds.

        Raises:
            ArgumentError: ``system`` has another collision set or margin.
        """
        if (
            system.model.collision_set is not self.model.collision_set
            or system.scene.tolerances.collision_margin_m != self.margin_m
        ):
            raise ArgumentError("system", "another collision set or margin: build its own test")
        new = copy.copy(self)
        new.constraint, new.model = system.constraint, system.model
        new.tolerances = system.scene.tolerances
        new.kinematics = _OneWalk(system.model.tree)
        new.distances = copy.copy(self.distances)
        new.distances.kinematics = new.kinematics
        new._witness_hits = self._witness_hits.copy()
        return new

    def _tables(self) -> tuple[PairTable, ...]:
        """Tables of the two-joint mesh pairs that the capsules leave to coal on at least
        `TABLE_OPEN_SHARE` of a grid of their two angles (the others at zero)."""
        out = []
        for k in range(self.pair_count):
            if not tabulable(self.model, k):
                continue
            columns = table_columns(self.model, k)
            grid = np.linspace(-np.pi, np.pi, PROBE_NODES, endpoint=False)
            X = np.zeros((PROBE_NODES**2, 10))
            X[:, columns[0]], X[:, columns[1]] = (g.ravel() for g in np.meshgrid(grid, grid))
            bound = self.distances.pair_distances(X, cutoff_m=self.margin_m + BAND_M)[:, k]
            if np.mean(bound <= self.margin_m + BAND_M) >= TABLE_OPEN_SHARE:
                out.append(build_pair_table(self.model, k))
        return tuple(out)

    def _lower_bounds(self, X: np.ndarray, cutoff_m: float, poses: Poses) -> np.ndarray:
        """Lower bounds (n, P) [m] on coal's distances: the capsules', and the tables' where
        larger."""
        lower = self.distances.pair_distances(X, cutoff_m=cutoff_m, poses=poses)
        for t in self.tables:
            lower[:, t.pair] = np.maximum(lower[:, t.pair], t.lower_bound(X))
        return lower

    # -- input ---------------------------------------------------------------------------------
    def _states(self, X: object) -> np.ndarray:
        try:
            arr = np.asarray(X, dtype=float)
        except (TypeError, ValueError) as exc:
            raise StateError(f"not a numeric array: {exc}", "X") from exc
        if arr.ndim == 1 and arr.shape == (10,):
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != 10:
            raise StateError(f"expected shape (N, 10), got {arr.shape}", "X")
        if not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
            raise StateError(f"row {bad} holds NaN or infinite values", "X")
        return arr

    # -- the test --------------------------------------------------------------------------------
    def check(self, X: object) -> BatchedValidityResult:
        """Validity of states ``X`` (N, 10) [rad] (`StateError` for a wrong shape or NaN)."""
        X = self._states(X)
        n = len(X)
        valid = np.zeros(n, dtype=bool)
        reason = np.full(n, "ok", dtype=object)
        pos = np.full(n, np.nan)
        rot = np.full(n, np.nan)
        coal = np.zeros(self.pair_count, dtype=np.int64)
        for start in range(0, n, CHUNK):
            sl = slice(start, start + CHUNK)
            v, r, p, o, c = self._check_chunk(X[sl])
            valid[sl], reason[sl], pos[sl], rot[sl] = v, r, p, o
            coal += c
        return BatchedValidityResult(valid, reason.astype(str), pos, rot, int(coal.sum()), coal)

    def _check_chunk(
        self, X: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        m, tol = self.model, self.tolerances
        n = len(X)
        reason = np.full(n, "ok", dtype=object)
        pos = np.full(n, np.nan)
        rot = np.full(n, np.nan)
        # 1. limits: the first joint outside decides between the robot's and the arm's
        first = first_joint_outside(X, m.x_lower, m.x_upper)
        bad = first >= 0
        reason[bad] = np.where(first[bad] < ROBOT_JOINTS, "robot_limits", "human_rom")
        short = ~bad & lacking_gimbal_room(X, m.x_lower, m.x_upper, tol.gimbal_margin_rad)
        reason[short] = "human_rom"
        bad |= short
        live = np.flatnonzero(~bad)
        poses = None
        # 2. contact residual (on one walk of every joint, which the collisions reuse)
        if len(live):
            Xl = X[live]
            poses = self.kinematics.walk(Xl)
            with self.kinematics.reusing(Xl, poses):
                p, o = self.kinematics.contact_error(Xl)
            near = (np.abs(p - tol.contact_pos_m) <= RESIDUAL_BAND) | (
                np.abs(o - tol.contact_rot_rad) <= RESIDUAL_BAND
            )
            for i in np.flatnonzero(near):
                err = self.constraint.error(X[live[i]])
                p[i], o[i] = err.pos_m, err.rot_rad
            pos[live], rot[live] = p, o
            off = (p > tol.contact_pos_m) | (o > tol.contact_rot_rad)
            reason[live[off]] = "contact_residual"
            live = live[~off]
            if off.any():
                poses = {j: (R[~off], t[~off]) for j, (R, t) in poses.items()}
        # 3. collisions
        coal = np.zeros(self.pair_count, dtype=np.int64)
        if len(live):
            hit, coal = self._collides(X[live], poses)
            reason[live[hit]] = "collision"
        return reason == "ok", reason, pos, rot, coal

    def collides(self, X: object) -> np.ndarray:
        """Whether each state (N, 10) collides, as `CoupledModel.first_collision` is not None
        (the collision stage alone: no limit or residual test)."""
        X = self._states(X)
        return np.concatenate(
            [self._collides(X[i : i + CHUNK])[0] for i in range(0, len(X), CHUNK)]
        )

    def _collides(self, X: np.ndarray, poses: Poses | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Whether each state (n, 10) collides (coal's answer), and how many coal checks each
        pair took (P,).

        First the witnesses, pair by pair (the pairs that most often proved a collision so far
        first), each on the states not yet proved colliding; then, on the others, the lower
        bounds, the round pairs' exact distances and coal.
        """
        margin = self.margin_m
        n = len(X)
        poses = self.distances.poses(X) if poses is None else poses
        hit = np.zeros(n, dtype=bool)
        rows = np.arange(n)
        order = np.argsort(-self._witness_hits, kind="stable") if n >= WITNESS_MIN_STATES else []
        for k in order:
            upper = self.distances.witness_distance(
                poses, self._witness_pairs[k], rows, cutoff_m=margin - BAND_M
            )
            proved = upper < margin - BAND_M
            if proved.any():
                self._witness_hits[k] += np.count_nonzero(proved)
                hit[rows[proved]] = True
                rows = rows[~proved]
                if not len(rows):
                    break
        coal = np.zeros(self.pair_count, dtype=np.int64)
        if len(rows):
            sub = {j: (R[rows], p[rows]) for j, (R, p) in poses.items()}
            lower = self._lower_bounds(X[rows], margin + BAND_M, sub)  # (m, P)
            open_ = lower <= margin + BAND_M
            certain = (open_ & self._round[None, :] & (lower < margin - BAND_M)).any(axis=1)
            for k in self._moving_witness:
                some = np.flatnonzero(open_[:, k] & ~certain)
                if len(some):
                    upper = self.distances.witness_distance(sub, k, some, cutoff_m=margin - BAND_M)
                    certain[some[upper < margin - BAND_M]] = True
            hit[rows[certain]] = True
            m = self.model
            for i in np.flatnonzero(open_.any(axis=1) & ~certain):
                x = X[rows[i]]
                pin.updateGeometryPlacements(
                    m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(x)
                )
                ks = np.flatnonzero(open_[i])
                for k in ks[np.argsort(lower[i, ks], kind="stable")]:
                    coal[k] += 1
                    if pin.computeCollision(m.geom_model, m.geom_data, int(k)):
                        hit[rows[i]] = True
                        break
        return hit, coal

    # -- labels ------------------------------------------------------------------------------------
    def min_distance(self, X: object) -> np.ndarray:
        """`CoupledModel.min_distance` of each state (N,) [m], by branch and bound (the distances
        of `closest_pairs`)."""
        return self.closest_pairs(X)[0]

    def closest_pairs(self, X: object) -> tuple[np.ndarray, np.ndarray]:
        """`CoupledModel.min_distance` of each state: the distance (N,) [m] and the index into
        ``model.pairs`` of a pair at that distance (N,), by branch and bound.

        Per state, pairs are visited in order of their conservative lower bound, and coal's
        distance (the one-state call) is computed while a pair's bound is below the smallest
        distance found so far, or below zero: a penetration can read anywhere below. Coal's
        distance of two meshes is never negative (zero in contact), so those pairs are skipped
        once a negative distance is known. The distance is the one-state value, up to the
        dependence of coal's distances of primitive pairs on its earlier calls (a few um, for the
        one-state test as well: docs/learned-checker.md); of pairs at the same distance, the
        lowest index, as `CoupledModel.min_distance`'s ``argmin``.
        """
        X = self._states(X)
        out = np.empty(len(X))
        which = np.empty(len(X), dtype=int)
        m = self.model
        for start in range(0, len(X), CHUNK):
            Xc = X[start : start + CHUNK]
            lower = self._lower_bounds(Xc, math.inf, self.distances.poses(Xc))
            order = np.argsort(lower, axis=1)
            for i in range(len(Xc)):
                pin.updateGeometryPlacements(
                    m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(Xc[i])
                )
                best, best_k = np.inf, int(order[i, 0])
                for k in order[i]:
                    if lower[i, k] > max(best, 0.0) + DISTANCE_TOL_M:
                        break
                    if best < 0.0 and self._mesh_mesh[k]:
                        continue
                    d = pin.computeDistance(m.geom_model, m.geom_data, int(k)).min_distance
                    if d < best or (d == best and k < best_k):  # `argmin`'s pair in a tie
                        best, best_k = d, int(k)
                out[start + i] = best
                which[start + i] = best_k
        return out, which

    def near_pairs(self, x: object, within_m: float) -> NearPairs:
        """Coal's distance of every pair nearer than ``within_m`` [m] at state ``x`` (10,), and
        the smallest distance over all pairs, by the bounds.

        The same values as `CoupledModel.distances` (the one-state call of each pair) for those
        pairs and as `CoupledModel.min_distance` for the smallest, up to the few um by which
        coal's distances of primitive pairs depend on its earlier calls: coal is asked for every
        pair whose lower bound is below ``within_m`` or the smallest distance found so far (a
        bound below zero says nothing of a penetration's depth, so ``within_m`` must be
        positive). `StateError` for a state of another shape or not finite.
        """
        if not isinstance(within_m, int | float) or not (
            math.isfinite(within_m) and within_m > 0.0
        ):
            raise ArgumentError("within_m", f"must be a positive distance [m], got {within_m!r}")
        X = self.model.check_state(x, "x", limits=False)[None]
        lower = self._lower_bounds(X, math.inf, self.distances.poses(X))[0]
        m = self.model
        pin.updateGeometryPlacements(m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(X[0]))
        near: list[int] = []
        near_d: list[float] = []
        best = math.inf
        for k in np.argsort(lower):
            if lower[k] > max(within_m, best) + DISTANCE_TOL_M:
                break
            d = pin.computeDistance(m.geom_model, m.geom_data, int(k)).min_distance
            best = min(best, d)
            if d < within_m:
                near.append(int(k))
                near_d.append(d)
        order = np.argsort(near, kind="stable")
        return NearPairs(np.array(near, dtype=int)[order], np.array(near_d)[order], best)


@dataclass(frozen=True)
class NearPairs:
    """The pairs of one state nearer than a distance (`BatchedValidity.near_pairs`).

    Attributes:
        pair_indices: Indices into the model's ``pairs``, ascending.
        distances_m: Coal's distance of each [m].
        min_distance_m: The smallest distance over all the model's pairs [m].
    """

    pair_indices: np.ndarray
    distances_m: np.ndarray
    min_distance_m: float


_BUILT: weakref.WeakKeyDictionary[CoupledSystem, BatchedValidity] = weakref.WeakKeyDictionary()


def batched_validity(system: CoupledSystem) -> BatchedValidity:
    """The `BatchedValidity` of ``system``, built once per system (kept while it lives)."""
    found = _BUILT.get(system)
    if found is None:
        found = _BUILT[system] = BatchedValidity(system)
    return found


def share_batched_validity(source: CoupledSystem, target: CoupledSystem) -> None:
    """Give ``target`` (the same collision set and margin as ``source``, the grasp elsewhere)
    ``source``'s test, rebound to it (`BatchedValidity.rebound`), unless it has its own;
    ``source``'s is built if it has none (once, for all the targets it serves)."""
    if target not in _BUILT:
        _BUILT[target] = batched_validity(source).rebound(target)
