"""`BatchedValidity`: the one-state validity test (`ValidityChecker.is_valid`) for many states at
once, with the same answer.

A batch (N, 10) runs the one-state test's stages in its order, each on the states still standing:

1. joint limits and range of motion: the same comparisons;
2. the contact residual: `NumpyKinematics.contact_error` (equal to Pinocchio's to ~1e-15); the
   states within `RESIDUAL_BAND` of a tolerance are recomputed with the one-state formula;
3. collisions, per checked pair:

   - *clear* where the conservative distance of `NumpyDistances` (bounding capsules that contain
     every mesh triangle, the exact round shapes, sphere covers against boxes and cylinders) is
     above the scene's ``collision_margin_m`` by more than `BAND_M`: the bodies are farther apart
     than the margin, so coal cannot report a collision;
   - *colliding* where two round bodies' exact distance is below the margin by more than `BAND_M`;
   - otherwise coal decides, with the one-state test's own call (`pin.computeCollision` on the
     model's ``geom_data``, whose requests carry the margin), nearest pair first, until one
     collides.

So a state is declared collision-free only by bounds that clear it or by coal, and colliding only
by coal or an exact distance; `BAND_M` exceeds coal's tolerance (1e-6 m) a hundredfold.
`min_distance` gives `CoupledModel.min_distance` with coal distances only for the pairs the
bounds cannot rule out.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from toolkit.errors import StateError
from toolkit.geometry.collision_set import ROUND
from toolkit.geometry.numpy_distances import NumpyDistances
from toolkit.validity import REASONS

if TYPE_CHECKING:
    from toolkit.system import CoupledSystem

BAND_M = 1e-4  # distances within this of the collision margin are left to coal [m]
RESIDUAL_BAND = 1e-9  # residuals within this of a tolerance are recomputed one by one [m, rad]
DISTANCE_TOL_M = 1e-4  # slack of the branch and bound of `min_distance` on coal's accuracy [m]
CHUNK = 4096  # states per evaluation chunk (bounds the memory of the pair arrays)


@dataclass(frozen=True)
class BatchedValidityResult:
    """Validity of a batch of N states, as `ValidityChecker.is_valid` would give one by one.

    Attributes:
        valid: (N,) True where every test passed.
        reason: (N,) the first failing test, one of `REASONS` (``ok`` where valid).
        contact_pos_m: (N,) contact position error [m] (NaN where a limit test failed first).
        contact_rot_rad: (N,) contact orientation error [rad] (NaN likewise).
        coal_pairs: How many (state, pair) collision checks were left to coal.
    """

    valid: np.ndarray
    reason: np.ndarray
    contact_pos_m: np.ndarray
    contact_rot_rad: np.ndarray
    coal_pairs: int

    def __len__(self) -> int:
        return len(self.valid)

    def counts(self) -> dict[str, int]:
        """Number of states per reason (every reason of `REASONS`, zeros included)."""
        return {r: int(np.count_nonzero(self.reason == r)) for r in REASONS}


class BatchedValidity:
    """The validity test of a `CoupledSystem` for batches of states (see the module docstring).

    Args:
        system: The scene's system; its model's ``data`` and ``geom_data`` are used for the coal
            checks (as the one-state test uses them).
    """

    def __init__(self, system: CoupledSystem) -> None:
        self.system = system
        model = system.model
        self.model = model
        self.tolerances = system.scene.tolerances
        self.margin_m = self.tolerances.collision_margin_m
        self.distances = NumpyDistances.from_model(model)
        self.kinematics = self.distances.kinematics
        cs = model.collision_set
        bodies = cs.bodies
        self.pair_count = len(cs.pairs)
        self._round = np.array(
            [bodies[p.first].shape in ROUND and bodies[p.second].shape in ROUND for p in cs.pairs]
        )
        self._mesh_mesh = np.array(
            [bodies[p.first].shape == "mesh" and bodies[p.second].shape == "mesh" for p in cs.pairs]
        )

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
        coal_pairs = 0
        for start in range(0, n, CHUNK):
            sl = slice(start, start + CHUNK)
            v, r, p, o, c = self._check_chunk(X[sl])
            valid[sl], reason[sl], pos[sl], rot[sl] = v, r, p, o
            coal_pairs += c
        return BatchedValidityResult(valid, reason.astype(str), pos, rot, coal_pairs)

    def _check_chunk(
        self, X: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        m, tol = self.model, self.tolerances
        n = len(X)
        reason = np.full(n, "ok", dtype=object)
        pos = np.full(n, np.nan)
        rot = np.full(n, np.nan)
        # 1. limits: the first joint outside decides between the robot's and the arm's
        outside = (m.x_lower > X) | (m.x_upper < X)
        bad = outside.any(axis=1)
        first = np.argmax(outside, axis=1)
        reason[bad & (first < 6)] = "robot_limits"
        reason[bad & (first >= 6)] = "human_rom"
        live = np.flatnonzero(~bad)
        # 2. contact residual
        if len(live):
            p, o = self.kinematics.contact_error(X[live])
            near = (np.abs(p - tol.contact_pos_m) <= RESIDUAL_BAND) | (
                np.abs(o - tol.contact_rot_rad) <= RESIDUAL_BAND
            )
            for i in np.flatnonzero(near):
                err = self.system.constraint.error(X[live[i]])
                p[i], o[i] = err.pos_m, err.rot_rad
            pos[live], rot[live] = p, o
            off = (p > tol.contact_pos_m) | (o > tol.contact_rot_rad)
            reason[live[off]] = "contact_residual"
            live = live[~off]
        # 3. collisions
        coal_pairs = 0
        if len(live):
            hit, coal_pairs = self._collides(X[live])
            reason[live[hit]] = "collision"
        return reason == "ok", reason, pos, rot, coal_pairs

    def collides(self, X: object) -> np.ndarray:
        """Whether each state (N, 10) collides, as `CoupledModel.first_collision` is not None
        (the collision stage alone: no limit or residual test)."""
        X = self._states(X)
        return np.concatenate(
            [self._collides(X[i : i + CHUNK])[0] for i in range(0, len(X), CHUNK)]
        )

    def _collides(self, X: np.ndarray) -> tuple[np.ndarray, int]:
        """Whether each state (n, 10) collides (coal's answer), and how many coal checks ran."""
        margin = self.margin_m
        lower = self.distances.pair_distances(X, cutoff_m=margin + BAND_M)  # (n, P)
        open_ = lower <= margin + BAND_M
        certain = open_ & self._round[None, :] & (lower < margin - BAND_M)
        hit = certain.any(axis=1)
        undecided = open_ & ~certain & ~hit[:, None]
        m = self.model
        coal_pairs = 0
        for i in np.flatnonzero(undecided.any(axis=1)):
            pin.updateGeometryPlacements(
                m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(X[i])
            )
            ks = np.flatnonzero(undecided[i])
            for k in ks[np.argsort(lower[i, ks], kind="stable")]:
                coal_pairs += 1
                if pin.computeCollision(m.geom_model, m.geom_data, int(k)):
                    hit[i] = True
                    break
        return hit, coal_pairs

    # -- labels ------------------------------------------------------------------------------------
    def min_distance(self, X: object) -> np.ndarray:
        """`CoupledModel.min_distance` of each state (N,) [m], by branch and bound.

        Per state, pairs are visited in order of their conservative lower bound, and coal's
        distance (the one-state call) is computed while a pair's bound is below the smallest
        distance found so far, or below zero: a penetration can read anywhere below. Coal's
        distance of two meshes is never negative (zero in contact), so those pairs are skipped
        once a negative distance is known. The result is the one-state value bit for bit, except
        in penetrations of two primitives, whose depth (coal's EPA) depends on coal's earlier
        calls by up to ~1e-6 m, for the one-state test as well.
        """
        X = self._states(X)
        out = np.empty(len(X))
        m = self.model
        for start in range(0, len(X), CHUNK):
            Xc = X[start : start + CHUNK]
            lower = self.distances.pair_distances(Xc)
            order = np.argsort(lower, axis=1)
            for i in range(len(Xc)):
                pin.updateGeometryPlacements(
                    m.model, m.data, m.geom_model, m.geom_data, m.q_from_x(Xc[i])
                )
                best = np.inf
                for k in order[i]:
                    if lower[i, k] > max(best, 0.0) + DISTANCE_TOL_M:
                        break
                    if best < 0.0 and self._mesh_mesh[k]:
                        continue
                    d = pin.computeDistance(m.geom_model, m.geom_data, int(k)).min_distance
                    best = min(best, d)
                out[start + i] = best
        return out


_BUILT: weakref.WeakKeyDictionary[CoupledSystem, BatchedValidity] = weakref.WeakKeyDictionary()


def batched_validity(system: CoupledSystem) -> BatchedValidity:
    """The `BatchedValidity` of ``system``, built once per system (kept while it lives)."""
    found = _BUILT.get(system)
    if found is None:
        found = _BUILT[system] = BatchedValidity(system)
    return found
