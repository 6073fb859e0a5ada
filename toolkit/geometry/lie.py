"""Logarithms of SO(3) and SE(3), written once on components for every backend (see `ops`).

A rotation is given as nested rows ``R[i][j]`` and a vector as three components; each component may
be a NumPy array (a batch), a PyTorch tensor or a CasADi expression. Branches are selected
element-wise, and the inputs of unused branches are replaced by safe values, so that neither
values nor derivatives become NaN.
"""

from __future__ import annotations

from typing import Any

from toolkit.geometry.ops import Ops

Vec = tuple[Any, Any, Any]
_SMALL_SIN = 1e-4  # below this sin(theta) (theta < pi/2), log3 uses its Taylor series
_SMALL_THETA2 = 1e-4  # below this theta^2, the log6 coefficients use their Taylor series


def dot(u: Vec, v: Vec) -> Any:
    """Dot product of two 3-vectors given by components."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def cross(u: Vec, v: Vec) -> Vec:
    """Cross product of two 3-vectors given by components."""
    return (
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    )


def log3(R: Any, ops: Ops) -> tuple[Vec, Any]:
    """Rotation vector ``w`` [rad] and angle ``theta`` in ``[0, pi]`` of a rotation ``R[i][j]``.

    Three regimes: ``cos(theta) < 0`` takes the axis from the largest column of the symmetric part
    ``(R + R^T)/2 - cos(theta) I = (1 - cos(theta)) a a^T``, signed by the skew part (accurate up
    to ``theta = pi``, where either sign is a logarithm); a small ``s = sin(theta)`` uses
    ``w = v (1 + s^2/6 + 3 s^4/40)``; otherwise ``w = theta / sin(theta) v``, with ``v`` the skew
    part's vector.
    """
    v = (
        0.5 * (R[2][1] - R[1][2]),
        0.5 * (R[0][2] - R[2][0]),
        0.5 * (R[1][0] - R[0][1]),
    )
    s = ops.sqrt(dot(v, v) + ops.eps_angle)  # sin(theta)
    c = ops.clip(0.5 * (R[0][0] + R[1][1] + R[2][2] - 1.0), -1.0, 1.0)  # cos(theta)
    theta = ops.atan2(s, c)
    small = s < _SMALL_SIN
    scale = ops.where(
        small, 1.0 + s * s / 6.0 + 3.0 * s**4 / 40.0, theta / ops.where(small, 1.0, s)
    )
    obtuse = c < 0.0
    B = [[0.5 * (R[i][j] + R[j][i]) - (c if i == j else 0.0) for j in range(3)] for i in range(3)]
    first = ops.logical_and(B[0][0] >= B[1][1], B[0][0] >= B[2][2])
    second = B[1][1] >= B[2][2]
    col = [ops.where(first, B[i][0], ops.where(second, B[i][1], B[i][2])) for i in range(3)]
    col = [
        ops.where(obtuse, col[0], 1.0),
        ops.where(obtuse, col[1], 0.0),
        ops.where(obtuse, col[2], 0.0),
    ]
    norm = ops.sqrt(dot(col, col))
    sign = ops.where(dot(col, v) >= 0.0, 1.0, -1.0)
    w = tuple(ops.where(obtuse, theta * sign * (col[i] / norm), scale * v[i]) for i in range(3))
    return w, theta


def log6_linear(w: Vec, theta: Any, p: Vec, ops: Ops) -> Vec:
    """Linear part of the SE(3) log of ``(exp(w), p)``, like ``pin.log6(M).linear``.

    ``V^-1 p = alpha p - [w]x p / 2 + beta (w . p) w`` with ``alpha = (t/2) cot(t/2)`` and
    ``beta = 1/t^2 - cot(t/2) / (2 t)``, their Taylor series near ``t = 0``.
    """
    t2 = theta * theta
    small = t2 < _SMALL_THETA2
    th = ops.where(small, 1.0, theta)
    half_cot = 0.5 / ops.tan(0.5 * th)
    alpha = ops.where(small, 1.0 - t2 / 12.0 - t2 * t2 / 720.0, th * half_cot)
    beta = ops.where(small, 1.0 / 12.0 + t2 / 720.0, 1.0 / (th * th) - half_cot / th)
    wp = dot(w, p)
    wxp = cross(w, p)
    return tuple(alpha * p[i] - 0.5 * wxp[i] + beta * wp * w[i] for i in range(3))
