"""Cheap pair distances for the ``fast`` checker features: capsule segments and exact tables.

Computed in float32 from the joint frames of `TorchKinematics.frames`, with a few tensor ops
over all pairs at once (no per-pair Python loop):

- *capsule* columns, over the collision set's capsule model (`Body.capsules`: bounding capsules
  of the meshes, the exact round shapes): two capsule bodies, the smallest distance of their
  capsules' segments minus both radii; a capsule body against a box obstacle, the box's signed
  distance at the ends and the middle of each capsule's segment minus its radius (three samples:
  a feature, not a bound). Zero-length segments (spheres) are lengthened by `POINT_SEGMENT_M`.
- *table* columns, for robot self-pairs whose relative pose depends on at most two joints (the
  pairs whose capsules overlap on almost every state, so the capsule model says little): coal's
  distance (`toolkit.geometry.pair_table.tabulate`) on a periodic grid of those joints' angles,
  interpolated bilinearly (exact at the grid points; in between, a feature).

Everything is in buffers, so the module reloads from a checkpoint's state dict alone
(`FastDistances.from_state_dict`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from toolkit.geometry.pair_table import table_columns, tabulate, two_joint_pair

if TYPE_CHECKING:
    from toolkit.model import CoupledModel

POINT_SEGMENT_M = 1e-5  # length given to zero-length segments (spheres) [m]
TABLE_GRID = 64  # grid points per joint of the exact tables (over [-pi, pi), periodic)


def _pad(rows: list[list[int]]) -> torch.Tensor:
    """Index lists (R, <= W) padded to (R, W) by repeating each list's first entry."""
    w = max((len(r) for r in rows), default=1)
    return torch.tensor([r + [r[0]] * (w - len(r)) for r in rows], dtype=torch.int64).reshape(
        len(rows), w
    )


def _dot(u: tuple[torch.Tensor, ...], v: tuple[torch.Tensor, ...]) -> torch.Tensor:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _segment_distance(
    p1: torch.Tensor, q1: torch.Tensor, p2: torch.Tensor, q2: torch.Tensor
) -> torch.Tensor:
    """Distances (...) between segments p1-q1 and p2-q2, given as (3, ...) components
    (Ericson 5.1.9, segments of nonzero length; clamped line parameters, so never below the
    true distance by more than rounding)."""
    d1, d2, r = tuple(q1 - p1), tuple(q2 - p2), tuple(p1 - p2)
    a, e, b = _dot(d1, d1), _dot(d2, d2), _dot(d1, d2)
    c, f = _dot(d1, r), _dot(d2, r)
    denom = (a * e - b * b).clamp_min(1e-20)
    s = ((b * f - c * e) / denom).clamp(0.0, 1.0)
    # the nearest t to that s, then the nearest s to that t (where Ericson re-clamps s only
    # when t was clamped, this step leaves s unchanged otherwise: both solve a s - b t + c = 0)
    t = ((b * s + f) / e).clamp(0.0, 1.0)
    s = ((b * t - c) / a).clamp(0.0, 1.0)
    gap2 = _dot(r, r) + s * s * a + t * t * e + 2.0 * (s * c - t * f - s * t * b)
    return gap2.clamp_min(1e-20).sqrt()


def _min_over(t: torch.Tensor) -> torch.Tensor:
    """The minimum (R, N) over the middle axis of ``t`` (R, W, N), by ``W - 1`` elementwise
    minima (a reduction over a short middle axis runs several times slower)."""
    out = t[:, 0]
    for k in range(1, t.shape[1]):
        out = torch.minimum(out, t[:, k])
    return out


