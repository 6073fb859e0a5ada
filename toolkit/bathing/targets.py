"""Points on the arm's skin to be wiped: rings around the upper-arm and forearm capsules.

Each segment's capsule (`toolkit.human_arm.arm_capsules`) carries rings along its cylinder,
``spacing_m`` apart and centred on it, each of as many points as its circumference holds at
``spacing_m`` (at least three). The forearm's rings within ``cuff_half_width_m`` of the grasp
point lie under the holder's cuff and are left out (counted in `SkinTargets.under_cuff`). The
hemispherical caps (the shoulder, the elbow, the wrist) carry none. Where the skin touches the
bed or the body depends on the arm's pose: at a pose, `targets_in_world` gives every target's
place and outward normal, and what the wiper can reach is decided there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolkit.bathing.task import TargetSpec
from toolkit.errors import ArgumentError
from toolkit.human_arm import HUMAN_FOREARM_LINK, arm_capsules
from toolkit.model import CoupledModel
from toolkit.scene import Scene

REGIONS = ("upper_arm", "forearm")


@dataclass(frozen=True)
class SkinTargets:
    """The targets of one arm, in their links' frames.

    Attributes:
        links: The link each target is on, per target (N).
        regions: ``upper_arm`` or ``forearm``, per target (N).
        positions_link_m: Each target on the skin in its link's frame (N, 3) [m].
        normals_link: The skin's outward unit normal there, in the link's frame (N, 3).
        under_cuff: Targets left out under the cuff.
        spacing_m: The spacing they were laid out at [m].
    """

    links: tuple[str, ...]
    regions: tuple[str, ...]
    positions_link_m: np.ndarray
    normals_link: np.ndarray
    under_cuff: int
    spacing_m: float

    def __len__(self) -> int:
        return len(self.links)

    def count(self, region: str) -> int:
        """How many targets lie on ``region``."""
        return sum(r == region for r in self.regions)

    def mask(self, values: object, argument: str) -> np.ndarray:
        """``values`` as a mask over the targets ((N,) booleans).

        Raises:
            ArgumentError: anything else (named ``argument``).
        """
        mask = np.asarray(values)
        if mask.shape != (len(self),) or mask.dtype != bool:
            raise ArgumentError(argument, f"expected ({len(self)},) booleans")
        return mask


def _ring_offsets_m(length_m: float, spacing_m: float) -> np.ndarray:
    """Ring positions along a cylinder of ``length_m``, ``spacing_m`` apart, centred on it [m]."""
    n = math.floor(length_m / spacing_m + 1e-9) + 1
    return 0.5 * (length_m - (n - 1) * spacing_m) + spacing_m * np.arange(n)


def skin_targets(scene: Scene, spec: TargetSpec) -> SkinTargets:
    """The targets on the arm of ``scene``, laid out as ``spec`` says."""
    links: list[str] = []
    regions: list[str] = []
    positions: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    under_cuff = 0
    grasp_z_m = -scene.grasp.distance_from_elbow_m
    for region, cap in zip(REGIONS, arm_capsules(scene.human), strict=True):
        per_ring = max(3, round(2.0 * math.pi * cap.radius_m / spec.spacing_m))
        theta = 2.0 * math.pi * np.arange(per_ring) / per_ring
        ring_normals = np.stack([np.cos(theta), np.sin(theta), np.zeros(per_ring)], axis=1)
        for offset in _ring_offsets_m(cap.length_m, spec.spacing_m):
            z = -(cap.start_m + offset)  # segments point along -z of their link frames
            if cap.link == HUMAN_FOREARM_LINK and abs(z - grasp_z_m) <= spec.cuff_half_width_m:
                under_cuff += per_ring
                continue
            positions.append(cap.radius_m * ring_normals + np.array([0.0, 0.0, z]))
            normals.append(ring_normals)
            links += [cap.link] * per_ring
            regions += [region] * per_ring
    return SkinTargets(
        links=tuple(links),
        regions=tuple(regions),
        positions_link_m=np.vstack(positions),
        normals_link=np.vstack(normals),
        under_cuff=under_cuff,
        spacing_m=spec.spacing_m,
    )


def targets_in_world(
    model: CoupledModel, x: np.ndarray, targets: SkinTargets
) -> tuple[np.ndarray, np.ndarray]:
    """Every target's place (N, 3) [m] and outward normal (N, 3) in the world at state ``x``.

    Raises:
        StateError: ``x`` is not 10 finite numbers inside the limits.
    """
    model.forward(model.check_state(x))
    positions = np.empty_like(targets.positions_link_m)
    normals = np.empty_like(targets.normals_link)
    for link in set(targets.links):
        mask = np.array([name == link for name in targets.links])
        placement = model.data.oMf[model.model.getFrameId(link)]
        R, p = placement.rotation, placement.translation
        positions[mask] = targets.positions_link_m[mask] @ R.T + p
        normals[mask] = targets.normals_link[mask] @ R.T
    return positions, normals
