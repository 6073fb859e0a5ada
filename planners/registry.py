"""The planner registry: every planner `planners.plan` accepts, with what it accepts.

Each planner is registered with its own frozen options type, the spaces it plans in (the first is
its default), the projectors it can use, the checker modes its options may hold (``("off",)``: it
cannot use a learned checker) and the search that runs a validated query. `PlannerSpec.resolve`
turns an argument that does not apply to the planner into a typed error naming the argument.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from planners.checker_mode import CHECKER_MODES, StateChecker, checker_mode
from planners.crrtc import STEER_NAMES, CRRTConnect, CRRTConnectOptions
from planners.mppi import DEFAULT_TIME_LIMIT_S, MPPIPlanner
from planners.mppi_options import MPPIOptions
from planners.ompl_adapter import (
    OMPL_CHECKER_MODES,
    OMPL_PLANNERS,
    OMPL_SPACES,
    OMPLOptions,
    solve_ompl,
)
from planners.result import SearchResult
from toolkit import PROJECTOR_NAMES, ArgumentError, CoupledSystem, UnknownNameError
from toolkit.projectors import Projector
from toolkit.validity import MemoizedValidity

PlannerOptions = CRRTConnectOptions | MPPIOptions | OMPLOptions


@dataclass(frozen=True)
class SearchQuery:
    """A validated query, as every planner's search receives it.

    Attributes:
        system: The scene's coupled system.
        start: A valid start state (10,) [rad].
        goals: Valid goal states on the start's inverse-kinematics branch (at least one).
        space: One of the planner's spaces.
        projector: The query's projector.
        options: The planner's options, of its own type.
        checker: The learned checker of the options' checker mode, or None.
        validity: The query's memoized validity test (certification reuses it).
        rng: The planner's random generator.
        time_limit_s: Search time limit [s].
        allow_wrap: Whether the path may end at a goal robot angles whole turns away.
    """

    system: CoupledSystem
    start: np.ndarray
    goals: list[np.ndarray]
    space: str
    projector: Projector
    options: PlannerOptions
    checker: StateChecker | None
    validity: MemoizedValidity
    rng: np.random.Generator
    time_limit_s: float
    allow_wrap: bool


@dataclass(frozen=True)
class PlannerSpec:
    """One planner as `planners.plan` sees it.

    Attributes:
        name: The name ``plan(planner=...)`` and ``m4c plan --planner`` take.
        options_type: Its frozen options type; options of any other type are refused.
        spaces: The spaces it plans in; the first is the default.
        search: Runs a validated query.
        projectors: The projectors it can use.
        checker_modes: The checker modes its options may hold.
        default_time_limit_s: The time limit when none is given [s].
    """

    name: str
    options_type: type[PlannerOptions]
    spaces: tuple[str, ...]
    search: Callable[[SearchQuery], SearchResult]
    projectors: tuple[str, ...] = PROJECTOR_NAMES
    checker_modes: tuple[str, ...] = ("off",)
    default_time_limit_s: float = 10.0

    @property
    def uses_checker(self) -> bool:
        """Whether the planner can use a learned checker."""
        return self.checker_modes != ("off",)

    def options(self, checker_mode: str = "off") -> PlannerOptions:
        """The planner's default options with ``checker_mode``.

        Raises:
            UnknownNameError: the planner has no such checker mode.
        """
        if checker_mode not in self.checker_modes:
            raise UnknownNameError(
                f"checker mode for {self.name}", checker_mode, self.checker_modes
            )
        if checker_mode == "off":
            return self.options_type()
        return self.options_type(checker_mode=checker_mode)

    def resolve(
        self,
        space: str | None,
        projector: str,
        options: object,
        checker: StateChecker | None,
    ) -> tuple[str, PlannerOptions]:
        """The space and options a query runs with, the defaults filled in.

        Raises:
            UnknownNameError: a space or projector the planner does not have.
            ArgumentError: options of another planner's type; a checker for a planner that cannot
                use one; a checker mode other than ``off`` without a checker, or a checker with
                ``off``.
        """
        if options is not None and not isinstance(options, self.options_type):
            raise ArgumentError(
                "options",
                f"{self.name} takes {self.options_type.__name__}, got {type(options).__name__}",
            )
        opts = self.options_type() if options is None else options
        space = self.spaces[0] if space is None else space
        if space not in self.spaces:
            raise UnknownNameError(f"space for {self.name}", space, self.spaces)
        if projector not in self.projectors:
            raise UnknownNameError(f"projector for {self.name}", projector, self.projectors)
        if checker is not None and not self.uses_checker:
            raise ArgumentError("checker", f"{self.name} cannot use a learned checker")
        checker_mode(getattr(opts, "checker_mode", "off"), checker, self.checker_modes)
        return space, opts


def _search_crrtc(q: SearchQuery) -> SearchResult:
    crrtc = CRRTConnect(
        q.system,
        q.projector,
        q.options,
        steer=q.space,
        validity=q.validity,
        checker=q.checker,
        allow_wrap=q.allow_wrap,
    )
    return crrtc.solve(q.start, q.goals, q.rng, q.time_limit_s)


def _search_mppi(q: SearchQuery) -> SearchResult:
    mppi = MPPIPlanner(q.system, q.projector, q.options, validity=q.validity)
    return mppi.solve(q.start, q.goals, q.rng, q.time_limit_s)


def _search_ompl(planner: str, q: SearchQuery) -> SearchResult:
    return solve_ompl(
        q.system,
        q.start,
        q.goals,
        planner=planner,
        space=q.space,
        projector=q.projector,
        rng=q.rng,
        time_limit_s=q.time_limit_s,
        options=q.options,
        checker=q.checker,
    )


PLANNERS: dict[str, PlannerSpec] = {
    s.name: s
    for s in (
        PlannerSpec(
            "crrtc", CRRTConnectOptions, STEER_NAMES, _search_crrtc, checker_modes=CHECKER_MODES
        ),
        PlannerSpec(
            "mppi", MPPIOptions, ("joint",), _search_mppi, default_time_limit_s=DEFAULT_TIME_LIMIT_S
        ),
        *(
            PlannerSpec(
                name,
                OMPLOptions,
                OMPL_SPACES,
                partial(_search_ompl, name),
                checker_modes=OMPL_CHECKER_MODES,
            )
            for name in OMPL_PLANNERS
        ),
    )
}


def planner_names() -> tuple[str, ...]:
    """Every planner `planners.plan` accepts: ours, then the bound OMPL geometric planners."""
    return tuple(PLANNERS)


def planner_spec(name: str) -> PlannerSpec:
    """The registered planner ``name``.

    Raises:
        UnknownNameError: no planner of that name.
    """
    if name not in PLANNERS:
        raise UnknownNameError("planner", name, planner_names())
    return PLANNERS[name]


def all_of(field: str) -> tuple[str, ...]:
    """Every value of a tuple field (``spaces``, ``projectors``, ``checker_modes``) over the
    registry, in registry order."""
    return tuple(dict.fromkeys(v for s in PLANNERS.values() for v in getattr(s, field)))
