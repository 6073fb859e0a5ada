"""Which skin targets the wiper can put its pad on, with the arm at one pose.

For each target (`toolkit.bathing.targets`) at the holder-and-arm state ``x``: the pad's face on
the target, its z axis along the skin's inward normal, at `ROLLS` rolls about it, each roll's
in-limit IK branch nearest the wiper's seed (`WiperModel.poses_on`), nearest first; the first
pose clear of everything by the wiper's clearance, but for the skin of the target's segment
under the pad (and the plate, the pad's thickness off it), is the target's. A target the bed or
the body lies against at that pose is unreachable there (the pad would be inside them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolkit.bathing.targets import SkinTargets, targets_in_world
from toolkit.bathing.wiper import WiperModel
from toolkit.model import CoupledModel

ROLLS = 8  # rolls of the pad about the skin's normal tried per target


@dataclass(frozen=True)
class Reach:
    """The wiper's reach over the targets at one state of the holder and the arm.

    Attributes:
        reachable: Per target, whether a collision-free pad pose on it exists (N,).
        q: The wiper's joint angles on each reachable target (N, 6) [rad]; NaN elsewhere.
        reasons: Per target, ``""`` or why not: ``no IK`` (no roll in reach within the
            limits), or the first collision of the nearest pose (``part / object``).
        positions_m: The targets in the world at that state (N, 3) [m].
    """

    reachable: np.ndarray
    q: np.ndarray
    reasons: tuple[str, ...]
    positions_m: np.ndarray

    @property
    def count(self) -> int:
        """How many targets are reachable."""
        return int(self.reachable.sum())


def reach_targets(
    wiper: WiperModel,
    model: CoupledModel,
    x: np.ndarray,
    targets: SkinTargets,
    only: np.ndarray | None = None,
    rolls: int = ROLLS,
) -> Reach:
    """The wiper's `Reach` over ``targets`` (or those ``only`` marks, (N,) bool) with the holder
    and the arm at state ``x`` (10) of ``model``.

    Raises:
        StateError: ``x`` is not 10 finite numbers inside the limits.
        ArgumentError: ``only`` is not (N,) booleans.
    """
    positions, normals = targets_in_world(model, x, targets)
    n = len(targets)
    ask = np.ones(n, dtype=bool) if only is None else targets.mask(only, "only")
    reachable = np.zeros(n, dtype=bool)
    q = np.full((n, 6), np.nan)
    reasons = [""] * n
    scene = wiper.scene_at(model, x)
    asked = np.flatnonzero(ask)
    poses = wiper.poses_on_each(positions[asked], normals[asked], rolls, wiper.rest)
    links = [targets.links[i] for i in asked]
    groups = [(np.array(p).reshape(-1, 6), link) for p, link in zip(poses, links, strict=True)]
    for i, p, (free, hits) in zip(asked, poses, wiper.first_free_each(groups, scene), strict=True):
        if not p:
            reasons[i] = "no IK"
        elif free >= 0:
            reachable[i], q[i] = True, p[free]
        else:
            reasons[i] = f"{hits[0].part} / {hits[0].other}"
    for i in np.flatnonzero(~ask):
        reasons[i] = "not asked"
    return Reach(reachable, q, tuple(reasons), positions)
