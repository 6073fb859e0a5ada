"""The wiper as obstacles of the holder's scene, so that the holder's plans keep clear of it.

While the holder repositions the arm the wiper stands at one pose (its rest). Each of its
collision objects there becomes a capsule obstacle (kind ``furniture``) that contains it: the
capsule's axis along the object's points' principal direction, its caps at their extreme
projections, its radius the largest distance of a point from that segment. The points are a
mesh's vertices, a box's corners, a cylinder's rims (sampled, the radius widened by what the
samples cut off), so each capsule holds the object's convex hull. The holder's system built on
`scene_with_wiper` then tests the arm and the holder against them like any obstacle.
"""

from __future__ import annotations

import dataclasses
import math

import coal
import numpy as np
import pinocchio as pin

from toolkit.bathing.wiper import PREFIX, WiperModel
from toolkit.scene import Obstacle, Pose, Scene

RIM_SAMPLES = 32  # points on each rim of a cylinder


def _points(geometry: object) -> tuple[np.ndarray, float]:
    """Points whose convex hull holds ``geometry`` (in its own frame), and what to add to a
    radius fitted to them [m]."""
    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide)
        corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)
        return corners * h, 0.0
    if isinstance(geometry, coal.Cylinder):
        a = 2.0 * math.pi * np.arange(RIM_SAMPLES) / RIM_SAMPLES
        r, z = geometry.radius, geometry.halfLength
        rim = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(RIM_SAMPLES)], axis=1)
        ends = [rim + np.array([0.0, 0.0, s * z]) for s in (-1.0, 1.0)]
        return np.vstack(ends), r * (1.0 - math.cos(math.pi / RIM_SAMPLES))
    return np.asarray(geometry.vertices(), dtype=float), 0.0


def _capsule(points: np.ndarray, widen_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The segment (two ends) and radius of a capsule that holds ``points``."""
    centre = points.mean(axis=0)
    axis = np.linalg.svd(points - centre)[2][0]
    t = (points - centre) @ axis
    a, b = centre + t.min() * axis, centre + t.max() * axis
    ab = b - a
    s = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
    radius = float(np.linalg.norm(points - (a + s[:, None] * ab), axis=1).max())
    return a, b, radius + widen_m


def wiper_obstacles(wiper: WiperModel, q: np.ndarray | None = None) -> tuple[Obstacle, ...]:
    """The wiper at joint angles ``q`` (6; default its rest) as capsules, one per collision
    object, named ``wiper_<part>``."""
    q = wiper.rest if q is None else np.asarray(q, dtype=float)
    pin.updateGeometryPlacements(wiper.model, wiper.data, wiper.geometry, wiper.geometry_data, q)
    out = []
    for i, obj in enumerate(wiper.geometry.geometryObjects):
        local, widen = _points(obj.geometry)
        placement = wiper.geometry_data.oMg[i]
        world = local @ placement.rotation.T + placement.translation
        a, b, radius = _capsule(world, widen)
        length = float(np.linalg.norm(b - a))
        z = (b - a) / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
        x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        rpy = tuple(float(v) for v in pin.rpy.matrixToRpy(R))
        pose = Pose(tuple(float(v) for v in 0.5 * (a + b)), rpy)
        name = PREFIX + wiper.parts[i]
        out.append(Obstacle(name, "furniture", "capsule", (0.0, 0.0, 0.0), radius, length, pose))
    return tuple(out)


def scene_with_wiper(scene: Scene, wiper: WiperModel, q: np.ndarray | None = None) -> Scene:
    """``scene`` with the wiper at ``q`` (default its rest) among its obstacles."""
    return dataclasses.replace(scene, obstacles=scene.obstacles + wiper_obstacles(wiper, q))
