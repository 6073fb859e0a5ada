"""Bidirectional weighted A* over a lattice of arm angles: the chart planner's narrow-passage stage.

The contact manifold's chart is the arm's four angles ``q_H`` (the robot follows in closed form),
so a regular lattice over ``q_H`` covers it. Lattice points lie ``step_rad`` apart on each axis,
anchored at the start's arm angles; two points are neighbours when they differ by one step on one
axis. An edge is a chart edge (the caller's ``steer``), so every waypoint on it is valid and the
robot moves continuously; an edge is kept only when it reaches its end.

Two searches grow at once, from the start and from the goals (the goals join the lattice through
the corners of the lattice cell they lie in), each ordered by ``g + weight * h`` with ``h`` the L1
distance in ``q_H`` to the other side's first root. A search state is a lattice point together
with the robot's posture (`robot_label`: the whole turns of each joint and the branch flags):
going around a wrist singularity brings the robot back a whole turn further, and within the
robot's joint limits only some of those windings reach the goal, so a point reached again with
the robot otherwise is searched again. The sides meet at a lattice point both reached with the
same robot configuration up to whole turns (`offset` not None) when the shifted half stays
within the limits, or when one side reaches a root of the other directly. A state already
expanded is never replaced, so every chain of edges stays continuous.

Random trees miss passages a few lattice steps wide, where a search that fills the region near its
roots walks through them. The weight trades completeness at the lattice's resolution for speed, and
a passage narrower than a lattice step, or lying between the lattice's lines, can be missed: on
the hard supine queries 10 and 15 degree lattices found every path, 12 and 18 degree ones most not.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from toolkit import ArgumentError
from toolkit.robot_ik import branch_flags

# A search state: a lattice point (steps from the start's arm angles on each of the 4 axes) and
# `robot_label`: the same arm angles held with the robot's wrist a whole turn around (or on
# another branch) is another state.
Key = tuple[int, ...]
Steer = Callable[[np.ndarray, np.ndarray, float], list[np.ndarray]]
Offset = Callable[[np.ndarray, np.ndarray], "np.ndarray | None"]
ROOT: Key = (1 << 30, 0, 0, 0)  # parent key of a root (no lattice point is this far out)


@dataclass
class _Side:
    """One search: its roots, the search states it reached and its open list."""

    roots: list[np.ndarray]
    toward_rad: np.ndarray  # arm angles of the other side's first root [rad]
    states: dict[Key, np.ndarray] = field(default_factory=dict)
    cost: dict[Key, float] = field(default_factory=dict)
    parent: dict[Key, tuple[Key, int]] = field(default_factory=dict)  # (parent, root index)
    edges: dict[Key, list[np.ndarray]] = field(default_factory=dict)  # from the parent, end incl.
    heap: list[tuple[float, int, Key]] = field(default_factory=list)
    closed: set[Key] = field(default_factory=set)
    at_point: dict[Key, list[Key]] = field(default_factory=dict)  # point -> its states

    def root_of(self, key: Key) -> int:
        """Index of the root whose search reached state ``key``."""
        while self.parent[key][0] != ROOT:
            key = self.parent[key][0]
        return self.parent[key][1]

    def chain(self, key: Key) -> list[np.ndarray]:
        """Waypoints from this side's root to state ``key``, both included."""
        parts = []
        while self.parent[key][0] != ROOT:
            parts.append(self.edges[key])
            key = self.parent[key][0]
        parts.append(self.edges[key])
        parts.append([self.roots[self.parent[key][1]]])
        return [x for part in reversed(parts) for x in part]


@dataclass(frozen=True)
class LatticeResult:
    """What `LatticeSearch.solve` found.

    Attributes:
        path: Start-to-goal waypoints (n, 10) [rad], the goal side shifted by whole robot turns to
            meet the start side; empty when nothing was found.
        goal_index: Index of the goal reached (-1 when nothing was found).
        states: Search states (lattice point and `robot_label`) reached by the start and the goal
            side.
        edges: Chart edges tried.
        exhausted: True when a side's open list ran empty without meeting the other: every
            state that side can reach on the lattice was expanded, so no path joins the start
            to a goal at this resolution (on the start's branch and posture).
        exhausted_side: ``"start"`` or ``"goal"``, the side that ran out ("" if none).
        explored_share: Share of the lattice's points (inside the arm's range of motion) that
            the exhausted side reached (NaN if none ran out).
    """

    path: np.ndarray
    goal_index: int
    states: tuple[int, int]
    edges: int
    exhausted: bool
    exhausted_side: str = ""
    explored_share: float = math.nan


Join = Callable[[list[np.ndarray], list[np.ndarray], np.ndarray, bool], "list[np.ndarray] | None"]
# one lattice step along one axis, either way
MOVES: tuple[Key, ...] = tuple(
    tuple(sign if axis == k else 0 for k in range(4)) for axis in range(4) for sign in (-1, 1)
)


