"""The ``fast`` checker features compiled with Numba: one pass per state, no batch temporaries.

`learn.features.fast_features` computes the features with a few hundred PyTorch ops over a
batch; each op writes a fresh (rows, batch) array, so most of its time goes to memory traffic and
dispatch. `CompiledFastFeatures` computes the same features state by state in one loop, on the
same geometry (the buffers of `TorchKinematics` and `FastDistances`), in float64, and stores them
as float32. The PyTorch path stays the reference and the differentiable one (training, the
residual gradient); `CheckerNet.probability` uses this one. They agree to float32 rounding
(tested), except that near a table cell's edge the float32 and float64 angles may fall in
neighbouring cells, where the bilinear value is continuous.

The kernel is compiled on first use and cached on disk by Numba (``NUMBA_CACHE_DIR`` if set).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from learn.fast_distances import FastDistances
from toolkit.geometry.torch_kinematics import TorchKinematics

# LLVM's fast-math flags that keep infinities and NaNs (the minima start at +inf)
_FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}


LANES = 64  # states per block of the kernel (its inner loops run over a block's states)


@njit(cache=True, nogil=True, fastmath=_FAST)
def _rel(Rg, i, j, n):  # pragma: no cover - compiled
    """(R_r^T R_h)[i, j] of state ``n`` of the grasp frames' rotations ``Rg`` (2, 3, 3, L)."""
    r = Rg[0, 0, i, n] * Rg[1, 0, j, n] + Rg[0, 1, i, n] * Rg[1, 1, j, n]
    return r + Rg[0, 2, i, n] * Rg[1, 2, j, n]


