"""The shoulder as one ball joint, and its three clinical angles.

The planning model's shoulder is three hinges (flexion, abduction, external rotation) with
coinciding axes origins: Euler angles, singular at 90 degrees of abduction, where flexion and
external rotation turn about the same axis. A real shoulder has no such singularity, so the
physics model makes it one ball joint; the executor reads its orientation back as the three
angles nearest a reference (the timed plan's), by damped least squares.
"""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pinocchio as pin

from toolkit.geometry.tree import KinematicTree
from toolkit.gimbal import ABDUCTION, FLEXION, ROTATION

SHOULDER_COLUMNS = (FLEXION, ABDUCTION, ROTATION)
REGULARIZATION = 0.01  # [rad of orientation per rad of angle] see `ShoulderAngles.angles`
_ITERATIONS = 30
REFINEMENT = (3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5)  # the regularisation's continuation
IN_RANGE_RAD = 2e-3  # angles in range that reproduce the orientation this well are the reading
EXACT_RAD = 2e-5  # the continuation stops once the orientation is reproduced this well [rad]
_REFINE_ITERATIONS = 4
_DIAGONAL = np.diag_indices(3)
_FALLBACK_STARTS = 8  # bounded solves tried again from the unbounded reading's equivalents
# and from the in-range orientations of a grid over the box nearest the target: this many of
# `_GRID_POINTS` per angle (where flexion and rotation are both past their bounds at the gimbal,
# the equivalents' slide ends in a corner whose solve stops up to 10 mrad short of the nearest)
_GRID_STARTS = 4
_GRID_POINTS = 9
# the directions `ShoulderAngles.range_error_within` turns along: the axes and the diagonals
# (every direction is within 36.2 degrees of one of them)
PROBE_DIRECTIONS = np.vstack(
    [np.vstack([np.eye(3), -np.eye(3)])]
    + [np.array(d, dtype=float) / np.sqrt(3.0) for d in itertools.product((-1, 1), repeat=3)]
)


