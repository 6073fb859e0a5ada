"""The OMPL adapter: constraint callbacks, in-place projection, one atlas plan, names, no leaks."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import pytest

from planners.goals import sample_goal
from planners.ompl_adapter import (
    OMPL_PLANNERS,
    OMPL_SPACES,
    OVERRUN_GRACE_S,
    ContactOMPLConstraint,
    solve_ompl,
)
from planners.plan import plan
from planners.result import certify_path
from toolkit import CoupledSystem, UnknownNameError

REPO = Path(__file__).resolve().parents[1]
N_STATES = 20


def _states(system: CoupledSystem, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = system.model
    return rng.uniform(m.x_lower, m.x_upper, size=(N_STATES, 10))


def test_names(supine: CoupledSystem) -> None:
    assert "RRTConnect" in OMPL_PLANNERS
    for name in OMPL_PLANNERS:
        assert issubclass(getattr(og, name), ob.Planner)
    x0 = supine.rest_state()
    built = []
    for space in OMPL_SPACES:  # each space is OMPL's constrained space of that name
        r = solve_ompl(
            supine,
            x0,
            [x0],
            planner="RRTConnect",
            space=space,
            projector=supine.projector("analytic"),
            rng=np.random.default_rng(0),
            time_limit_s=0.01,
        )
        built.append(r.stats["ompl_space"])
    assert built == [s.title().replace("_", "") + "StateSpace" for s in OMPL_SPACES]


def test_a_search_stuck_in_the_atlas_sampler_ends_at_its_time_limit(
    seated: CoupledSystem,
) -> None:
    """Seated, rest start, goal seed 7007, planner seed 7, dls, 1 s: before the worker process,
    OMPL's atlas sampler looped in native code for minutes (issue 10)."""
    goal = sample_goal(seated, np.random.default_rng(7007))
    t0 = time.perf_counter()
    r = plan(
        seated,
        seated.rest_state(),
        goal,
        planner="RRTConnect",
        projector="dls",
        time_limit_s=1.0,
        seed=7,
    )
    elapsed = time.perf_counter() - t0
    assert not r.success
    # Whether the sampler gets stuck depends on how many iterations fit in the second (machine
    # load): either way the query ends by the limit plus the grace.
    assert "did not stop at its 1 s time limit" in r.reason or "solution" in r.reason
    assert elapsed < 1.0 + OVERRUN_GRACE_S + 1.0  # setup and the goal's branch search aside


def test_function_and_jacobian_match_contact_constraint(supine: CoupledSystem) -> None:
    c = ContactOMPLConstraint(supine, supine.projector("dls"))
    assert (c.getAmbientDimension(), c.getCoDimension(), c.getManifoldDimension()) == (10, 6, 4)
    for x in _states(supine):
        out = np.full(6, np.nan)
        c.function(x, out)
        np.testing.assert_allclose(out, supine.constraint.residual(x), atol=1e-12)
        J = np.full((6, 10), np.nan)  # OMPL does not zero the buffer: every entry must be set
        ob.Constraint.jacobian(c, x, J)  # through the C++ dispatch
        np.testing.assert_allclose(J, supine.constraint.jacobian(x), atol=1e-12)
        assert ob.Constraint.distance(c, x) == pytest.approx(
            np.linalg.norm(supine.constraint.residual(x)), abs=1e-12
        )


@pytest.mark.parametrize("projector", ["analytic", "dls"])
def test_project_modifies_in_place_onto_the_manifold(supine: CoupledSystem, projector: str) -> None:
    c = ContactOMPLConstraint(supine, supine.projector(projector))
    rng = np.random.default_rng(1)
    x0 = supine.rest_state()
    done = 0
    for _ in range(10):
        x = x0 + rng.uniform(-0.05, 0.05, 10)
        arr = x.copy()
        ok = ob.Constraint.project(c, arr)  # C++ calls our override with a view of arr
        assert ok
        assert not np.array_equal(arr, x)
        assert np.linalg.norm(supine.constraint.residual(arr)) < 1e-5
        assert ob.Constraint.isSatisfied(c, arr)
        done += 1
    assert c.projection_calls == c.projection_successes == done


