"""Constraint-RRTConnect with projection steering (the paper's planner, and a faster chart variant).

Two trees grow from the start and the goal as in RRT-Connect. Every inserted edge is a dense list of
waypoints on the contact manifold, each certified valid, no joint moving more than
``waypoint_step_rad`` between two; extension stops at the last valid waypoint.

Steering (``steer``, the planner's space in `planners.plan`):
- ``chart``: interpolate the arm's angles ``q_H`` (the manifold's natural chart) and solve the robot
  in closed form on the branch nearest the previous waypoint; where the robot would move more than a
  waypoint step, the ``q_H`` step is bisected; a branch jump that bisection cannot resolve stops the
  edge.
- ``joint``: the paper's scheme: interpolate the robot's joints toward the target and project each
  waypoint with the chosen projector (seeded with the previous waypoint), stopping when a waypoint
  fails projection or validity or stops making progress. It needs a projector that moves the arm
  (``dls``, ``handshake``): the ``analytic`` one holds the arm and undoes every robot step.

Edge checks (``edge_check``): ``single`` checks each chart waypoint with the one-state test as it is
made; ``batched`` makes a chunk of waypoints first (they do not depend on the checks: a check only
decides where the edge stops) and checks them in one `toolkit.batched_validity` batch, keeping the
prefix before the first invalid one, with the projection counts of the waypoints kept (and the
failing one), so both give the same edges, counts and plans. Chunks start at `EDGE_CHUNK`
waypoints and double up to `EDGE_CHUNK_MAX` (a batch costs about 1-1.5 ms however small, and
pays off from about 16 states; 82-90 % of the waypoints lie on edges of 24 or more). The valid
waypoints a batch finds are remembered in the query's `MemoizedValidity`, so that the path's
certification does not check them again. Joint steering checks one by one in both.

Narrow passages (``lattice_after_iterations``): a chart search still unsolved after that many
iterations goes on as a bidirectional weighted A* over a lattice of arm angles
(`planners.lattice`), whose edges are chart edges. Random trees rarely thread a passage a few
lattice steps wide; a search that fills the region around its roots walks through it. Counting
iterations, not seconds, keeps "same seed, same plan" on any machine; queries solved in fewer
iterations are planned as without it. A lattice side that runs out of states proves that no path
exists at the lattice's resolution: the search ends there, with reason `UNREACHABLE`
(``lattice_exhaustion_answers``). The lattice draws no samples, so the ``filter`` and ``bias``
checker modes take no part in it; ``learned`` judges its edges as any others.

Steering also stops at the search's time limit, so that the search ends within one projection of
it (a connection toward a far target can otherwise run for seconds of short projected steps).

Sampling (``sampler``): ``human`` draws ``q_H`` uniformly in the range of motion; ``robot`` (the
paper's) draws ``q_R`` uniformly in the robot's limits and projects it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import islice, takewhile

import numpy as np

from planners.checker_mode import CHECKER_MODES, StateChecker, checker_mode
from planners.lattice import LatticeSearch
from planners.result import SearchResult
from toolkit import ArgumentError, CoupledSystem, UnknownNameError
from toolkit.batched_validity import batched_validity
from toolkit.projectors import AnalyticProjector, Projector
from toolkit.validity import MemoizedValidity, ValidityChecker

TWO_PI = 2.0 * np.pi
UNREACHABLE = "unreachable at this resolution"  # the lattice stage proved no path at its step
STEER_NAMES: tuple[str, ...] = ("chart", "joint")
SAMPLER_NAMES: tuple[str, ...] = ("human", "robot")
EDGE_CHECKS: tuple[str, ...] = ("single", "batched")
EDGE_CHUNK = 32  # waypoints in the first batch of a chart edge's batched check
EDGE_CHUNK_MAX = 128  # ... doubling up to this


@dataclass(frozen=True)
class CRRTConnectOptions:
    """Settings of `CRRTConnect`.

    Attributes:
        sampler: ``human`` or ``robot``.
        waypoint_step_rad: Largest joint change between consecutive waypoints [rad].
        extend_step_rad: Largest distance (max over joints) of one EXTEND toward a sample [rad].
        max_bisections: The shortest chart step is the longest one over 2**max_bisections.
        try_direct: First try to connect start and goal directly.
        root_bias: Probability of sampling near a root of the other tree instead of uniformly.
        root_bias_sigma_rad: Standard deviation of that sample around the root [rad].
        checker_mode: How a learned checker takes part: ``off``, ``filter``, ``learned`` or
            ``bias`` (see `planners.checker_mode`).
        bias_candidates: Candidates per extension in ``bias`` mode.
        edge_check: How chart edges are checked: ``single`` (each waypoint as it is made) or
            ``batched`` (chunks of waypoints in one batch); the same plans either way.
        lattice_after_iterations: With ``chart`` steering, a search still unsolved after this
            many iterations (about 0.3-1 s here) goes on as a bidirectional A* over a lattice of
            arm angles (`planners.lattice`) for the rest of its time limit; None never does.
            Joint steering ignores the ``lattice_*`` settings.
        lattice_step_rad: The lattice's spacing [rad].
        lattice_weight: The lattice search's heuristic weight (>= 1; 1 is plain A*).
        lattice_exhaustion_answers: When a side of the lattice search runs out of states, it
            has reached every lattice state it can without meeting the other: the search ends
            at once, unsolved, with reason "unreachable at this resolution" (and the explored
            share and the step in its stats). False lets the random trees grow again for the
            rest of the time limit (they may thread a passage narrower than a step).
    """

    sampler: str = "human"
    waypoint_step_rad: float = 0.049
    extend_step_rad: float = 0.6
    max_bisections: int = 12
    try_direct: bool = True
    root_bias: float = 0.0
    root_bias_sigma_rad: float = 0.3
    checker_mode: str = "off"
    bias_candidates: int = 5
    edge_check: str = "single"
    lattice_after_iterations: int | None = 300
    lattice_step_rad: float = math.radians(15.0)
    lattice_weight: float = 1.5
    lattice_exhaustion_answers: bool = True

    def __post_init__(self) -> None:
        if self.edge_check not in EDGE_CHECKS:
            raise UnknownNameError("edge check", self.edge_check, EDGE_CHECKS)
        if self.checker_mode not in CHECKER_MODES:
            raise UnknownNameError("checker mode", self.checker_mode, CHECKER_MODES)
        if self.sampler not in SAMPLER_NAMES:
            raise UnknownNameError("sampler", self.sampler, SAMPLER_NAMES)
        if not 0.0 < self.waypoint_step_rad <= 0.5 or self.extend_step_rad <= 0.0:
            raise ValueError("step sizes must be positive (waypoint step at most 0.5 rad)")
        after = self.lattice_after_iterations
        for name, ok in (
            ("lattice_after_iterations", after is None or (type(after) is int and after >= 0)),
            ("lattice_step_rad", 0.0 < self.lattice_step_rad < math.inf),
            ("lattice_weight", 1.0 <= self.lattice_weight < math.inf),
        ):
            if not ok:
                raise ArgumentError(name, f"out of range: {getattr(self, name)}")


class _Tree:
    """Nodes (full states), parents and the dense edge from each parent."""

    def __init__(self, roots: list[np.ndarray], key_slice: slice) -> None:
        self.nodes = list(roots)
        self.n_roots = len(roots)
        self.parents = [-1] * len(roots)
        self.edges: list[list[np.ndarray]] = [[] for _ in roots]
        self._keys = np.empty((max(256, 2 * len(roots)), 10))
        self._keys[: len(roots)] = roots
        self._slice = key_slice

    def __len__(self) -> int:
        return len(self.nodes)

    def nearest(self, target: np.ndarray, full: bool = False) -> int:
        """Nearest node to ``target``: on the key coordinates, or on the full state (robot
        angles compared modulo whole turns)."""
        if full:
            d = self._keys[: len(self.nodes)] - target
            d[:, :6] = (d[:, :6] + np.pi) % TWO_PI - np.pi  # whole robot turns do not count
            return int(np.argmin((d**2).sum(axis=1)))
        keys = self._keys[: len(self.nodes), self._slice]
        return int(np.argmin(((keys - target) ** 2).sum(axis=1)))

    def add(self, parent: int, edge: list[np.ndarray]) -> int:
        n = len(self.nodes)
        if n == len(self._keys):
            self._keys = np.vstack([self._keys, np.empty_like(self._keys)])
        self._keys[n] = edge[-1]
        self.nodes.append(edge[-1])
        self.parents.append(parent)
        self.edges.append(edge)
        return n

    def path_to_root(self, i: int) -> list[np.ndarray]:
        """Waypoints from node ``i`` back to the root (both included)."""
        out = [self.nodes[i]]
        while self.parents[i] >= 0:
            out.extend(reversed(self.edges[i][:-1]))
            i = self.parents[i]
            out.append(self.nodes[i])
        return out


class CRRTConnect:
    """Bidirectional RRT on the contact manifold with projection steering.

    Args:
        system: The scene's coupled system.
        projector: The projector of ``joint`` steering and of the ``robot`` sampler.
        options: Settings.
        steer: ``chart`` or ``joint`` (`STEER_NAMES`, see the module docstring).
        validity: The query's validity checker (a `MemoizedValidity` lets certification reuse it).
        checker: The learned checker of ``options.checker_mode``.
        allow_wrap: Whether a path may end at a goal whose robot angles differ by whole turns.

    Raises:
        UnknownNameError: an unknown steering.
        ArgumentError: ``joint`` steering with the ``analytic`` projector (it cannot move), or
            ``edge_check`` ``batched`` with a validity checker that is not the system's.
    """

    def __init__(
        self,
        system: CoupledSystem,
        projector: Projector,
        options: CRRTConnectOptions | None = None,
        *,
        steer: str = "chart",
        validity: ValidityChecker | MemoizedValidity | None = None,
        checker: StateChecker | None = None,
        allow_wrap: bool = True,
    ) -> None:
        if steer not in STEER_NAMES:
            raise UnknownNameError("steering", steer, STEER_NAMES)
        if steer == "joint" and projector.name == "analytic":
            raise ArgumentError(
                "projector",
                "'analytic' cannot steer in the 'joint' space: it keeps the arm still and solves "
                "the robot again, which undoes each joint step, so the search never grows; use "
                "projector 'dls' or 'handshake' with space 'joint', or space 'chart' (the "
                "default) with 'analytic'",
            )
        self.system = system
        self.steer = steer
        self.validity = system.validity if validity is None else validity
        self.options = options if options is not None else CRRTConnectOptions()
        if self.options.edge_check == "batched" and (
            getattr(self.validity, "checker", self.validity) is not system.validity
        ):
            raise ArgumentError(
                "validity",
                "edge_check 'batched' checks edges with the system's own test, but this "
                "validity checker is not the system's (nor a MemoizedValidity of it)",
            )
        self.mode = checker_mode(
            self.options.checker_mode, checker, bias_candidates=self.options.bias_candidates
        )
        self.projector = projector
        self.allow_wrap = allow_wrap
        self._analytic = AnalyticProjector(system.model, system.constraint, system.ik)
        self._lower = system.model.x_lower
        self._upper = system.model.x_upper
        self.projection_calls = 0
        self.projection_successes = 0
        self._t_end = math.inf  # `time.perf_counter` value at which steering stops
        self._lattice_stats: dict[str, float] = {}

    def _out_of_time(self) -> bool:
        return time.perf_counter() >= self._t_end

    # -- waypoint generation ------------------------------------------------------------------
    def valid(self, x: np.ndarray) -> bool:
        """The analytical validity test."""
        return self.validity.is_valid(x).valid

    def _project(self, x: np.ndarray, projector: Projector | None = None) -> np.ndarray | None:
        """Project with ``projector`` (default: the planner's), counting calls and successes."""
        self.projection_calls += 1
        r = (self.projector if projector is None else projector).project(x)
        if r.success:
            self.projection_successes += 1
            return r.x
        return None

    def _steer_chart(
        self, start: np.ndarray, target: np.ndarray, max_dist: float
    ) -> list[np.ndarray]:
        """Waypoints from ``start`` toward ``target``'s arm angles, at most ``max_dist`` away,
        up to the first invalid one (see `_chart_waypoints`; checked as ``edge_check`` says)."""
        waypoints = self._chart_waypoints(start, target, max_dist)
        if self.mode.judges_edges:
            return self.mode.edge(list(waypoints))
        if self.options.edge_check == "single":
            return list(takewhile(self.valid, waypoints))
        checker = batched_validity(self.system)
        out: list[np.ndarray] = []
        chunk = EDGE_CHUNK
        while True:
            made, counts = [], []
            for x in islice(waypoints, chunk):
                made.append(x)
                counts.append((self.projection_calls, self.projection_successes))
            if not made:
                return out
            result = checker.check(np.array(made))
            valid = result.valid
            bad = int(np.argmin(valid)) if not valid.all() else len(made)
            if isinstance(self.validity, MemoizedValidity):  # for the certification
                for i in range(bad):
                    pos, rot = result.contact_pos_m[i], result.contact_rot_rad[i]
                    self.validity.remember(made[i], pos, rot)
            if bad < len(made):
                self.projection_calls, self.projection_successes = counts[bad]
                return out + made[:bad]
            out += made
            chunk = min(2 * chunk, EDGE_CHUNK_MAX)

    def _chart_waypoints(
        self, start: np.ndarray, target: np.ndarray, max_dist: float
    ) -> Iterator[np.ndarray]:
        """Waypoints from ``start`` toward ``target``'s arm angles, at most ``max_dist`` away,
        each made from the one before (unchecked: the caller stops where it finds one invalid).

        The arm moves on the straight line in ``q_H``; the step along it adapts so that no
        joint (robot included) moves more than a waypoint step: a step that would is retried
        shorter, and the next step is sized from the last one's robot-to-arm motion ratio.
        """
        h = self.options.waypoint_step_rad
        d = target[6:] - start[6:]
        dist = float(np.abs(d).max())
        if dist == 0.0:
            return
        t_end = min(1.0, max_dist / dist)
        dt_max = h / dist
        dt_min = dt_max / 2.0**self.options.max_bisections
        dt = dt_max
        t = 0.0
        cur = start
        while t < t_end and not self._out_of_time():
            t_try = min(t + dt, t_end)
            q_H = target[6:].copy() if t_try == 1.0 else start[6:] + d * t_try
            self.projection_calls += 1
            q_R, _ = self._analytic.robot_for_arm(q_H, cur[:6])
            if q_R is None:
                return
            self.projection_successes += 1
            move = float(np.abs(q_R - cur[:6]).max())
            if move > h:
                if dt <= dt_min:
                    return  # the robot jumps however short the step: a branch change
                dt = max(dt_min, dt * 0.8 * h / move)
                continue
            x = np.concatenate([q_R, q_H])
            yield x
            cur = x
            t = t_try
            dt = min(dt_max, 2.0 * dt, dt * 0.9 * h / max(move, 1e-12))

    def project_sample(self, target: np.ndarray, near: np.ndarray) -> np.ndarray | None:
        """Project a sample onto the manifold, the robot on the branch nearest ``near``."""
        seed = target.copy()
        if self.steer == "joint":
            return self._project(seed)
        seed[:6] = near[:6]
        return self._project(seed, self._analytic)

    def _steer_joint(
        self, start: np.ndarray, target: np.ndarray, max_dist: float
    ) -> list[np.ndarray]:
        """The paper's steering: step the robot's joints toward ``target``, project each waypoint.

        The robot step shrinks (down to 2**-max_bisections of a waypoint step) when the projected
        waypoint moves some joint (often the arm's, dragged by the grasp) more than a waypoint
        step, and grows back after a step that fits.
        """
        h = self.options.waypoint_step_rad
        frac_min = 2.0**-self.options.max_bisections
        frac = 1.0
        out: list[np.ndarray] = []
        cur = start
        travelled = 0.0
        while travelled < max_dist and not self._out_of_time():
            if np.abs(target - cur).max() <= h:
                if np.abs(target - cur).max() > 0.0 and self.valid(target):
                    out.append(target.copy())
                break
            gap = target[:6] - cur[:6]
            dist = float(np.abs(gap).max())
            seed = cur.copy()
            seed[:6] += gap * min(1.0, frac * h / max(dist, 1e-12))
            x = self._project(seed)
            if x is None:
                break
            if np.abs(x - cur).max() > h:
                if frac <= frac_min:
                    break
                frac = max(frac_min, 0.5 * frac)
                continue
            if np.linalg.norm(target - x) >= np.linalg.norm(target - cur) - 1e-9 or not self.valid(
                x
            ):
                break  # no progress toward the target, or an invalid waypoint
            travelled += float(np.abs(x - cur).max())
            out.append(x)
            cur = x
            frac = min(1.0, 2.0 * frac)
        return out

    def _steer(self, start: np.ndarray, target: np.ndarray, max_dist: float) -> list[np.ndarray]:
        if self.steer == "chart":
            return self._steer_chart(start, target, max_dist)
        return self._steer_joint(start, target, max_dist)

    # -- sampling -----------------------------------------------------------------------------
    def sample(self, rng: np.random.Generator, rest: np.ndarray) -> np.ndarray | None:
        """A uniform sample of the arm (``human`` sampler) or the robot (``robot``, projected)."""
        if self.options.sampler == "human":
            x = rest.copy()
            x[6:] = rng.uniform(self._lower[6:], self._upper[6:])
            if self.steer == "joint":
                return self._project(x)
            return x
        x = rest.copy()
        x[:6] = rng.uniform(self._lower[:6], self._upper[:6])
        return self._project(x)

    def _offset(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """``a - b`` when the two states are the same configuration, else None.

        With ``allow_wrap``, robot angles may differ by whole turns (the same physical robot);
        the offset is then a multiple of 2 pi in those joints.
        """
        d = a - b
        if np.abs(d).max() <= 1e-6:
            return np.zeros(10)
        if not self.allow_wrap:
            return None
        turns = np.round(d / TWO_PI)
        turns[6:] = 0.0
        if np.abs(d - TWO_PI * turns).max() <= 1e-6:
            return TWO_PI * turns
        return None

    # -- search ---------------------------------------------------------------------------------
    def solve(
        self,
        start: np.ndarray,
        goals: list[np.ndarray],
        rng: np.random.Generator,
        time_limit_s: float,
    ) -> SearchResult:
        """Search for a path from ``start`` to any of ``goals`` (valid states) within the limit.

        Several goals (the same arm configuration held on different robot branches) root one
        goal tree; the path ends at whichever the search reaches.
        """
        t_end = self._t_end = time.perf_counter() + time_limit_s
        self.projection_calls = self.projection_successes = 0
        self.mode.stats = {}
        self._lattice_stats = {}
        key = slice(6, 10) if self.steer == "chart" else slice(0, 6)
        trees = (_Tree([start], key), _Tree(list(goals), key))
        it = 0
        if self.options.try_direct:
            for goal in goals:
                edge = self._steer(start, goal, math.inf)
                if edge and self._offset(edge[-1], goal) is not None:
                    return self._result(True, [start, *edge], "", trees, it)
        a, b = trees
        lattice_at = self.options.lattice_after_iterations if self.steer == "chart" else None
        while time.perf_counter() < t_end:
            if it == lattice_at:
                lattice_at = None
                found = self._lattice(start, goals, trees, it)
                if found is not None:
                    return found  # a path, or the answer that there is none at this resolution
                continue
            it += 1
            if self.options.root_bias > 0.0 and rng.random() < self.options.root_bias:
                root = b.nodes[int(rng.integers(b.n_roots))].copy()
                root[6:] += rng.normal(0.0, self.options.root_bias_sigma_rad, 4)
                target = np.clip(root, self._lower, self._upper)
            else:
                target = self.sample(rng, start)
            if target is None:
                a, b = b, a
                continue
            ia = a.nearest(target[key])
            target = self.mode.target(target, a.nodes[ia], self, rng)
            if target is None:
                a, b = b, a
                continue
            edge = self._steer(a.nodes[ia], target, self.options.extend_step_rad)
            if edge:
                new = a.add(ia, edge)
                x_new = a.nodes[new]
                ib = b.nearest(x_new, full=True)
                edge_b = self._steer(b.nodes[ib], x_new, math.inf)
                if edge_b:
                    new_b = b.add(ib, edge_b)
                    offset = self._offset(x_new, b.nodes[new_b])
                    if offset is not None:
                        path = self._join(
                            a.path_to_root(new)[::-1],
                            b.path_to_root(new_b)[1:],
                            offset,
                            a_is_start=a is trees[0],
                        )
                        if path is not None:
                            return self._result(True, path, "", trees, it)
            a, b = b, a
        return self._result(False, [], f"time limit of {time_limit_s} s reached", trees, it)

    def _lattice(
        self, start: np.ndarray, goals: list[np.ndarray], trees: tuple[_Tree, _Tree], it: int
    ) -> SearchResult | None:
        """The lattice stage (`planners.lattice`): its result if it finds a path, else None."""
        t0 = time.perf_counter()
        search = LatticeSearch(
            self._steer,
            self._offset,
            self._join,
            self._lower,
            self._upper,
            self.options.lattice_step_rad,
            self.options.lattice_weight,
        )
        found = search.solve(start, goals, self._out_of_time)
        self._lattice_stats = {
            "lattice_states": float(sum(found.states)),
            "lattice_edges": float(found.edges),
            "lattice_time_s": time.perf_counter() - t0,
            "lattice_exhausted": float(found.exhausted),
            "lattice_solved": float(found.goal_index >= 0),
            "lattice_step_rad": float(self.options.lattice_step_rad),
        }
        if found.exhausted:
            self._lattice_stats["lattice_explored_share"] = found.explored_share
        if found.exhausted and self.options.lattice_exhaustion_answers:
            deg = math.degrees(self.options.lattice_step_rad)
            side = found.exhausted_side
            n = found.states[0 if side == "start" else 1]
            far = "goal" if side == "start" else "start"
            reason = (
                f"{UNREACHABLE}: from the {side}, the {deg:g} degree lattice reaches {n} states "
                f"({100 * found.explored_share:.1f} % of its points) and no {far} (a finer "
                "lattice_step_rad, or lattice_exhaustion_answers=False for the random trees, may "
                "find a passage narrower than a step)"
            )
            return self._result(False, [], reason, trees, it)
        if found.goal_index < 0:
            return None
        return self._result(True, list(found.path), "", trees, it)

    def _join(
        self,
        part_a: list[np.ndarray],
        part_b: list[np.ndarray],
        offset: np.ndarray,
        a_is_start: bool,
    ) -> list[np.ndarray] | None:
        """Start-to-goal path from tree A's half (root to meeting point) and tree B's half
        (meeting point to root); the goal tree's half is shifted by whole turns to meet the start
        tree's. None if that shift leaves the joint limits."""
        if a_is_start:
            shifted = [x + offset for x in part_b]
            path = part_a + shifted
        else:
            shifted = [x - offset for x in part_a]
            path = (shifted + part_b)[::-1]
        if np.any(offset) and any(
            np.any(x < self._lower) or np.any(x > self._upper) for x in shifted
        ):
            return None
        return path

    def _result(
        self, ok: bool, path: list[np.ndarray], reason: str, trees: tuple[_Tree, _Tree], it: int
    ) -> SearchResult:
        arr = np.array(path) if path else np.empty((0, 10))
        return SearchResult(
            ok,
            arr,
            reason,
            (len(trees[0]), len(trees[1])),
            self.projection_calls,
            self.projection_successes,
            it,
            {**self.mode.stats, **self._lattice_stats},
        )
