"""The wiper's motions over the skin at one arm pose: strokes along the limb, with approach and
retreat, from its rest and back.

The targets of one segment that share a direction around it (the same point of every ring)
lie on a line along the limb; the reachable ones still to wipe, in runs of neighbouring rings,
are a **stroke**: the pad's face slides along that line, its z axis into the skin, its length
across the limb, along it, or turned as the reach found each target (the first that works), at
most `STEP_M` between waypoints; a run that does not work is halved, down to one target. Each
stroke starts with an approach from `STANDOFF_M` out along the normal (or farther, up to
`MAX_STANDOFF_M`, until a free move may reach it: clear of everything by the wiper's clearance)
and ends with a retreat as far, at most `STEP_M` per waypoint too; its IK starts from the reach's
pose on its first target and runs out from the skin. Between strokes, and from and back to the
rest, the wiper makes free moves (`planners.bathing.transfer`), at most `JOINT_STEP_RAD` per
waypoint. Every waypoint is checked: the pad on the skin only at a stroke's waypoints, nothing
else within the wiper's clearance of anything (`toolkit.bathing.WiperModel.collisions`). A
stroke that cannot be solved or joined is left out, with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.bathing.transfer import free_move
from toolkit import ArgumentError
from toolkit.bathing import Reach, SkinTargets, WiperModel, targets_in_world
from toolkit.bathing.wiper import SceneAt, pad_frame
from toolkit.model import CoupledModel

STEP_M = 0.01  # the pad's largest move between a stroke's waypoints [m]
STANDOFF_M = 0.04  # approach and retreat: the pad this far out along the skin's normal [m]
MAX_STANDOFF_M = 0.1  # ... or farther, to where a free move may start and end [m]
JOINT_STEP_RAD = 0.05  # the wiper's largest joint move between transfer waypoints [rad]
MAX_STROKE_JUMP_RAD = 0.2  # a stroke whose IK jumps more between waypoints is left out [rad]


@dataclass(frozen=True)
class Stroke:
    """One pass of the pad along the limb.

    Attributes:
        targets: The targets it wipes, in order (indices into the `SkinTargets`).
        q: The wiper's waypoints from the approach to the retreat (M, 6) [rad].
        contact: Per waypoint, whether the pad is on the skin (M,).
        pad_m: The pad face's centre per waypoint in the world (M, 3) [m].
    """

    targets: np.ndarray
    q: np.ndarray
    contact: np.ndarray
    pad_m: np.ndarray


@dataclass(frozen=True)
class WipingPlan:
    """The wiper's motion at one arm pose.

    Attributes:
        path: Its waypoints from the rest through every stroke back to the rest (K, 6) [rad].
        contact: Per waypoint, whether the pad is on the skin (K,).
        strokes: The strokes, in the order wiped.
        wiped: Per target, whether a stroke's pad passes within the wiping radius of it (N,).
        left_out: Targets that were reachable but whose stroke was left out, with the reason.
        reason: ``""``, or why no motion at all was planned (the wiper's rest collides).
        stroke_of: Per waypoint, the stroke it belongs to (from its approach's first waypoint
            to its retreat's last), -1 on a free move (K,); default: none.
    """

    path: np.ndarray
    contact: np.ndarray
    strokes: tuple[Stroke, ...]
    wiped: np.ndarray
    left_out: tuple[tuple[int, str], ...]
    reason: str = ""
    stroke_of: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.stroke_of is None:
            object.__setattr__(self, "stroke_of", np.full(len(self.path), -1))


def _runs(indices: list[int], rings: np.ndarray) -> list[list[int]]:
    """``indices`` (sorted by ring) cut where neighbouring rings are not next to each other."""
    out: list[list[int]] = []
    for i in indices:
        if out and rings[i] == rings[out[-1][-1]] + 1:
            out[-1].append(i)
        else:
            out.append([i])
    return out


def _stroke_lines(targets: SkinTargets, todo: np.ndarray) -> list[list[int]]:
    """Runs of targets to wipe along the limb: same link, same direction around it."""
    local = targets.positions_link_m
    theta = np.round(np.arctan2(targets.normals_link[:, 1], targets.normals_link[:, 0]), 6)
    lines = []
    for link in dict.fromkeys(targets.links):
        on = np.array([name == link for name in targets.links])
        # rings numbered by their place along the segment, so that the two either side of the
        # cuff's band (left out) are not neighbours: a stroke never slides over the cuff
        z0 = local[on, 2].max()
        rings = np.rint((z0 - local[:, 2]) / targets.spacing_m).astype(int)
        for t in np.unique(theta[on]):
            idx = np.flatnonzero(on & todo & (theta == t))
            idx = idx[np.argsort(rings[idx])]
            lines += _runs(list(idx), rings)
    return lines


def _stroke(
    wiper: WiperModel,
    scene: SceneAt,
    points_m: np.ndarray,
    normal: np.ndarray,
    axis: np.ndarray,
    seed: np.ndarray,
    rolls: list[np.ndarray],
    link: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | str:
    """Waypoints (M, 6), contact flags and pad centres of a stroke over ``points_m`` (on one line
    of the skin along the limb's ``axis``, in order), or why there is none: the pad's x axis
    across the limb, along it, or along one of ``rolls`` (directions in the world), the first
    whose waypoints are all solved and free. Its approach and retreat are the shortest, from
    `STANDOFF_M` out to `MAX_STANDOFF_M`, whose outer end a free move may reach (clear of
    everything by the wiper's clearance)."""
    ends = points_m[[0, -1]]
    line = ends[0] + np.linspace(0.0, 1.0, _steps(ends) + 1)[:, None] * (ends[1] - ends[0])
    out = STEP_M * np.arange(1, int(np.ceil(MAX_STANDOFF_M / STEP_M)) + 1)[:, None] * normal
    least = int(np.ceil(STANDOFF_M / STEP_M - 1e-9))
    across = np.cross(normal, axis)
    why = "no IK along the stroke"
    for direction in (across, -across, axis, -axis, *rolls):
        on = _chain(wiper, line, normal, direction, seed)
        if len(on) < len(line):
            continue
        hit = next(
            (h for qi in on for h in wiper.collisions(qi, scene, first=True, skin=link)), None
        )
        if hit is not None:
            why = f"{hit.part} / {hit.other}"
            continue
        legs = []
        for q0, p0 in ((on[0], line[0]), (on[-1], line[-1])):
            leg = _leg(wiper, scene, p0 + out, normal, direction, q0, least, link)
            if isinstance(leg, str):
                why = leg
                break
            legs.append(leg)
        if len(legs) < 2:
            continue
        (q_in, p_in), (q_out, p_out) = legs
        q = np.vstack([q_in[::-1], on, q_out])
        pads = np.vstack([p_in[::-1], line, p_out])
        contact = np.r_[
            np.zeros(len(q_in), bool), np.ones(len(on), bool), np.zeros(len(q_out), bool)
        ]
        return q, contact, pads
    return why


def _chain(wiper, pads, normal, direction, seed) -> list[np.ndarray]:
    """IK along ``pads`` from ``seed``, each waypoint's branch nearest the one before; it stops
    at the first waypoint out of reach or one that jumps more than `MAX_STROKE_JUMP_RAD`."""
    q, prev = [], seed
    for p in pads:
        sol = wiper.ik.nearest(pad_frame(p, normal, direction), prev)
        if sol is None or (q and sol.distance_rad > MAX_STROKE_JUMP_RAD):
            break
        q.append(sol.q)
        prev = sol.q
    return q


def _leg(wiper, scene, pads, normal, direction, q0, least, link):
    """An approach (or retreat) out from the skin along ``pads`` (from the skin outward), from
    the stroke's end pose ``q0``: its waypoints and pad centres up to the first, at ``least``
    steps or more, that is clear for a free move; or why there is none."""
    q = _chain(wiper, pads, normal, direction, q0)
    for k, qk in enumerate(q):
        hit = wiper.collisions(qk, scene, first=True, skin=False, near_skin=link)
        if hit:
            return f"{hit[0].part} / {hit[0].other}"
        if k + 1 >= least and not wiper.collisions(qk, scene, first=True, skin=False):
            return np.array(q[: k + 1]), pads[: k + 1]
    return "no approach clear for a free move"


def _steps(ends: np.ndarray) -> int:
    """Waypoints between a stroke's two ends, at most `STEP_M` apart."""
    return max(1, int(np.ceil(float(np.linalg.norm(ends[1] - ends[0])) / STEP_M)))


def plan_wiping(
    wiper: WiperModel,
    model: CoupledModel,
    x: np.ndarray,
    targets: SkinTargets,
    reach: Reach,
    remaining: np.ndarray,
    wiped_within_m: float,
    rng: np.random.Generator,
) -> WipingPlan:
    """The wiper's strokes over the targets still to wipe (``remaining``, (N,) bool) that it
    reaches (``reach``, at the holder-and-arm state ``x``), from its rest and back; ``rng``
    draws the free moves' searches (`planners.bathing.transfer`)."""
    n = len(targets)
    remaining = targets.mask(remaining, "remaining")
    if reach.reachable.shape != (n,):
        raise ArgumentError("reach", f"a reach over {len(reach.reachable)} targets, not {n}")
    scene = wiper.scene_at(model, x)
    positions, normals = targets_in_world(model, x, targets)
    rest = wiper.rest.copy()
    hit = wiper.collisions(rest, scene, first=True, skin=False)
    if hit:
        why = f"the wiper's rest collides: {hit[0].part} / {hit[0].other}"
        none = np.zeros(n, dtype=bool)
        return WipingPlan(rest[None], np.zeros(1, bool), (), none, (), why)
    axes = {  # each segment's direction in the world (its link's z axis; forward kinematics at x)
        link: model.data.oMf[model.model.getFrameId(link)].rotation[:, 2].copy()
        for link in set(targets.links)
    }
    todo = remaining & reach.reachable
    path, contact, stroke_of = [rest], [False], [-1]
    strokes: list[Stroke] = []
    left_out: list[tuple[int, str]] = []
    starts: list[int] = []  # the path's length before each stroke's move into it
    queue = _stroke_lines(targets, todo)
    while queue:
        line = queue.pop(0)
        axis = axes[targets.links[line[0]]]
        rolls = [wiper.pad_pose(reach.q[i]).rotation[:, 0] for i in line]
        seed = reach.q[line[0]]  # a free pose on its first target: the stroke's branch
        link = targets.links[line[0]]  # the pad on this segment's skin, no other's
        made = _stroke(wiper, scene, positions[line], normals[line[0]], axis, seed, rolls, link)
        if isinstance(made, str):
            if len(line) > 1:  # shorter strokes, down to one target each (the reach's own pose)
                half = len(line) // 2
                queue[:0] = [line[:half], line[half:]]
            else:
                left_out.append((line[0], made))
            continue
        q, c, pads = made
        into = free_move(wiper, scene, path[-1], q[0], rng, JOINT_STEP_RAD)
        if into is None:
            left_out += [(i, "no free move to its approach") for i in line]
            continue
        starts.append(len(path))
        path += list(into) + list(q[1:])
        contact += [False] * len(into) + list(c[1:])
        # the move's last waypoint is the stroke's first
        stroke_of += [-1] * (len(into) - 1) + [len(strokes)] * len(q)
        strokes.append(Stroke(np.array(line), q, c, pads))
    home = free_move(wiper, scene, path[-1], rest, rng, JOINT_STEP_RAD)
    while home is None and strokes:  # no way back from the last stroke: it is left out
        dropped = strokes.pop()
        left_out += [(int(i), "no free move back to the rest") for i in dropped.targets]
        cut = starts.pop()
        path, contact, stroke_of = path[:cut], contact[:cut], stroke_of[:cut]
        home = free_move(wiper, scene, path[-1], rest, rng, JOINT_STEP_RAD)
    if home is not None:
        path += list(home)
        contact += [False] * len(home)
        stroke_of += [-1] * len(home)
    wiped = np.zeros(len(targets), dtype=bool)
    for s in strokes:
        pads = s.pad_m[s.contact]
        d = np.linalg.norm(positions[:, None, :] - pads[None, :, :], axis=2).min(axis=1)
        wiped |= d <= wiped_within_m
    return WipingPlan(
        np.array(path), np.array(contact), tuple(strokes), wiped, tuple(left_out), "",
        np.array(stroke_of),
    )  # fmt: skip