def test_atlas_rrtconnect_plan_is_certified(supine: CoupledSystem) -> None:
    x0 = supine.rest_state()
    g = sample_goal(supine, np.random.default_rng(1000))
    r = plan(supine, x0, g, planner="RRTConnect", space="atlas", seed=0, time_limit_s=10)
    assert r.success, r.reason
    assert r.planner == "RRTConnect" and r.space == "atlas"
    np.testing.assert_allclose(r.path[0], x0, atol=1e-9)
    np.testing.assert_allclose(r.path[-1][6:], g[6:], atol=1e-9)
    assert certify_path(supine, r.path).ok


def test_solve_ompl_returns_the_raw_path(supine: CoupledSystem) -> None:
    x0 = supine.rest_state()
    g = sample_goal(supine, np.random.default_rng(1000))
    r = solve_ompl(
        supine,
        x0,
        [g],
        planner="RRTConnect",
        space="tangent_bundle",
        projector=supine.projector("analytic"),
        rng=np.random.default_rng(0),
        time_limit_s=10,
    )
    assert r.success, r.reason
    assert r.path.ndim == 2 and r.path.shape[1] == 10
    np.testing.assert_allclose(r.path[0], x0, atol=1e-9)
    np.testing.assert_allclose(r.path[-1], g, atol=1e-9)
    assert all(np.linalg.norm(supine.constraint.residual(x)) < 1e-4 for x in r.path)


def test_unknown_planner_or_space_raises(supine: CoupledSystem) -> None:
    x0 = supine.rest_state()
    kw = {
        "projector": supine.projector("analytic"),
        "rng": np.random.default_rng(0),
        "time_limit_s": 1.0,
    }
    with pytest.raises(UnknownNameError) as e:
        solve_ompl(supine, x0, [x0], planner="NoSuchPlanner", space="atlas", **kw)
    assert e.value.known == OMPL_PLANNERS
    with pytest.raises(UnknownNameError) as e:
        solve_ompl(supine, x0, [x0], planner="RRTConnect", space="chart", **kw)
    assert e.value.known == OMPL_SPACES
    with pytest.raises(UnknownNameError):
        plan(supine, x0, x0, planner="RRTConnect", space="no_such_space", time_limit_s=1.0)
    with pytest.raises(UnknownNameError):
        plan(supine, x0, x0, planner="AORRTC", time_limit_s=1.0)


LEAK_SCRIPT = """
import numpy as np
from toolkit import CoupledSystem
from planners.plan import plan
from planners.goals import sample_goal
S = CoupledSystem('supine')
x0 = S.rest_state()
g = sample_goal(S, np.random.default_rng(1000))
for planner, space, t in [('RRTConnect', 'atlas', 10), ('PRM', 'tangent_bundle', 10),
                          ('BITstar', 'atlas', 10), ('RRTConnect', 'projected', 0.3)]:
    r = plan(S, x0, g, planner=planner, space=space, projector='dls', seed=0, time_limit_s=t)
    print(planner, space, r.success)
"""


def test_no_nanobind_leak_at_exit() -> None:
    proc = subprocess.run(
        [sys.executable, "-c", LEAK_SCRIPT],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "leaked" not in proc.stderr, proc.stderr
    lines = proc.stdout.split("\n")
    assert "RRTConnect atlas True" in lines, proc.stdout
    assert "PRM tangent_bundle True" in lines, proc.stdout


def _atlas_plan_in_a_worker(goal_seed: int) -> tuple[bool, str, bool]:
    system = CoupledSystem("supine")
    goal = sample_goal(system, np.random.default_rng(goal_seed))
    r = plan(system, system.rest_state(), goal, planner="RRTConnect", space="atlas", seed=0)
    return r.success, r.reason, multiprocessing.current_process().daemon


def test_an_ompl_planner_plans_from_a_pool_worker() -> None:
    """A `multiprocessing.Pool` worker is daemonic, and may not start `Process`es: the guarded
    OMPL search forks its own worker, so it plans there as anywhere."""
    with multiprocessing.get_context("fork").Pool(1) as pool:
        solved, reason, daemonic = pool.apply(_atlas_plan_in_a_worker, (1000,))
    assert daemonic and solved, reason
