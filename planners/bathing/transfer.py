"""The wiper's free moves between its rest and its strokes: a straight joint-space line where
that is free, else the base turned first or last (two lines), else RRT-Connect in its six
joints, shortcut.

Every waypoint of a move is at most ``step_rad`` from the one before (any joint) and touches
nothing (`toolkit.bathing.WiperModel.collisions` without the pad's allowance on the skin). The
search samples the box spanned by the two ends widened by `WIDEN_RAD` (within the joint limits)
and gives up after `MAX_SAMPLES` samples.
"""

from __future__ import annotations

import itertools

import numpy as np

from toolkit.bathing import WiperModel
from toolkit.bathing.wiper import SceneAt

WIDEN_RAD = 3.0  # the sampled box: the ends' box widened by this on every joint [rad]
MAX_SAMPLES = 1000  # samples before a move counts as not found
SHORTCUTS = 40  # random shortcut attempts on a found move


def _free(wiper: WiperModel, scene: SceneAt, q: np.ndarray) -> bool:
    return not wiper.collisions(q, scene, first=True, skin=False)


def _line(a: np.ndarray, b: np.ndarray, step_rad: float) -> np.ndarray:
    """The straight joint-space line from ``a`` to ``b`` (without ``a``), at most ``step_rad``
    per waypoint."""
    n = max(1, int(np.ceil(np.abs(b - a).max() / step_rad)))
    return a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a)


def _line_free(wiper, scene, a, b, step_rad) -> bool:
    line = _line(a, b, step_rad)[:-1]
    return wiper.leading_free(line, scene) == len(line)


def _extend(wiper, scene, tree, parents, target, step_rad) -> int | None:
    """Grow ``tree`` from its node nearest ``target`` toward it, step by step while free; the
    index of the last node added (None if none was)."""
    nodes = np.array(tree)
    k = int(np.argmin(np.abs(nodes - target).max(axis=1)))
    last = None
    line = _line(nodes[k], target, step_rad)
    for q in line[: wiper.leading_free(line, scene)]:
        tree.append(q)
        parents.append(k if last is None else last)
        last = len(tree) - 1
    return last


def _branch(tree, parents, k) -> list[np.ndarray]:
    out = []
    while k is not None:
        out.append(tree[k])
        k = parents[k]
    return out[::-1]


def free_move(
    wiper: WiperModel,
    scene: SceneAt,
    a: np.ndarray,
    b: np.ndarray,
    rng: np.random.Generator,
    step_rad: float,
) -> np.ndarray | None:
    """A free move from ``a`` to ``b`` (6 each, both free) as waypoints after ``a`` ending at
    ``b`` (M, 6) [rad], or None where none was found."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if _line_free(wiper, scene, a, b, step_rad):
        return _line(a, b, step_rad)
    for via in _vias(a, b):  # the base turned first, or last: two straight lines
        free = _free(wiper, scene, via) and _line_free(wiper, scene, a, via, step_rad)
        if free and _line_free(wiper, scene, via, b, step_rad):
            return np.vstack([_line(a, via, step_rad), _line(via, b, step_rad)])
    lo = np.maximum(np.minimum(a, b) - WIDEN_RAD, wiper.lower)
    hi = np.minimum(np.maximum(a, b) + WIDEN_RAD, wiper.upper)
    trees = ([a], [b])
    parents: tuple[list, list] = ([None], [None])
    for i in range(MAX_SAMPLES):
        grow, other = (0, 1) if i % 2 == 0 else (1, 0)
        k = _extend(wiper, scene, trees[grow], parents[grow], rng.uniform(lo, hi), step_rad)
        if k is None:
            continue
        j = _extend(wiper, scene, trees[other], parents[other], trees[grow][k], step_rad)
        if j is not None and np.abs(trees[other][j] - trees[grow][k]).max() < 1e-12:
            first = _branch(trees[grow], parents[grow], k)
            second = _branch(trees[other], parents[other], j)[::-1][1:]
            way = first + second if grow == 0 else (first + second)[::-1]
            way = _shortcut(wiper, scene, way, rng, step_rad)
            return np.vstack([_line(p, q, step_rad) for p, q in itertools.pairwise(way)])
    return None


def _vias(a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
    """Waypoints that split a move into the base's turn and the rest of the arm's motion (a
    folded arm turned about the base clears most of what the straight line hits)."""
    first, last = b.copy(), a.copy()
    first[1:] = a[1:]  # turn the base to where it ends, then move the rest
    last[1:] = b[1:]  # move the rest, then turn the base
    return [first, last]


def _shortcut(wiper, scene, way: list[np.ndarray], rng, step_rad) -> list[np.ndarray]:
    """``way`` with random pairs of its waypoints joined straight where that is free."""
    for _ in range(SHORTCUTS):
        if len(way) < 3:
            break
        i, j = sorted(rng.choice(len(way), size=2, replace=False))
        if j - i > 1 and _line_free(wiper, scene, way[i], way[j], step_rad):
            way = way[: i + 1] + way[j:]
    return way
