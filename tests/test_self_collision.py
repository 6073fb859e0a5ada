"""Robot self-collision on our manifold: only adjacent links go unchecked, and contact is collision.

The UR5's SRDF disables pairs that random joint samples never bring together; on the contact
manifold the wrist folds back far more often (an independent check found forearm-wrist contacts in
planned paths). Every disabled robot pair must be adjacent in the kinematic tree, and a state whose
links touch (distance zero, or within the scene's margin) is a collision.
"""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

from toolkit import CoupledSystem
from toolkit.model import GRIPPER_LINK, ROBOT_LINKS

FOLDED = ("forearm_link", "wrist_3_link")


def _parent_joint(system: CoupledSystem, link: str) -> int:
    m = system.model.model
    return m.frames[m.getFrameId(link)].parentJoint


@pytest.mark.parametrize("scene", ["supine", "seated"])
def test_only_adjacent_robot_links_are_unchecked(scene, request):
    system: CoupledSystem = request.getfixturevalue(scene)
    m = system.model.model
    checked = {frozenset((p.first, p.second)) for p in system.model.pairs}
    for a, b in itertools.combinations(ROBOT_LINKS, 2):
        ja, jb = _parent_joint(system, a), _parent_joint(system, b)
        adjacent = ja == jb or m.parents[ja] == jb or m.parents[jb] == ja
        assert adjacent or frozenset((a, b)) in checked, (a, b)
    # the pairs an independent check found colliding in planned paths are checked
    for pair in (("forearm_link", "wrist_2_link"), ("forearm_link", "wrist_3_link")):
        assert frozenset(pair) in checked
    assert frozenset((GRIPPER_LINK, "wrist_1_link")) in checked


def _folded_wrist_contact(system: CoupledSystem) -> np.ndarray:
    """A manifold state whose forearm and wrist_3 meshes touch (found by sampling arm poses)."""
    m = system.model
    gm = pin.GeometryModel()
    for obj in m.geom_model.geometryObjects:
        gm.addGeometryObject(obj)
    ids = {v: k for k, v in m.owners.items()}
    gm.addCollisionPair(pin.CollisionPair(ids[FOLDED[0]], ids[FOLDED[1]]))
    gd = pin.GeometryData(gm)
    rng = np.random.default_rng(4)  # finds one within ~600 draws
    proj = system.projector("analytic")
    for _ in range(20000):
        seed = rng.uniform(m.x_lower, m.x_upper)
        r = proj.project(seed)
        if not r.success:
            continue
        pin.computeCollisions(m.model, m.data, gm, gd, m.q_from_x(r.x), True)
        if not gd.collisionResults[0].isCollision():
            continue
        others = np.setdiff1d(np.arange(len(m.pairs)), m.audited_pairs)
        if m.distances(r.x, others).min() > 0.01:  # no pair checked before the audit is near
            return r.x
    raise AssertionError("no folded-wrist contact found")


def test_a_folded_wrist_is_a_collision(supine):
    x = _folded_wrist_contact(supine)
    v = supine.is_valid(x)
    assert not v.valid and v.reason == "collision", v


def test_touching_within_the_margin_is_a_collision(seated):
    """Bisect between a free and a colliding state of the arm against the seat until the nearest
    distance is inside the scene's collision margin: that state collides."""
    m = seated.model
    margin = seated.scene.tolerances.collision_margin_m
    assert margin > 0.0
    free = seated.rest_state()
    assert m.first_collision(free) is None
    rng = np.random.default_rng(1)
    hit = next(
        y
        for y in (rng.uniform(m.x_lower, m.x_upper) for _ in range(500))
        if m.first_collision(y) is not None
    )
    lo, hi = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        d, _ = m.min_distance(free + mid * (hit - free))
        if d > 0.5 * margin:
            lo = mid
        else:
            hi = mid
    x = free + lo * (hit - free)
    d, pair = m.min_distance(x)
    assert 0.0 < d <= margin, d
    assert m.first_collision(x) is not None, (d, pair)