@njit(cache=True, nogil=True, fastmath=_FAST)
def _features(  # pragma: no cover - compiled
    x,  # (N, 10) [rad]
    out,  # (F, N) float32
    centre,
    half_range,  # (10,)
    parents,
    state_index,  # (J,)
    placements,  # (J, 4, 4)
    axes,  # (J, 3)
    frame_joints,  # (2,)
    frame_placements,  # (2, 4, 4)
    seg_a,
    seg_b,  # (S, 3)
    seg_joint,  # (S,)
    seg_radius,  # (S,)
    ss_a,
    ss_b,  # (Rs, W)
    sb_points,  # (Q,) into [A, middle, B] (3 S)
    sb_frame,  # (Q, 3, 4) world -> box
    sb_aligned,  # whether every box's axes are the world's (then only its offset is applied)
    sb_half,  # (Q, 3)
    sb_radius,  # (Q,)
    sb_columns,  # (Rb, 3 V) into the Q rows
    tab_values,  # (T, G, G)
    tab_column,  # (T, 2)
    moving,  # (M,)
    scales,  # (K, 2) [m]
):
    L = LANES
    n_joints, S, Q = len(parents), len(seg_a), len(sb_points)
    Rs, Rb, T = ss_a.shape[0], sb_columns.shape[0], tab_values.shape[0]
    P = Rs + Rb + T
    G = tab_values.shape[1] if T else 1
    M = len(moving)
    sn, cs = np.empty((10, L)), np.empty((10, L))
    rot = np.zeros((n_joints + 1, 3, 3, L))
    pos = np.zeros((n_joints + 1, 3, L))
    for i in range(3):
        rot[0, i, i] = 1.0
    Rg, pg = np.empty((2, 3, 3, L)), np.empty((2, 3, L))
    A, B = np.empty((S, 3, L)), np.empty((S, 3, L))
    sdf = np.empty((Q, L))
    d = np.empty((P + 1, L))
    grid_per_rad = G / (2.0 * math.pi)
    for start in range(0, x.shape[0], L):
        m = min(L, x.shape[0] - start)
        col = 0
        for i in range(10):
            for n in range(m):
                v = x[start + n, i]
                sn[i, n], cs[i, n] = math.sin(v), math.cos(v)
                out[col, start + n] = (v - centre[i]) / half_range[i]
                out[col + 10, start + n] = sn[i, n]
                out[col + 20, start + n] = cs[i, n]
            col += 1
        col += 20
        # joint frames: R = R_parent P Rot(axis, q), p = p_parent + R_parent t
        for k in range(n_joints):
            p, q = parents[k], state_index[k]
            ax, ay, az = axes[k, 0], axes[k, 1], axes[k, 2]
            Pk = placements[k]
            for n in range(m):
                s, c = sn[q, n], cs[q, n]
                c1 = 1.0 - c
                l00, l01, l02 = c + c1 * ax * ax, c1 * ax * ay - s * az, c1 * ax * az + s * ay
                l10, l11, l12 = c1 * ay * ax + s * az, c + c1 * ay * ay, c1 * ay * az - s * ax
                l20, l21, l22 = c1 * az * ax - s * ay, c1 * az * ay + s * ax, c + c1 * az * az
                for i in range(3):
                    r0, r1, r2 = rot[p, i, 0, n], rot[p, i, 1, n], rot[p, i, 2, n]
                    m0 = r0 * Pk[0, 0] + r1 * Pk[1, 0] + r2 * Pk[2, 0]
                    m1 = r0 * Pk[0, 1] + r1 * Pk[1, 1] + r2 * Pk[2, 1]
                    m2 = r0 * Pk[0, 2] + r1 * Pk[1, 2] + r2 * Pk[2, 2]
                    rot[k + 1, i, 0, n] = m0 * l00 + m1 * l10 + m2 * l20
                    rot[k + 1, i, 1, n] = m0 * l01 + m1 * l11 + m2 * l21
                    rot[k + 1, i, 2, n] = m0 * l02 + m1 * l12 + m2 * l22
                    pos[k + 1, i, n] = pos[p, i, n] + r0 * Pk[0, 3] + r1 * Pk[1, 3] + r2 * Pk[2, 3]
        for j in range(1, n_joints + 1):
            for i in range(3):
                for n in range(m):
                    out[col, start + n] = pos[j, i, n] * 10.0
                col += 1
        # the grasp frames and their errors
        for g in range(2):
            j, F = frame_joints[g], frame_placements[g]
            for i in range(3):
                for n in range(m):
                    r0, r1, r2 = rot[j, i, 0, n], rot[j, i, 1, n], rot[j, i, 2, n]
                    for k in range(3):
                        Rg[g, i, k, n] = r0 * F[0, k] + r1 * F[1, k] + r2 * F[2, k]
                    pg[g, i, n] = pos[j, i, n] + r0 * F[0, 3] + r1 * F[1, 3] + r2 * F[2, 3]
        for n in range(m):
            dp0 = pg[1, 0, n] - pg[0, 0, n]
            dp1 = pg[1, 1, n] - pg[0, 1, n]
            dp2 = pg[1, 2, n] - pg[0, 2, n]
            w0 = 0.5 * (_rel(Rg, 2, 1, n) - _rel(Rg, 1, 2, n))
            w1 = 0.5 * (_rel(Rg, 0, 2, n) - _rel(Rg, 2, 0, n))
            w2 = 0.5 * (_rel(Rg, 1, 0, n) - _rel(Rg, 0, 1, n))
            o = start + n
            out[col, o], out[col + 1, o], out[col + 2, o] = dp0 * 100.0, dp1 * 100.0, dp2 * 100.0
            out[col + 3, o], out[col + 4, o], out[col + 5, o] = w0, w1, w2
            out[col + 6, o] = math.log10(math.sqrt(dp0 * dp0 + dp1 * dp1 + dp2 * dp2) + 1e-6)
            out[col + 7, o] = math.log10(math.sqrt(w0 * w0 + w1 * w1 + w2 * w2) + 1e-6)
        col += 8
        # segment ends in the world, and the moving ones as features
        for sg in range(S):
            j = seg_joint[sg]
            for i in range(3):
                for n in range(m):
                    r0, r1, r2 = rot[j, i, 0, n], rot[j, i, 1, n], rot[j, i, 2, n]
                    A[sg, i, n] = pos[j, i, n] + r0 * seg_a[sg, 0] + r1 * seg_a[sg, 1]
                    A[sg, i, n] += r2 * seg_a[sg, 2]
                    B[sg, i, n] = pos[j, i, n] + r0 * seg_b[sg, 0] + r1 * seg_b[sg, 1]
                    B[sg, i, n] += r2 * seg_b[sg, 2]
        for i in range(3):
            for k in range(M):
                for n in range(m):
                    out[col + i * 2 * M + k, start + n] = A[moving[k], i, n] * 10.0
                    out[col + i * 2 * M + M + k, start + n] = B[moving[k], i, n] * 10.0
        col += 6 * M
        # pair distances: segment pairs (as `learn.fast_distances._segment_distance`)
        for r in range(Rs):
            for w in range(ss_a.shape[1]):
                i, j = ss_a[r, w], ss_b[r, w]
                radii = seg_radius[i] + seg_radius[j]
                for n in range(m):
                    d10, d11, d12 = (
                        B[i, 0, n] - A[i, 0, n],
                        B[i, 1, n] - A[i, 1, n],
                        B[i, 2, n] - A[i, 2, n],
                    )
                    d20, d21, d22 = (
                        B[j, 0, n] - A[j, 0, n],
                        B[j, 1, n] - A[j, 1, n],
                        B[j, 2, n] - A[j, 2, n],
                    )
                    e0, e1, e2 = (
                        A[i, 0, n] - A[j, 0, n],
                        A[i, 1, n] - A[j, 1, n],
                        A[i, 2, n] - A[j, 2, n],
                    )
                    a = d10 * d10 + d11 * d11 + d12 * d12
                    e = d20 * d20 + d21 * d21 + d22 * d22
                    b = d10 * d20 + d11 * d21 + d12 * d22
                    c = d10 * e0 + d11 * e1 + d12 * e2
                    f = d20 * e0 + d21 * e1 + d22 * e2
                    s = min(max((b * f - c * e) / max(a * e - b * b, 1e-20), 0.0), 1.0)
                    t = min(max((b * s + f) / e, 0.0), 1.0)
                    s = min(max((b * t - c) / a, 0.0), 1.0)
                    gap2 = e0 * e0 + e1 * e1 + e2 * e2 + s * s * a + t * t * e
                    gap2 += 2.0 * (s * c - t * f - s * t * b)
                    v = math.sqrt(max(gap2, 1e-20)) - radii
                    d[r, n] = v if w == 0 else min(d[r, n], v)
        # box pairs: the box's signed distance at a segment's ends and middle, minus its radius
        for row in range(Q):
            sg, kind = sb_points[row] % S, sb_points[row] // S
            wa = 1.0 if kind == 0 else (0.5 if kind == 1 else 0.0)
            fr, half, radius = sb_frame[row], sb_half[row], sb_radius[row]
            for n in range(m):
                v0 = wa * A[sg, 0, n] + (1.0 - wa) * B[sg, 0, n]
                v1 = wa * A[sg, 1, n] + (1.0 - wa) * B[sg, 1, n]
                v2 = wa * A[sg, 2, n] + (1.0 - wa) * B[sg, 2, n]
                if sb_aligned:
                    q0, q1, q2 = v0 + fr[0, 3], v1 + fr[1, 3], v2 + fr[2, 3]
                else:
                    q0 = fr[0, 0] * v0 + fr[0, 1] * v1 + fr[0, 2] * v2 + fr[0, 3]
                    q1 = fr[1, 0] * v0 + fr[1, 1] * v1 + fr[1, 2] * v2 + fr[1, 3]
                    q2 = fr[2, 0] * v0 + fr[2, 1] * v1 + fr[2, 2] * v2 + fr[2, 3]
                e0, e1, e2 = abs(q0) - half[0], abs(q1) - half[1], abs(q2) - half[2]
                o0, o1, o2 = max(e0, 0.0), max(e1, 0.0), max(e2, 0.0)
                inside = min(max(max(e0, e1), e2), 0.0)
                sdf[row, n] = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2) + inside - radius
        for r in range(Rb):
            for k in range(sb_columns.shape[1]):
                row = sb_columns[r, k]
                for n in range(m):
                    d[Rs + r, n] = sdf[row, n] if k == 0 else min(d[Rs + r, n], sdf[row, n])
        # tables: bilinear on the periodic grid
        for t in range(T):
            V = tab_values[t]
            for n in range(m):
                ua = (x[start + n, tab_column[t, 0]] + math.pi) * grid_per_rad
                ub = (x[start + n, tab_column[t, 1]] + math.pi) * grid_per_rad
                fa, fb = math.floor(ua), math.floor(ub)
                wa, wb = ua - fa, ub - fb
                ia, ib = int(fa) % G, int(fb) % G
                ja, jb = (ia + 1) % G, (ib + 1) % G
                lo = V[ia, ib] + wb * (V[ia, jb] - V[ia, ib])
                hi = V[ja, ib] + wb * (V[ja, jb] - V[ja, ib])
                d[Rs + Rb + t, n] = lo + wa * (hi - lo)
        for p in range(P):
            for n in range(m):
                d[P, n] = d[p, n] if p == 0 else min(d[P, n], d[p, n])
        for k in range(scales.shape[0]):
            low, high = scales[k, 0], scales[k, 1]
            half = 0.5 * (high - low)
            for p in range(P + 1):
                for n in range(m):
                    out[col, start + n] = (min(max(d[p, n], low), high) - (low + half)) / half
                col += 1


