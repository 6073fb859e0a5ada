"""OMPL's constrained planners on the contact manifold (the OMPL 2.x nanobind bindings).

The contact constraint becomes an `ob.Constraint` (ambient dimension 10, co-dimension 6) whose
``function`` and ``jacobian`` are `toolkit.ContactConstraint`'s and whose ``project`` is one of our
projectors. `solve_ompl` wraps it in one of OMPL's constrained state spaces and runs one of OMPL's
geometric planners on it, stopping at the first exact solution (the path-length objective's cost
threshold is infinite, so the asymptotically optimal planners do not use up the time limit).

Spaces, and which projector suits which:

- ``atlas`` (`ob.AtlasStateSpace`): charts anchored at the start and at every goal. Sampling,
  steering and interpolation use the charts' own Newton iteration on ``function`` and
  ``jacobian``; OMPL never calls ``project``, so the projector does not matter.
- ``tangent_bundle`` (`ob.TangentBundleStateSpace`): the same charts; steering walks on the
  tangent planes and projects lazily, again with the charts' Newton iteration, never
  ``project``. Its walk checks states up to ``epsilon`` off the manifold, so OMPL's validity test
  here leaves out the contact residual (limits and collisions only).
- ``projected`` (`ob.ProjectedStateSpace`): every sample and every ``delta`` step of steering is
  projected with our ``project``. An extension succeeds only when the whole walk toward the
  target does (OMPL's ``interpolate`` returns the start state otherwise); toward a uniform sample,
  several radians away in the robot's joints, the walk stalls in a local minimum of the distance,
  so RRTConnect does not grow its trees; planners that also steer toward the goal work (RRT with
  its goal bias, PRM, KPIECE1, BITstar). ``dls``, a proper Newton-style projection, is the robust
  choice here. The ``analytic`` projector keeps the arm's angles and re-solves the robot on the
  branch nearest the seed: exact and faster, but not orthogonal, so a step may jump the robot by
  more than ``lambda * delta`` and end the walk.

Goals: every state of ``goals`` goes into one `ob.GoalStates`; planners sample among them (the
bidirectional ones root their goal tree at each as they sample it) and the path ends at whichever
is reached. OMPL's interpolated paths may hold states that were never checked; the caller
certifies every waypoint.

A learned checker takes part in OMPL's state validity test (`OMPLOptions.checker_mode`, the
``filter`` and ``learned`` modes of `planners.checker_mode`).

Every callback catches its exceptions (an exception escaping a callback aborts the process under
the threaded planners). All OMPL objects live in `_solve`'s scope and the callbacks capture no
OMPL object, so no reference cycle keeps them alive (which would print "nanobind: leaked" at exit).

OMPL checks its time limit only between iterations, and its atlas sampler can loop inside native
code for minutes (seen on seated queries with a 1 s limit). So each search runs in a forked worker
process (`planners.hard_deadline`) that is stopped `OVERRUN_GRACE_S` after the time limit; the
query then fails with that reason. The worker's counts come back with its result.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from planners.checker_mode import CheckerMode, StateChecker, checker_mode
from planners.hard_deadline import run_with_hard_deadline
from planners.result import SearchResult
from toolkit import CoupledSystem, UnknownNameError
from toolkit.projectors import Projector

OMPL_PLANNERS: tuple[str, ...] = (
    "RRTConnect",
    "RRT",
    "RRTstar",
    "InformedRRTstar",
    "SORRTstar",
    "BITstar",
    "PRM",
    "PRMstar",
    "FMT",
    "BFMT",
    "KPIECE1",
    "BKPIECE1",
)
# Bound in ompl.geometric but left out: AORRTC returns "Invalid goal" at once on every constrained
# space (its informed sampler treats the space as a plain real vector space); LBKPIECE1 runs but
# rarely finds a path here. Not bound in OMPL 2.0.1's Python package: LazyPRM, EST, SBL, BiTRRT.
# FMT and BFMT sample 1000 states before searching, which takes seconds here.
_NO_PLANNER_DATA = frozenset({"BITstar"})  # its getPlannerData leaves a C++ reference cycle
OMPL_SPACES: tuple[str, ...] = ("atlas", "projected", "tangent_bundle")
OMPL_CHECKER_MODES: tuple[str, ...] = ("filter", "learned", "off")

AMBIENT_DIM = 10
CO_DIM = 6
CONSTRAINT_TOLERANCE = 1e-5  # OMPL's test |F(x)| <= tol; our projectors stop at 1e-6 per part
DELTA = 0.05  # OMPL defaults (ConstrainedStateSpace, AtlasStateSpace)
LAMBDA = 2.0
ATLAS_EPSILON = 0.05
ATLAS_RHO = 0.25
ATLAS_ALPHA = math.pi / 8.0
ATLAS_EXPLORATION = 0.75
OVERRUN_GRACE_S = 1.0  # past the time limit, a search still running in OMPL's code is stopped


@dataclass(frozen=True)
class OMPLOptions:
    """Settings of the OMPL planners.

    Attributes:
        checker_mode: How a learned checker takes part in OMPL's state validity test
            (`OMPL_CHECKER_MODES`; see `planners.checker_mode`): ``off``, ``filter`` or
            ``learned``.
    """

    checker_mode: str = "off"

    def __post_init__(self) -> None:
        if self.checker_mode not in OMPL_CHECKER_MODES:
            raise UnknownNameError("checker mode for OMPL", self.checker_mode, OMPL_CHECKER_MODES)


class ContactOMPLConstraint(ob.Constraint):
    """The contact constraint as OMPL sees it, with our projector behind ``project``.

    Attributes:
        projection_calls, projection_successes: How often OMPL called ``project`` and how often
            the projector succeeded.
        deadline: `time.perf_counter` value after which ``project`` fails at once and
            ``function`` returns NaN, so that every projection fails (set by
            `solve_ompl` for the search only). OMPL checks its time limit only between
            iterations; without this, one projected-space extension (thousands of projections)
            or FMT's atlas sampling of 1000 states overran a 0.3 s limit by up to 9 s.
    """

    def __init__(
        self, system: CoupledSystem, projector: Projector, tolerance: float = CONSTRAINT_TOLERANCE
    ) -> None:
        super().__init__(AMBIENT_DIM, CO_DIM, tolerance)
        self._constraint = system.constraint
        self._projector = projector
        self.projection_calls = 0
        self.projection_successes = 0
        self.deadline = math.inf

    def function(self, x: np.ndarray, out: np.ndarray) -> None:
        """``out[:] = residual(x)``; a large residual if the evaluation fails, NaN once the
        deadline has passed (never raises)."""
        if time.perf_counter() > self.deadline:
            # NaN fails every test |F| <= tol and |F| > tol alike, so OMPL's Newton iterations
            # stop at once and report failure: atlas sampling loops end (FMT, BFMT, BKPIECE1).
            out[:] = math.nan
            return
        try:
            out[:] = self._constraint.residual(np.asarray(x, dtype=float))
        except Exception:  # an exception here would abort the process under threaded planners
            out[:] = 1.0  # off the manifold: a failing evaluation must not count as satisfied

    def jacobian(self, x: np.ndarray, out: np.ndarray) -> None:
        """``out[:, :] = d residual / dx``; zeros if the evaluation fails (never raises)."""
        try:
            out[:, :] = self._constraint.jacobian(np.asarray(x, dtype=float))
        except Exception:
            out[:, :] = 0.0

    def project(self, x: np.ndarray) -> bool:
        """Project ``x`` in place with our projector; True on success (never raises).

        On failure the projector's last iterate is written back, as OMPL's own Newton does.
        """
        self.projection_calls += 1
        if time.perf_counter() > self.deadline:
            return False  # ends a long projected-space walk once the time limit has passed
        try:
            r = self._projector.project(np.array(x, dtype=float))
            x[:] = r.x
            if r.success:
                self.projection_successes += 1
            return bool(r.success)
        except Exception:
            return False


def _make_planner(name: str, si: ob.SpaceInformation) -> ob.Planner:
    if name not in OMPL_PLANNERS:
        raise UnknownNameError("OMPL planner", name, OMPL_PLANNERS)
    return getattr(og, name)(si)


def _validity_checker(
    system: CoupledSystem, contact: bool, mode: CheckerMode
) -> Callable[[ob.State], bool]:
    """OMPL's state validity test: `ValidityChecker.is_valid`, or without the contact test,
    as the checker mode admits it.

    The tangent bundle checks states on its tangent planes, up to ``epsilon`` off the manifold,
    so there the contact residual is left to OMPL's own projection (``contact=False``).
    """
    validity = system.validity
    model = system.model

    def analytic(x: np.ndarray) -> bool:
        if contact:
            return bool(validity.is_valid(x).valid)
        return validity.within_limits(x) is None and model.first_collision(x) is None

    def is_valid(state: ob.State) -> bool:
        try:
            return mode.admits(_state_array(state), analytic)
        except Exception:
            return False

    return is_valid


def _state_array(state: ob.State) -> np.ndarray:
    return np.array([state[i] for i in range(AMBIENT_DIM)])


def solve_ompl(
    system: CoupledSystem,
    start: np.ndarray,
    goals: list[np.ndarray],
    *,
    planner: str,
    space: str,
    projector: Projector,
    rng: np.random.Generator,
    time_limit_s: float,
    options: OMPLOptions | None = None,
    checker: StateChecker | None = None,
) -> SearchResult:
    """Search with OMPL's ``planner`` on its constrained ``space``.

    Args:
        system: The scene's coupled system.
        start: A valid start state (10,) [rad].
        goals: Valid goal states; the first is the requested goal, any others hold its arm pose
            at other robot angles. All of them become one `ob.GoalStates`.
        planner: One of `OMPL_PLANNERS`.
        space: One of `OMPL_SPACES` (see the module docstring for which projector suits which).
        projector: Behind the constraint's ``project`` (only the ``projected`` space calls it).
        rng: Seeds OMPL's global random generator (one draw).
        time_limit_s: OMPL's solve time limit [s].
        options: Settings (default `OMPLOptions()`).
        checker: The learned checker of ``options.checker_mode``.

    Returns:
        The interpolated OMPL path as an (n, 10) array; ``success`` only for an exact solution.
        ``tree_sizes`` is the planner data's vertex count; ``iterations`` is 0 (not reported);
        ``stats`` holds the checker mode's counts and the OMPL space's class name. A search
        still running `OVERRUN_GRACE_S` past the time limit is stopped and fails with that
        reason.

    Raises:
        UnknownNameError: unknown planner, space or checker mode.
        ArgumentError: a checker mode other than ``off`` without a checker, or a checker with
            ``off``.
    """
    if planner not in OMPL_PLANNERS:
        raise UnknownNameError("OMPL planner", planner, OMPL_PLANNERS)
    if space not in OMPL_SPACES:
        raise UnknownNameError(f"space for {planner}", space, OMPL_SPACES)
    if not goals:
        raise ValueError("at least one goal is needed")
    mode = checker_mode((options or OMPLOptions()).checker_mode, checker, OMPL_CHECKER_MODES)
    previous_level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # setSeed complains once RNGs exist, yet re-seeds their seeder
    try:
        ou.RNG.setSeed(int(rng.integers(1, 2**31 - 1)))
        # Errors only: the informed planners warn on every call that a constrained space is
        # "not metric" and that their sampler treats it as a real vector space.
        ou.setLogLevel(ou.LOG_ERROR)
        outcome = run_with_hard_deadline(
            partial(
                _solve,
                system,
                np.asarray(start, dtype=float),
                [np.asarray(g, dtype=float) for g in goals],
                planner,
                space,
                projector,
                time_limit_s,
                mode,
            ),
            float(time_limit_s) + OVERRUN_GRACE_S,
        )
    finally:
        ou.setLogLevel(previous_level)
    if outcome.value is not None:
        return outcome.value
    if outcome.killed:
        reason = (
            f"OMPL {planner} on {space} did not stop at its {time_limit_s:g} s time limit (stuck "
            f"in OMPL's own code); its worker process was stopped {OVERRUN_GRACE_S:g} s later"
        )
    else:
        reason = f"OMPL {planner} on {space} failed: {outcome.error}"
    return SearchResult(False, np.empty((0, AMBIENT_DIM)), reason, (), 0, 0, 0)


def _solve(
    system: CoupledSystem,
    start: np.ndarray,
    goals: list[np.ndarray],
    planner: str,
    space: str,
    projector: Projector,
    time_limit_s: float,
    mode: CheckerMode,
) -> SearchResult:
    m = system.model
    ambient = ob.RealVectorStateSpace(AMBIENT_DIM)
    bounds = ob.RealVectorBounds(AMBIENT_DIM)
    for i in range(AMBIENT_DIM):
        bounds.setLow(i, float(m.x_lower[i]))
        bounds.setHigh(i, float(m.x_upper[i]))
    ambient.setBounds(bounds)
    constraint = ContactOMPLConstraint(system, projector)

    if space == "projected":
        css = ob.ProjectedStateSpace(ambient, constraint)
        si = ob.ConstrainedSpaceInformation(css)
    elif space == "atlas":
        css = ob.AtlasStateSpace(ambient, constraint)
        si = ob.ConstrainedSpaceInformation(css)
    else:
        css = ob.TangentBundleStateSpace(ambient, constraint)
        si = ob.TangentBundleSpaceInformation(css)
    css.setDelta(DELTA)
    css.setLambda(LAMBDA)
    if space != "projected":
        css.setEpsilon(ATLAS_EPSILON)
        css.setRho(ATLAS_RHO)
        css.setAlpha(ATLAS_ALPHA)
        css.setExploration(ATLAS_EXPLORATION)

    ss = og.SimpleSetup(si)
    ss.setStateValidityChecker(_validity_checker(system, space != "tangent_bundle", mode))

    s0 = css.allocState()
    s0.copy(start.tolist())
    goal_states = []
    for g in goals:
        s = css.allocState()
        s.copy(g.tolist())
        goal_states.append(s)
    if space != "projected":
        css.anchorChart(s0)
        for s in goal_states:
            css.anchorChart(s)
    ss.setStartState(s0)
    goal = ob.GoalStates(si)
    for s in goal_states:
        goal.addState(s)
    ss.setGoal(goal)
    objective = ob.PathLengthOptimizationObjective(si)
    objective.setCostThreshold(objective.infiniteCost())  # any solution is good enough: stop
    ss.setOptimizationObjective(objective)
    ss.setPlanner(_make_planner(planner, si))
    ss.setup()

    constraint.deadline = time.perf_counter() + float(time_limit_s)
    status = ss.solve(float(time_limit_s))
    constraint.deadline = math.inf  # the path's interpolation below projects too
    exact = bool(status) and ss.haveExactSolutionPath()
    path_arr = np.empty((0, AMBIENT_DIM))
    if exact:
        path = ss.getSolutionPath()
        path.interpolate()
        path_arr = np.array([_state_array(s) for s in path.getStates()])
    tree_sizes: tuple[int, ...] = ()
    if planner not in _NO_PLANNER_DATA:
        data = ob.PlannerData(si)
        ss.getPlannerData(data)
        tree_sizes = (int(data.numVertices()),)
    reason = "" if exact else f"OMPL {planner} on {space}: {status.asString()}"
    result = SearchResult(
        exact,
        path_arr,
        reason,
        tree_sizes,
        constraint.projection_calls,
        constraint.projection_successes,
        0,
        {**mode.stats, "ompl_space": type(css).__name__},
    )
    ss.clear()
    css.clear()
    return result
