"""How a learned checker takes part in a search: one small strategy object per checker mode.

- ``off``: the checker takes no part.
- ``filter``: each sample is projected and analytically validated as always, and the checker may
  only reject it.
- ``learned``: the checker replaces the analytical validity test while searching: samples are
  projected, then accepted by the checker, and edges are judged by the checker in one batch; the
  analytical check still certifies the returned path.
- ``bias``: project several candidate samples and extend toward the one the checker rates most
  likely valid, rejecting none.

Projection stays mandatory in every mode: the checker never sees a state off the manifold. Each
mode counts what it did in ``stats`` (``checker_states``, ``offered``, ``checker_accepted``,
``checker_rejected``, ``analytic_rejected``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from toolkit import ArgumentError, UnknownNameError


class StateChecker(Protocol):
    """A learned validity model as the planner sees it (implemented in ``learn``)."""

    threshold: float

    def probability(self, x: np.ndarray) -> np.ndarray:
        """Predicted probability (N,) that each state of ``x`` (N, 10) is valid."""
        ...


class SampleSource(Protocol):
    """What a mode needs from a sampling search (implemented by `CRRTConnect`)."""

    def sample(self, rng: np.random.Generator, rest: np.ndarray) -> np.ndarray | None: ...

    def project_sample(self, target: np.ndarray, near: np.ndarray) -> np.ndarray | None: ...

    def valid(self, x: np.ndarray) -> bool: ...


class CheckerMode:
    """``off``: samples pass as drawn, states as the analytical test judges them."""

    name = "off"
    judges_edges = False  # True when the checker, not the analytical test, judges edges

    def __init__(self, checker: StateChecker | None = None, bias_candidates: int = 1) -> None:
        self.checker = checker
        self.bias_candidates = bias_candidates
        self.stats: dict[str, float] = {}

    def count(self, key: str, n: float = 1) -> None:
        self.stats[key] = self.stats.get(key, 0) + n

    def accepts(self, x: np.ndarray) -> np.ndarray:
        """The checker's verdict (N,) on states ``x`` (N, 10)."""
        assert self.checker is not None
        self.count("checker_states", len(x))
        return self.checker.probability(x) >= self.checker.threshold

    def admits(self, x: np.ndarray, valid: Callable[[np.ndarray], bool]) -> bool:
        """The mode's verdict on one state on the manifold, ``valid`` being the analytical test."""
        return valid(x)

    def target(
        self, target: np.ndarray, near: np.ndarray, search: SampleSource, rng: np.random.Generator
    ) -> np.ndarray | None:
        """The sample to extend toward from ``near``, or None when the mode rejects it."""
        return target

    def edge(self, waypoints: list[np.ndarray]) -> list[np.ndarray]:
        """An edge's waypoints up to the first one the mode rejects (all, unless `judges_edges`)."""
        return waypoints


class FilterMode(CheckerMode):
    """``filter``: the analytical test first, then the checker may reject."""

    name = "filter"

    def _checker_admits(self, x: np.ndarray) -> bool:
        self.count("offered")
        ok = bool(self.accepts(x[None])[0])
        self.count("checker_accepted" if ok else "checker_rejected")
        return ok

    def admits(self, x: np.ndarray, valid: Callable[[np.ndarray], bool]) -> bool:
        if not valid(x):
            self.count("analytic_rejected")
            return False
        return self._checker_admits(x)

    def target(
        self, target: np.ndarray, near: np.ndarray, search: SampleSource, rng: np.random.Generator
    ) -> np.ndarray | None:
        projected = search.project_sample(target, near)
        if projected is None or not self.admits(projected, search.valid):
            return None
        return projected


class LearnedMode(FilterMode):
    """``learned``: the checker replaces the analytical test, on samples and edges."""

    name = "learned"
    judges_edges = True

    def admits(self, x: np.ndarray, valid: Callable[[np.ndarray], bool]) -> bool:
        return self._checker_admits(x)

    def edge(self, waypoints: list[np.ndarray]) -> list[np.ndarray]:
        if not waypoints:
            return waypoints
        ok = self.accepts(np.array(waypoints))  # the whole edge in one batch
        return waypoints[: len(waypoints) if ok.all() else int(np.argmin(ok))]


class BiasMode(CheckerMode):
    """``bias``: the most likely valid of ``bias_candidates`` projected samples, none rejected."""

    name = "bias"

    def target(
        self, target: np.ndarray, near: np.ndarray, search: SampleSource, rng: np.random.Generator
    ) -> np.ndarray | None:
        assert self.checker is not None
        cands = [target] + [search.sample(rng, near) for _ in range(self.bias_candidates - 1)]
        projected = [
            p for c in cands if c is not None and (p := search.project_sample(c, near)) is not None
        ]
        if not projected:
            return None
        probs = self.checker.probability(np.array(projected))
        self.count("checker_states", len(projected))
        return projected[int(np.argmax(probs))]


MODES: dict[str, type[CheckerMode]] = {
    m.name: m for m in (BiasMode, FilterMode, LearnedMode, CheckerMode)
}
CHECKER_MODES: tuple[str, ...] = tuple(MODES)


def checker_mode(
    name: str,
    checker: StateChecker | None,
    known: tuple[str, ...] = CHECKER_MODES,
    bias_candidates: int = 1,
) -> CheckerMode:
    """The strategy of checker mode ``name`` (one of ``known``, the modes a planner supports).

    Raises:
        UnknownNameError: ``name`` is not one of ``known``.
        ArgumentError: a mode other than ``off`` without a checker, or a checker with ``off``
            (it would be ignored).
    """
    if name not in known:
        raise UnknownNameError("checker mode", name, known)
    if name != "off" and checker is None:
        raise ArgumentError("checker", f"checker mode {name!r} needs a checker")
    if name == "off" and checker is not None:
        raise ArgumentError(
            "checker", "given, but the checker mode is 'off', so it would be ignored"
        )
    return MODES[name](checker, bias_candidates)