class CompiledFastFeatures:
    """`learn.features.fast_features` (with the normalised angles in front) as one compiled loop.

    Build from the checker's `TorchKinematics`, `FastDistances` and joint bounds (centre, half
    range); call on states (N, 10) [rad] for the network inputs (N, `width`) in float32.
    """

    def __init__(
        self,
        kinematics: TorchKinematics,
        distances: FastDistances,
        centre: np.ndarray,
        half_range: np.ndarray,
        scales_m: tuple[tuple[float, float], ...],
    ) -> None:
        def f64(t) -> np.ndarray:
            return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float64)

        def i64(t) -> np.ndarray:
            return np.ascontiguousarray(np.asarray(t), dtype=np.int64)

        fd = distances
        frame = f64(fd._sb_frame)[..., 0]  # (3, 4, Q)
        self._args = (
            np.ascontiguousarray(centre, dtype=np.float64),
            np.ascontiguousarray(half_range, dtype=np.float64),
            i64(kinematics.parents),
            i64(kinematics.state_index),
            f64(kinematics.placements),
            f64(kinematics.axes),
            i64(kinematics.frame_joints),
            f64(kinematics.frame_placements),
            f64(fd.seg_a),
            f64(fd.seg_b),
            i64(fd.seg_joint),
            f64(fd.seg_radius),
            i64(fd.ss_a),
            i64(fd.ss_b),
            i64(fd._sb_points),
            np.ascontiguousarray(frame.transpose(2, 0, 1)),
            bool(fd._sb_aligned),
            np.ascontiguousarray(f64(fd._sb_half)[..., 0].T),
            f64(fd._sb_radius)[:, 0].copy(),
            i64(fd._sb_columns),
            f64(fd.tab_values),
            i64(fd.tab_column),
            i64(fd._moving),
            np.array(scales_m, dtype=np.float64).reshape(-1, 2),
        )
        self.width = 10 + 20 + 3 * len(kinematics.parents) + 8 + fd.end_count
        self.width += len(scales_m) * (fd.pairs + 1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Network inputs (N, `width`) float32 of states ``x`` (N, 10) [rad]."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 10:
            raise ValueError(f"expected states of shape (N, 10), got {x.shape}")
        if not np.isfinite(x).all():
            bad = int(np.flatnonzero(~np.isfinite(x).all(axis=1))[0])
            raise ValueError(f"state {bad} holds NaN or infinite values")
        out = np.empty((self.width, len(x)), dtype=np.float32)
        _features(x, out, *self._args)
        return out.T


def compile_kernel() -> None:
    """Compile the kernel (into Numba's disk cache) on a geometry of one joint, one segment, one
    box and one table: the argument types, and so the compiled code, are every checker's."""
    import torch

    eye = np.eye(4)
    kinematics = TorchKinematics([0], [0], [1, 1], eye[None], np.array([[0.0, 0.0, 1.0]]),
                                 np.stack([eye, eye]))  # fmt: skip
    index = torch.zeros((1, 1), dtype=torch.int64)
    distances = FastDistances(
        {
            "seg_a": torch.zeros(1, 3),
            "seg_b": torch.tensor([[0.1, 0.0, 0.0]]),
            "seg_joint": torch.tensor([1]),
            "seg_radius": torch.tensor([0.05]),
            "ss_a": index,
            "ss_b": index,
            "sb_seg": index,
            "sb_box": torch.tensor([0]),
            "box_world": torch.eye(4)[None],
            "box_half": torch.ones(1, 3),
            "tab_values": torch.zeros(1, 2, 2),
            "tab_column": torch.tensor([[0, 1]]),
            "pair_index": torch.tensor([0, 1, 2]),
        }
    )
    CompiledFastFeatures(kinematics, distances, np.zeros(10), np.ones(10), ((-0.1, 0.3),))(
        np.zeros((1, 10))
    )