class FastDistances(nn.Module):
    """Feature distances (P, N) [m] of chosen collision pairs (see the module docstring).

    Build with `from_model`; reload with `from_state_dict`. Columns: the segment pairs, then the
    box pairs, then the tables (``pair_index`` says which collision pair each column is).
    """

    BUFFERS: tuple[str, ...] = (
        "seg_a",  # (S, 3) segment ends in their joint's frame [m]
        "seg_b",  # (S, 3)
        "seg_joint",  # (S,) Pinocchio joint id
        "seg_radius",  # (S,) [m]
        "ss_a",  # (Rs, W) segment-pair columns: first body's segments (padded by repetition)
        "ss_b",  # (Rs, W) ... and the second's
        "sb_seg",  # (Rb, V) box columns: the capsule body's segments (padded)
        "sb_box",  # (Rb,) ... and the box (index into box_world)
        "box_world",  # (B, 4, 4) world -> box frame
        "box_half",  # (B, 3) half sides [m]
        "tab_values",  # (T, G, G) coal distances on the grid [m]
        "tab_column",  # (T, 2) state columns of the two joints
        "pair_index",  # (P,) collision pair of each column
    )

    def __init__(self, tensors: dict[str, torch.Tensor]) -> None:
        super().__init__()
        missing = [n for n in self.BUFFERS if n not in tensors]
        if missing:
            raise ValueError(f"fast distance features lack {missing}")
        for name in self.BUFFERS:
            self.register_buffer(name, torch.as_tensor(tensors[name]).clone())
        self.pairs = len(self.pair_index)
        if len(self.ss_a) + len(self.sb_box) + len(self.tab_values) != self.pairs:
            raise ValueError("fast distance features: column counts do not add up")
        self._moving = torch.nonzero(self.seg_joint != 0).flatten()
        self.end_count = 6 * len(self._moving)
        self._grid = int(self.tab_values.shape[-1]) if len(self.tab_values) else 1
        # the box columns' points: a row per (box, segment, point) facing each other (the
        # points: the segment's ends and middle, rows of [A, middle, B]), its box's transform
        # and size, and per column its rows
        S = len(self.seg_a)
        rows: dict[tuple[int, int], int] = {}
        for c in range(len(self.sb_box)):
            for sg in self.sb_seg[c].tolist():
                for point in range(3):
                    rows.setdefault((int(self.sb_box[c]), point * S + sg), len(rows))
        self._sb_points = torch.tensor([p for _, p in rows], dtype=torch.int64)
        self._sb_columns = torch.tensor(
            [
                [
                    rows[int(self.sb_box[c]), point * S + sg]
                    for sg in self.sb_seg[c].tolist()
                    for point in range(3)
                ]
                for c in range(len(self.sb_box))
            ],
            dtype=torch.int64,
        ).reshape(len(self.sb_box), 3 * self.sb_seg.shape[1])
        box = torch.tensor([b for b, _ in rows], dtype=torch.int64)
        frame = self.box_world[box][:, :3]  # (Q, 3, 4)
        self._sb_aligned = bool(torch.equal(frame[:, :, :3], torch.eye(3).expand(len(box), 3, 3)))
        self._sb_frame = frame.permute(1, 2, 0)[..., None]  # (3, 4, Q, 1)
        self._sb_half = self.box_half[box].T[..., None]  # (3, Q, 1)
        self._sb_radius = self.seg_radius[self._sb_points % S][:, None]  # (Q, 1)

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor], prefix: str) -> FastDistances:
        """Rebuild from a state dict whose buffers are under ``prefix`` (e.g. ``"distances."``)."""
        return cls({n: state[prefix + n] for n in cls.BUFFERS if prefix + n in state})

    @classmethod
    def from_model(
        cls,
        model: CoupledModel,
        pairs: Sequence[int],
        grid: int | None = None,
        tables: bool = False,
    ) -> FastDistances:
        """The feature distances of collision pairs ``pairs`` of ``model``'s collision set (and
        with ``tables``, of every pair a table can hold besides); tables of ``grid`` points per
        joint (default `TABLE_GRID`)."""
        grid = TABLE_GRID if grid is None else grid
        if grid < 2:
            raise ValueError(f"grid must be >= 2, got {grid}")
        cs = model.collision_set
        chosen = {int(p) for p in pairs}
        if tables:
            chosen |= {k for k in range(len(cs.pairs)) if cls._tabulated(model, k)}
        segs: list[tuple[np.ndarray, np.ndarray, int, float]] = []
        seg_of: dict[int, list[int]] = {}
        for k, body in enumerate(cs.bodies):
            if body.capsules:
                seg_of[k] = list(range(len(segs), len(segs) + len(body.capsules)))
                for a, b, r in body.capsules:
                    b = (
                        b
                        if np.linalg.norm(b - a) > POINT_SEGMENT_M
                        else a + np.array([POINT_SEGMENT_M, 0.0, 0.0])
                    )
                    segs.append((a, b, body.joint, r))
        boxes = [k for k, b in enumerate(cs.bodies) if b.shape == "box"]
        ss, sb, tab = [], [], []
        for k in sorted(chosen):
            spec = cs.pairs[k]
            first, second = cs.bodies[spec.first], cs.bodies[spec.second]
            if cls._tabulated(model, k):
                tab.append((k, table_columns(model, k)))
                continue
            if "box" in (first.shape, second.shape):
                box, other = (
                    (spec.first, spec.second) if first.shape == "box" else (spec.second, spec.first)
                )
                if cs.bodies[box].joint != 0 or other not in seg_of:
                    raise ValueError(
                        f"pair {cs.names(spec)}: a box must be fixed and face capsules"
                    )
                sb.append((k, seg_of[other], boxes.index(box)))
            else:
                ss.append((k, seg_of[spec.first], seg_of[spec.second]))
        items_a = [[i for i in a for _ in b] for _, a, b in ss]
        items_b = [[j for _ in a for j in b] for _, a, b in ss]
        world = [np.linalg.inv(cs.bodies[k].placement) for k in boxes]
        f32 = torch.float32
        angles = -math.pi + 2.0 * math.pi * np.arange(grid) / grid
        grids = [tabulate(model, k, angles) for k, _ in tqdm(tab, desc="tables", leave=False)]
        return cls(
            {
                "seg_a": torch.tensor(np.array([s[0] for s in segs]), dtype=f32).reshape(-1, 3),
                "seg_b": torch.tensor(np.array([s[1] for s in segs]), dtype=f32).reshape(-1, 3),
                "seg_joint": torch.tensor([s[2] for s in segs], dtype=torch.int64),
                "seg_radius": torch.tensor([s[3] for s in segs], dtype=f32),
                "ss_a": _pad(items_a),
                "ss_b": _pad(items_b),
                "sb_seg": _pad([s for _, s, _ in sb]),
                "sb_box": torch.tensor([b for *_, b in sb], dtype=torch.int64),
                "box_world": torch.tensor(np.array(world), dtype=f32).reshape(-1, 4, 4),
                "box_half": torch.tensor(
                    np.array([cs.bodies[k].size for k in boxes]), dtype=f32
                ).reshape(-1, 3),
                "tab_values": torch.tensor(np.array(grids), dtype=f32).reshape(
                    len(tab), grid, grid
                ),
                "tab_column": torch.tensor(
                    [columns for _, columns in tab], dtype=torch.int64
                ).reshape(len(tab), 2),
                "pair_index": torch.tensor(
                    [c[0] for c in ss] + [c[0] for c in sb] + [c[0] for c in tab],
                    dtype=torch.int64,
                ),
            }
        )

    @staticmethod
    def _tabulated(model: CoupledModel, pair: int) -> bool:
        """Whether ``pair`` gets a table: two robot bodies two joints apart on one chain."""
        cs = model.collision_set
        spec = cs.pairs[pair]
        if cs.bodies[spec.first].obstacle or cs.bodies[spec.second].obstacle:
            return False
        return two_joint_pair(model, pair)

    def forward(
        self, x: torch.Tensor, rot: torch.Tensor, pos: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Feature distances (P, N) [m] of states ``x`` (N, 10) [rad] with the joint frames
        ``rot`` (3, 3, J + 1, N), ``pos`` (3, J + 1, N) of `TorchKinematics.frames`, and the
        world positions (`end_count`, N) [m] of the moving segments' ends (components first)."""
        dt = rot.dtype
        # segment ends in the world, as components (3, S, N): gathers of segments copy rows
        Rt, pt = rot.index_select(2, self.seg_joint), pos.index_select(1, self.seg_joint)
        a, b = self.seg_a.to(dt).T[..., None], self.seg_b.to(dt).T[..., None]  # (3, S, 1)
        A = torch.stack(
            [Rt[i, 0] * a[0] + Rt[i, 1] * a[1] + Rt[i, 2] * a[2] + pt[i] for i in range(3)]
        )
        B = torch.stack(
            [Rt[i, 0] * b[0] + Rt[i, 1] * b[1] + Rt[i, 2] * b[2] + pt[i] for i in range(3)]
        )
        radius = self.seg_radius.to(dt)
        out = []
        if len(self.ss_a):
            ia, ib = self.ss_a.flatten(), self.ss_b.flatten()
            d = _segment_distance(
                *(
                    A.index_select(1, i) if k % 2 == 0 else B.index_select(1, i)
                    for k, i in enumerate((ia, ia, ib, ib))
                )
            )
            d = (d - (radius[ia] + radius[ib])[:, None]).reshape(*self.ss_a.shape, -1)
            out.append(_min_over(d))
        if len(self.sb_box):
            # every (box, segment) row: its three points in the box's frame at once
            ends = torch.cat([A, 0.5 * (A + B), B], dim=1).index_select(1, self._sb_points)
            M = self._sb_frame.to(dt)  # (3, 4, Q, 1): the rows' world -> box transforms
            e = [
                (
                    ends[i] + M[i, 3]  # the boxes' axes are the world's
                    if self._sb_aligned
                    else M[i, 0] * ends[0] + M[i, 1] * ends[1] + M[i, 2] * ends[2] + M[i, 3]
                ).abs()
                - self._sb_half[i].to(dt)
                for i in range(3)
            ]
            sdf = (
                e[0].clamp_min(0.0).square()
                + e[1].clamp_min(0.0).square()
                + e[2].clamp_min(0.0).square()
            ).sqrt() + torch.maximum(torch.maximum(e[0], e[1]), e[2]).clamp_max(0.0)
            sdf = sdf - self._sb_radius.to(dt)  # (3Q, N)
            out.append(_min_over(sdf[self._sb_columns]))
        if len(self.tab_values):
            g = self._grid
            u = (x.T[self.tab_column].to(dt) + math.pi) * (g / (2.0 * math.pi))  # (T, 2, N)
            i0 = torch.floor(u)
            w = u - i0
            i0 = i0.long().remainder(g)
            i1 = (i0 + 1).remainder(g)
            v = self.tab_values.to(dt).reshape(-1)
            base = torch.arange(len(self.tab_values))[:, None] * (g * g)  # (T, 1)
            ra, rb = base + i0[:, 0] * g, base + i1[:, 0] * g  # rows of the two first-joint nodes
            ca, cb, wa, wb = i0[:, 1], i1[:, 1], w[:, 0], w[:, 1]
            out.append(
                torch.lerp(
                    torch.lerp(v[ra + ca], v[ra + cb], wb),
                    torch.lerp(v[rb + ca], v[rb + cb], wb),
                    wa,
                )
            )
        ends = torch.cat([A.index_select(1, self._moving), B.index_select(1, self._moving)], 1)
        return torch.cat(out, dim=0), ends.reshape(self.end_count, -1)
