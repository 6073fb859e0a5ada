"""Distances between primitive shapes, written once on components for every backend (see `ops`).

Points and segment ends are given as three components (arrays of any common shape). Every
function is exact for its shapes; distances are in metres and negative inside.
"""

from __future__ import annotations

from typing import Any

from toolkit.geometry.lie import Vec, dot
from toolkit.geometry.ops import Ops

SHAPES: tuple[str, ...] = ("box", "sphere", "cylinder", "capsule")


def segment_distance(p1: Vec, q1: Vec, p2: Vec, q2: Vec, ops: Ops) -> Any:
    """Distances between segments ``p1``-``q1`` and ``p2``-``q2`` [m].

    Closest points by clamping the line parameters (Ericson, Real-Time Collision Detection,
    5.1.9); a zero-length segment is a point, parallel segments take ``s = 0`` first.
    """
    d1 = tuple(q - p for p, q in zip(p1, q1, strict=True))
    d2 = tuple(q - p for p, q in zip(p2, q2, strict=True))
    r = tuple(a - b for a, b in zip(p1, p2, strict=True))
    a = ops.clip(dot(d1, d1), 1e-300, None)
    e = ops.clip(dot(d2, d2), 1e-300, None)
    f, c, b = dot(d2, r), dot(d1, r), dot(d1, d2)
    rr = dot(r, r)
    denom = a * e - b * b  # >= 0; zero for parallel segments
    ok = denom > 1e-12 * a * e
    s = ops.clip(ops.where(ok, b * f - c * e, 0.0) / ops.where(ok, denom, 1.0), 0.0, 1.0)
    t = (b * s + f) / e
    s = ops.where(t < 0.0, ops.clip(-c / a, 0.0, 1.0), s)
    s = ops.where(t > 1.0, ops.clip((b - c) / a, 0.0, 1.0), s)
    t = ops.clip(t, 0.0, 1.0)
    # |r + s d1 - t d2|^2, expanded
    gap2 = rr + s * s * a + t * t * e + 2.0 * (s * c - t * f - s * t * b)
    return ops.sqrt(ops.clip(gap2, 0.0, None) + ops.eps)


def signed_distance(shape: str, q: Vec, size: Vec, ops: Ops) -> Any:
    """Signed distance [m] of points ``q`` (in the primitive's frame) to a primitive.

    ``size``: box: half sides; sphere: ``(r, -, -)``; cylinder and capsule (along z):
    ``(r, half length, -)``.
    """
    if shape == "sphere":
        return ops.sqrt(dot(q, q) + ops.eps) - size[0]
    if shape == "capsule":
        axial = ops.minimum(ops.maximum(q[2], -size[1]), size[1])
        off = (q[0], q[1], q[2] - axial)
        return ops.sqrt(dot(off, off) + ops.eps) - size[0]
    if shape == "box":
        d = [abs(q[k]) - size[k] for k in range(3)]
    elif shape == "cylinder":
        d = [ops.sqrt(q[0] * q[0] + q[1] * q[1] + ops.eps) - size[0], abs(q[2]) - size[1]]
    else:
        raise ValueError(f"unknown shape {shape!r}; expected one of {SHAPES}")
    sq = sum(ops.clip(dk, 0.0, None) ** 2 for dk in d)
    positive = sq > 0.0
    outside = ops.where(positive, ops.sqrt(ops.where(positive, sq, 1.0)), 0.0)
    inside = d[0]
    for dk in d[1:]:
        inside = ops.maximum(inside, dk)
    return outside + ops.clip(inside, None, 0.0)