class ShoulderAngles:
    """Rotation of the upper arm in the torso (flexion joint's) frame from the three angles, and
    back.

    Args:
        tree: The planning model's kinematic tree (the shoulder hinges' axes and placements).
    """

    def __init__(self, tree: KinematicTree) -> None:
        joints = [tree.columns.index(c) for c in SHOULDER_COLUMNS]
        # relative to the flexion joint's frame (the torso's, whose own rotation the first
        # placement carries)
        self._fixed = [np.eye(3)] + [np.asarray(tree.placements[j][:3, :3]) for j in joints[1:]]
        self._axes = [np.asarray(tree.axes[j]) for j in joints]
        self.range_error_rad = 0.0  # of the last bounded `angles` call [rad]
        self._grid: tuple[tuple[float, ...], np.ndarray, np.ndarray] | None = None

    def rotation(self, angles_rad: np.ndarray) -> np.ndarray:
        """The upper arm's orientation in the torso frame (3, 3)."""
        R = np.eye(3)
        for fixed, axis, q in zip(self._fixed, self._axes, angles_rad, strict=True):
            R = R @ fixed @ pin.exp3(axis * q)
        return R

    def quaternion(self, angles_rad: np.ndarray) -> np.ndarray:
        """The same as a MuJoCo quaternion (w, x, y, z)."""
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.rotation(angles_rad).reshape(-1))
        return quat

    def angles(
        self,
        quat: np.ndarray,
        reference_rad: np.ndarray,
        lower_rad: np.ndarray | None = None,
        upper_rad: np.ndarray | None = None,
    ) -> np.ndarray:
        """The three angles (3,) [rad] of the orientation ``quat``, nearest ``reference_rad``.

        With bounds (the range of motion), angles inside them are preferred: near the
        singularity a tiny rotation can move the unbounded reading far out of range along the
        singular direction while angles inside the range reproduce the orientation to
        `IN_RANGE_RAD`; those are returned then. Otherwise (the arm is really outside its range)
        the unbounded reading is. Either way ``range_error_rad`` is then the rotation from the
        orientation to the nearest one inside the bounds [rad]: how far past its range of motion
        the shoulder is, free of the angles' singularity (0 inside).

        Near the singularity an orientation a milliradian away can need flexion and rotation a
        tenth of a radian apart; so the angles minimise the orientation error plus
        `REGULARIZATION` squared times their squared distance from the reference (Tikhonov):
        along the singular direction they stay with the reference. A continuation then
        shrinks the regularisation (`REFINEMENT`) until the orientation is
        reproduced within `EXACT_RAD` (the record's states then put the grasp where the
        simulation has it, to hundredths of a millimetre), no further: along the singular
        direction the angles still stay with the reference.
        """
        target = np.empty(9)
        mujoco.mju_quat2Mat(target, np.asarray(quat, dtype=float))
        target = target.reshape(3, 3)
        ref = np.array(reference_rad, dtype=float)
        self.range_error_rad = 0.0
        if lower_rad is not None and upper_rad is not None:
            lo, hi = np.asarray(lower_rad, float), np.asarray(upper_rad, float)
            q, self.range_error_rad, free = self._inside(target, ref, lo, hi)
            if self.range_error_rad <= IN_RANGE_RAD:
                return q
            return free
        return self._solve(target, ref, None, None)

    def nearest_inside(
        self, angles_rad: np.ndarray, lower_rad: np.ndarray, upper_rad: np.ndarray
    ) -> tuple[np.ndarray, float]:
        """The angles inside the bounds (3,) [rad] whose orientation is nearest that of
        ``angles_rad``, and the rotation between the two orientations [rad].

        Near the singularity, clipping each angle into its range can turn the arm far (a
        reading a tenth of a radian out along the singular direction is an orientation a
        milliradian out); these angles turn it as little as the range allows."""
        lo, hi = np.asarray(lower_rad, float), np.asarray(upper_rad, float)
        angles = np.asarray(angles_rad, dtype=float)
        return self._inside(self.rotation(angles), angles, lo, hi)[:2]

    def range_error_within(
        self,
        angles_rad: np.ndarray,
        lower_rad: np.ndarray,
        upper_rad: np.ndarray,
        radius_rad: float,
    ) -> float:
        """The largest rotation past the bounds [rad] of the orientations ``radius_rad`` [rad]
        from that of ``angles_rad``, turned about 14 directions (the body axes and diagonals):
        above 0 where a turn that small, about one of them, takes the shoulder out of its range.
        The directions sample the turns of that size rather than cover them: every direction is
        within 36.2 degrees of a probe, so a boundary nearer than cos(36.2 deg) = 0.81 of
        ``radius_rad`` in any direction is found (farther ones may be). The angles' room says
        nothing of this near the singularity (a tiny rotation there can need angles far out
        along the singular direction); about 3 ms per direction."""
        lo, hi = np.asarray(lower_rad, float), np.asarray(upper_rad, float)
        angles = np.asarray(angles_rad, dtype=float)
        R = self.rotation(angles)
        return max(
            self._inside(R @ pin.exp3(radius_rad * u), angles, lo, hi)[1] for u in PROBE_DIRECTIONS
        )

    def _inside(self, target, ref, lo, hi) -> tuple[np.ndarray, float, np.ndarray | None]:
        """The angles in the box nearest ``ref`` whose orientation is nearest ``target``, the
        rotation left between them [rad], and the unbounded reading nearest ``ref`` where it was
        needed (None where the first solve was inside `IN_RANGE_RAD`).

        Solved from the reference clipped into the box first. Where that leaves more than
        `IN_RANGE_RAD`, the orientation may still be inside the range at angles far away:
        near the singularity the same orientation is flexion and rotation split another way,
        or a whole turn apart in each (a reading at rotation -1.76 rad with flexion 2.31 rad is
        the orientation of -0.83 rad and 1.38 rad). So the bounded solve is tried again from
        the unbounded reading's equivalents (each angle shifted by whole turns), each slid
        along the angles' weakest direction as far into the box as it goes (the orientation
        barely turns along it near the singularity), nearest the orientation first."""
        q = self._solve(target, np.clip(ref, lo, hi), lo, hi)
        err = float(np.linalg.norm(self._error(q, target)[0]))
        if err <= IN_RANGE_RAD:
            return q, err, None
        free = self._solve(target, ref, None, None)
        starts = self._starts_inside(target, free, lo, hi)[:_FALLBACK_STARTS]
        for start in [*starts, *self._grid_starts(target, lo, hi)]:
            other = self._solve(target, start, lo, hi)
            other_err = float(np.linalg.norm(self._error(other, target)[0]))
            if other_err < err:
                q, err = other, other_err
                if err <= IN_RANGE_RAD:
                    break
        return q, err, free

    def _starts_inside(self, target, free, lo, hi) -> list[np.ndarray]:
        """Starts in the box for `_inside`, from the unbounded reading ``free`` (see there)."""
        n = np.linalg.svd(self._error(free, target)[1])[2][-1]  # the weakest direction
        scored = []
        for shift in itertools.product((-2 * np.pi, 0.0, 2 * np.pi), repeat=3):
            q = free + np.array(shift)
            # the violation along q + t n is convex and piecewise linear: least at a breakpoint
            with np.errstate(divide="ignore", invalid="ignore"):
                ts = np.concatenate([(lo - q) / n, (hi - q) / n, [0.0]])
            ts = ts[np.isfinite(ts)]
            moved = q[None, :] + ts[:, None] * n[None, :]
            violation = (np.maximum(lo - moved, 0) + np.maximum(moved - hi, 0)).sum(axis=1)
            start = np.clip(moved[int(np.lexsort((np.abs(ts), violation))[0])], lo, hi)
            scored.append((float(np.linalg.norm(pin.log3(self.rotation(start).T @ target))), start))
        scored.sort(key=lambda c: c[0])
        return [c[1] for c in scored]

    def _grid_starts(self, target, lo, hi) -> np.ndarray:
        """The `_GRID_STARTS` angles of a regular grid over the box whose orientations are
        nearest ``target`` (the grid's rotations are built once per box)."""
        box = (*lo.tolist(), *hi.tolist())
        if self._grid is None or self._grid[0] != box:
            axes = [np.linspace(a, b, _GRID_POINTS) for a, b in zip(lo, hi, strict=True)]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            self._grid = (box, grid, self._rotations(grid))
        _, grid, rotations = self._grid
        # the rotation angle between two orientations falls as the trace of R^T T rises
        trace = np.einsum("nij,ij->n", rotations, target)
        return grid[np.argsort(-trace, kind="stable")[:_GRID_STARTS]]

    def _rotations(self, angles_rad: np.ndarray) -> np.ndarray:
        """`rotation` of each row of ``angles_rad`` (n, 3): (n, 3, 3), by Rodrigues' formula."""
        R = np.broadcast_to(np.eye(3), (len(angles_rad), 3, 3))
        for k, (fixed, axis) in enumerate(zip(self._fixed, self._axes, strict=True)):
            q = angles_rad[:, k, None, None]
            skew = np.array(
                [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]]
            )
            turn = np.eye(3) + np.sin(q) * skew + (1.0 - np.cos(q)) * (skew @ skew)
            R = R @ fixed @ turn
        return R

    def _solve(self, target, ref, lo, hi) -> np.ndarray:
        """Regularised Gauss-Newton toward ``target`` from ``ref``, in the box if given (an
        active set: joints at a bound with their step pointing out stay there, the others
        move)."""
        q = ref.copy()
        stages = [(REGULARIZATION, _ITERATIONS)] + [(lam, _REFINE_ITERATIONS) for lam in REFINEMENT]
        for k, (lam, iterations) in enumerate(stages):
            if k and float(np.linalg.norm(self._error(q, target)[0])) < EXACT_RAD:
                break  # the continuation: ever nearer exact, still anchored to the reference
            lam2 = lam**2
            for _ in range(iterations):
                err, J = self._error(q, target)
                grad = J.T @ err - lam2 * (q - ref)
                H = J.T @ J
                H[_DIAGONAL] += lam2
                step = np.linalg.solve(H, grad)
                if lo is not None:  # at most two rounds of freezing joints at their bounds
                    free = np.ones(3, dtype=bool)
                    for round_ in range(3):
                        out = free & (((q <= lo) & (step < 0)) | ((q >= hi) & (step > 0)))
                        if not out.any() or free.sum() == out.sum() or round_ == 2:
                            break
                        free &= ~out
                        step = np.zeros(3)
                        step[free] = np.linalg.solve(H[np.ix_(free, free)], grad[free])
                q = q + step if lo is None else np.clip(q + step, lo, hi)
                if np.abs(step).max() < 1e-12:
                    break
        return q

    def _error(self, q: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Orientation error of angles ``q`` to ``target`` (3,) and its Jacobian (3, 3).

        The Jacobian is the body-frame one of the orientation: with R = F0 E0 F1 E1 F2 E2 (the
        fixed placements F and the hinges' rotations E), turning hinge k turns the upper arm
        about its axis seen from the end, M_k^T a_k, with M_k the product after E_k."""
        rotations = [
            fixed @ pin.exp3(axis * qk)
            for fixed, axis, qk in zip(self._fixed, self._axes, q, strict=True)
        ]
        J = np.empty((3, 3))
        after = np.eye(3)  # M_k: the product of the factors after hinge k's rotation
        for k in (2, 1, 0):
            J[:, k] = after.T @ self._axes[k]
            after = rotations[k] @ after
        return pin.log3(after.T @ target), J
