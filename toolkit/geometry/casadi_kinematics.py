"""CasADi backend: symbolic frame poses over a `KinematicTree`, and the SE(3) log.

For each joint on a frame's chain, the constant joint placement is followed by a rotation about
the joint's axis (Rodrigues); the frame's constant placement closes the chain.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from toolkit.geometry.lie import log3, log6_linear
from toolkit.geometry.ops import casadi_ops
from toolkit.geometry.tree import FrameSpec, KinematicTree

_OPS = casadi_ops()


def _rot_axis(axis: np.ndarray, q: ca.SX) -> ca.SX:
    """Rotation by angle ``q`` [rad] about the unit ``axis``: ``c I + s [a]x + (1 - c) a a^T``."""
    a = ca.DM(axis)
    c, s = ca.cos(q), ca.sin(q)
    return c * ca.DM.eye(3) + s * ca.skew(a) + (1 - c) * ca.mtimes(a, a.T)


def frame_pose(tree: KinematicTree, frame: FrameSpec, x: ca.SX) -> tuple[ca.SX, ca.SX]:
    """World rotation (3x3) and translation (3x1) [m] of a frame, as expressions of ``x``."""
    R: ca.SX = ca.SX.eye(3)
    p: ca.SX = ca.SX.zeros(3, 1)
    for j in frame.chain:
        M = tree.placements[j - 1]
        p = p + ca.mtimes(R, ca.DM(M[:3, 3]))
        R = ca.mtimes(R, ca.DM(M[:3, :3]))
        R = ca.mtimes(R, _rot_axis(tree.axes[j - 1], x[tree.column(j)]))
    p = p + ca.mtimes(R, ca.DM(frame.placement[:3, 3]))
    R = ca.mtimes(R, ca.DM(frame.placement[:3, :3]))
    return R, p


def log6(R: ca.SX, p: ca.SX) -> ca.SX:
    """SE(3) log of ``(R, p)`` as a (6,) vector ``[v, w]``, linear part first, like ``pin.log6``."""
    w, theta = log3([[R[i, j] for j in range(3)] for i in range(3)], _OPS)
    lin = log6_linear(w, theta, (p[0], p[1], p[2]), _OPS)
    return ca.vertcat(*lin, *w)