def robot_label(x: np.ndarray) -> Key:
    """The robot's posture in state ``x``: the whole turns of each joint out of [-pi, pi) and the
    branch flags (`toolkit.robot_ik.branch_flags`). Two configurations of the robot at the same
    arm angles never share one (the flags fix the branch, the turns the angles on it), and it
    changes between lattice neighbours only where a joint crosses pi or a singularity is
    passed, so a neighbour's state is predicted from the current one's."""
    turns = np.floor((x[:6] + math.pi) / (2.0 * math.pi))
    return tuple(int(v) for v in turns) + tuple(int(v) for v in branch_flags(x[:6]))


class LatticeSearch:
    """Bidirectional weighted A* on the arm-angle lattice (see the module docstring).

    Args:
        steer: Chart steering ``(from_state, toward_state, max_dist) -> waypoints`` (each valid,
            the first one after ``from_state``, stopping at the first invalid one).
        offset: ``offset(a, b)``: ``a - b`` when ``a`` and ``b`` are the same configuration (robot
            angles may differ by whole turns), else None.
        join: ``join(part_a, part_b, offset, a_is_start)``: the start-to-goal path from one
            side's waypoints (root to meeting point) and the other's (after the meeting point to
            its root), ``offset`` being side A's state minus side B's there; None when the shift
            leaves the limits (`CRRTConnect`'s own join).
        lower, upper: State limits (10,) [rad]; lattice points lie inside the arm's.
        step_rad: Lattice spacing [rad].
        weight: Heuristic weight (1 is plain A*; larger is greedier).
    """

    def __init__(
        self,
        steer: Steer,
        offset: Offset,
        join: Join,
        lower: np.ndarray,
        upper: np.ndarray,
        step_rad: float,
        weight: float,
    ) -> None:
        if not 0.0 < step_rad < math.inf:
            raise ArgumentError("step_rad", f"must be positive and finite, got {step_rad}")
        if not 1.0 <= weight < math.inf:
            raise ArgumentError("weight", f"must be at least 1 and finite, got {weight}")
        self._steer = steer
        self._offset = offset
        self._join = join
        self._lower = np.asarray(lower, dtype=float)[6:]
        self._upper = np.asarray(upper, dtype=float)[6:]
        self.step_rad = step_rad
        self.weight = weight
        self._count = itertools.count()
        self._origin = np.zeros(4)
        self.edges_tried = 0

    def _q(self, key: Key) -> np.ndarray:
        return self._origin + np.array(key[:4], dtype=float) * self.step_rad

    def _inside(self, q_H: np.ndarray) -> bool:
        return bool(np.all(q_H >= self._lower - 1e-12) and np.all(q_H <= self._upper + 1e-12))

    def _reach(self, x: np.ndarray, q_H: np.ndarray) -> list[np.ndarray] | None:
        """The chart edge from ``x`` to the arm angles ``q_H`` if it gets there, else None."""
        self.edges_tried += 1
        target = x.copy()
        target[6:] = q_H
        edge = self._steer(x, target, math.inf)
        if edge and np.abs(edge[-1][6:] - q_H).max() <= 1e-9:
            return edge
        return None

    def _push(
        self,
        side: _Side,
        key: Key,
        state: np.ndarray,
        g: float,
        parent: tuple[Key, int],
        edge: list[np.ndarray],
    ) -> None:
        if key in side.closed:
            return  # expanded: its children's edges start from its state
        if key not in side.states:
            side.at_point.setdefault(key[:4], []).append(key)
        side.states[key] = state
        side.cost[key] = g
        side.parent[key] = parent
        side.edges[key] = edge
        h = float(np.abs(state[6:] - side.toward_rad).sum())
        heapq.heappush(side.heap, (g + self.weight * h, next(self._count), key))

    def _attach(self, side: _Side) -> None:
        """Join each root to the lattice points at the corners of its lattice cell."""
        for r, root in enumerate(side.roots):
            base = np.floor((root[6:] - self._origin) / self.step_rad + 1e-9).astype(int)
            for corner in itertools.product((0, 1), repeat=4):
                point: Key = tuple(int(v) for v in base + np.array(corner))
                q = self._q(point)
                g = float(np.abs(q - root[6:]).sum())
                if not self._inside(q):
                    continue
                at_root = np.abs(q - root[6:]).max() <= 1e-12
                edge = [] if at_root else self._reach(root, q)
                if edge is None:
                    continue
                x = edge[-1] if edge else root
                key = point + robot_label(x)
                if side.cost.get(key, math.inf) > g:
                    self._push(side, key, x, g, (ROOT, r), edge)

    def solve(
        self, start: np.ndarray, goals: list[np.ndarray], out_of_time: Callable[[], bool]
    ) -> LatticeResult:
        """Search from ``start`` to any of ``goals`` until a path is found, the lattice is
        exhausted or ``out_of_time()``."""
        self._origin = np.asarray(start, dtype=float)[6:].copy()
        self.edges_tried = 0
        turn = 0
        sides = (_Side([start], goals[0][6:]), _Side(list(goals), start[6:]))
        for side in sides:
            self._attach(side)
        # a side whose open list runs empty has reached all it can: no path at this resolution
        while not out_of_time() and sides[0].heap and sides[1].heap:
            me = turn % 2  # the sides take turns
            turn += 1
            side, other = sides[me], sides[1 - me]
            key = heapq.heappop(side.heap)[2]
            if key in side.closed:
                continue
            side.closed.add(key)
            found = self._to_other_roots(sides, me, key)
            if found is not None:
                return found
            g = side.cost[key] + self.step_rad
            for move in MOVES:
                point: Key = tuple(a + b for a, b in zip(key[:4], move, strict=True))
                q = self._q(point)
                # skip a point this side reached as cheaply with the robot as it is here
                if not self._inside(q) or side.cost.get(point + key[4:], math.inf) <= g:
                    continue
                edge = self._reach(side.states[key], q)
                if edge is None:
                    continue
                nkey = point + robot_label(edge[-1])
                if side.cost.get(nkey, math.inf) <= g:
                    continue
                self._push(side, nkey, edge[-1], g, (key, -1), edge)
                for okey in other.at_point.get(point, ()):
                    offset = self._offset(edge[-1], other.states[okey])
                    if offset is None:
                        continue
                    part_b = other.chain(okey)[::-1][1:]
                    found = self._found(sides, me, nkey, side.chain(nkey), part_b, offset, okey)
                    if found is not None:
                        return found
                if out_of_time():
                    break
        empty = [name for name, side in zip(("start", "goal"), sides, strict=True) if not side.heap]
        return self._outcome(np.empty((0, 10)), -1, sides, empty[0] if empty else "")

    def _to_other_roots(
        self, sides: tuple[_Side, _Side], me: int, key: Key
    ) -> LatticeResult | None:
        """Try the chart edge from state ``key`` to each root of the other side within two lattice
        steps."""
        side, other = sides[me], sides[1 - me]
        x = side.states[key]
        for r, root in enumerate(other.roots):
            gap = float(np.abs(root[6:] - x[6:]).max())
            if gap > 2.0 * self.step_rad:
                continue
            edge = [] if gap <= 1e-12 else self._reach(x, root[6:])
            offset = None if edge is None else self._offset(edge[-1] if edge else x, root)
            if offset is None:
                continue
            own = side.chain(key) + edge  # ends at the other root, shifted by ``offset``
            # keep the other side's root itself, so that the path starts (ends) exactly there
            part_a, part_b = (own[:-1], [root]) if len(own) > 1 else (own, [])
            found = self._found(sides, me, key, part_a, part_b, offset, None, r)
            if found is not None:
                return found
        return None

    def _found(
        self,
        sides: tuple[_Side, _Side],
        me: int,
        own_key: Key,
        part_a: list[np.ndarray],
        part_b: list[np.ndarray],
        offset: np.ndarray,
        other_key: Key | None,
        other_root: int = 0,
    ) -> LatticeResult | None:
        """The result of side ``me`` (its waypoints ``part_a`` from its root, the last one reached
        at state ``own_key``) meeting the other side (``part_b``: the other's waypoints on to its
        root; ``other_key`` its state at the meeting, or None when the meeting is at its root
        ``other_root``), ``offset`` being ``me``'s state minus the other's there; None when the
        shift leaves the limits."""
        path = self._join(part_a, part_b, offset, me == 0)
        if path is None:
            return None
        if me == 1:
            goal_index = sides[1].root_of(own_key)
        elif other_key is None:
            goal_index = other_root
        else:
            goal_index = sides[1].root_of(other_key)
        return self._outcome(np.array(path), goal_index, sides)

    def _outcome(
        self, path: np.ndarray, goal_index: int, sides: tuple[_Side, _Side], exhausted: str = ""
    ) -> LatticeResult:
        states = (len(sides[0].states), len(sides[1].states))
        share = math.nan
        if exhausted:
            side = sides[0] if exhausted == "start" else sides[1]
            share = len({key[:4] for key in side.states}) / self.points()
        return LatticeResult(
            path, goal_index, states, self.edges_tried, bool(exhausted), exhausted, share
        )

    def points(self) -> int:
        """Lattice points inside the arm's range of motion (anchored at the last start)."""
        lo = np.ceil((self._lower - self._origin) / self.step_rad - 1e-9)
        hi = np.floor((self._upper - self._origin) / self.step_rad + 1e-9)
        return int(np.prod(np.maximum(hi - lo + 1, 0)))
