"""Properties of the contact constraint, the projectors and the validity test, on states that
Hypothesis draws (the ``ci`` profile, active where ``CI`` is set, draws the same ones every run).

- Any finite state within the joint bounds gives a finite residual and Jacobian, and the residual
  agrees with plain Pinocchio on the exported URDF.
- A projection either succeeds within its tolerance and the joint limits (both measured on the
  exported URDF), or says why with one of `FAILURE_REASONS`; it never raises for a finite state.
- The validity test gives one of `REASONS` for any finite state, the limit reasons exactly when a
  joint is outside its bounds.
- NaN, inf, wrong shapes and non-numbers raise `StateError` from every one of them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from toolkit import JOINT_NAMES, PROJECTOR_NAMES, CoupledSystem, StateError, export_urdf
from toolkit.projectors import FAILURE_REASONS
from toolkit.validity import REASONS, MemoizedValidity

N = len(JOINT_NAMES)
FAST = settings(max_examples=40, deadline=None)
SLOW = settings(max_examples=15, deadline=None)  # a projection or a URDF model per example
AGREE = 1e-9  # residual against the exported URDF [m, rad]


@pytest.fixture(scope="module", params=["supine", "seated"])
def system(request: pytest.FixtureRequest) -> CoupledSystem:
    return request.getfixturevalue(request.param)


@pytest.fixture(scope="module")
def urdf(system: CoupledSystem, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The system as `export_urdf` writes it: the independent reference."""
    return export_urdf(system.scene, tmp_path_factory.mktemp("urdf") / f"{system.scene.name}.urdf")


def states(system: CoupledSystem, margin_rad: float = 0.0) -> st.SearchStrategy[np.ndarray]:
    """States whose every joint lies within its bounds widened by ``margin_rad`` on each side."""
    lo, hi = system.model.x_lower - margin_rad, system.model.x_upper + margin_rad
    joints = [st.floats(float(a), float(b), allow_nan=False) for a, b in zip(lo, hi, strict=True)]
    return st.tuples(*joints).map(lambda t: np.array(t, dtype=float))


def _arrays(shape: tuple[int, ...]) -> st.SearchStrategy[np.ndarray]:
    n = int(np.prod(shape))
    values = st.lists(st.floats(-10.0, 10.0), min_size=n, max_size=n)
    return values.map(lambda v: np.array(v, dtype=float).reshape(shape))


def _with_non_finite(x: np.ndarray, index: int, value: float) -> np.ndarray:
    y = x.copy()
    y[index] = value
    return y


MALFORMED = st.one_of(
    st.builds(
        _with_non_finite,
        _arrays((N,)),
        st.integers(0, N - 1),
        st.sampled_from([np.nan, np.inf, -np.inf]),
    ),
    st.integers(0, 3 * N).filter(lambda n: n != N).flatmap(lambda n: _arrays((n,))),
    st.sampled_from([(N, 1), (1, N), (2, N), (N, N)]).flatmap(_arrays),
    st.sampled_from(["not a state", None, [None] * N, ["0"] * (N - 1) + ["x"]]),
)


def _entry_points(system: CoupledSystem) -> dict[str, Callable[[object], object]]:
    c, v = system.constraint, system.validity
    points: dict[str, Callable[[object], object]] = {
        "residual": c.residual,
        "jacobian": c.jacobian,
        "residual_and_jacobian": c.residual_and_jacobian,
        "error": c.error,
        "relative_transform": c.relative_transform,
        "validity.is_valid": v.is_valid,
        "validity.within_limits": v.within_limits,
        "memoized.is_valid": MemoizedValidity(v).is_valid,
        "system.is_valid": system.is_valid,
    }
    for name in PROJECTOR_NAMES:
        points[f"{name}.project"] = system.projector(name).project
    return points


# -- constraint ---------------------------------------------------------------------------------
@FAST
@given(data=st.data())
def test_residual_and_jacobian_finite_within_bounds(system: CoupledSystem, data) -> None:
    x = data.draw(states(system))
    c = system.constraint
    r, J = c.residual(x), c.jacobian(x)
    assert r.shape == (6,) and J.shape == (6, N)
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(J))
    r2, J2 = c.residual_and_jacobian(x)
    np.testing.assert_allclose(r2, r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J2, J, rtol=0, atol=1e-12)
    err = c.error(x)
    assert err.pos_m == pytest.approx(np.linalg.norm(r[:3]), abs=1e-15)
    assert err.rot_rad == pytest.approx(np.linalg.norm(r[3:]), abs=1e-15)


@SLOW
@given(data=st.data())
def test_residual_agrees_with_exported_urdf(
    system: CoupledSystem, urdf: Path, pinocchio_check, data
) -> None:
    x = data.draw(states(system))
    ref_pos_m, ref_rot_rad, ref_excess_rad = pinocchio_check(urdf, JOINT_NAMES, x[None])
    err = system.constraint.error(x)
    assert abs(err.pos_m - ref_pos_m) <= AGREE
    assert abs(err.rot_rad - ref_rot_rad) <= AGREE
    assert ref_excess_rad <= 0.0  # the strategy's bounds are the URDF's limits


# -- projectors ---------------------------------------------------------------------------------
@SLOW
@pytest.mark.parametrize("name", PROJECTOR_NAMES)
@given(data=st.data())
def test_projection_succeeds_within_tolerance_and_limits_or_says_why(
    system: CoupledSystem, urdf: Path, pinocchio_check, name: str, data
) -> None:
    x = data.draw(states(system, margin_rad=1.0))
    projector = system.projector(name)
    r = projector.project(x)
    assert r.x.shape == (N,) and np.all(np.isfinite(r.x))
    err = system.constraint.error(r.x)
    assert (r.residual_pos_m, r.residual_rot_rad) == (err.pos_m, err.rot_rad)
    if r.success:
        assert r.reason == ""
        pos_m, rot_rad, excess_rad = pinocchio_check(urdf, JOINT_NAMES, r.x[None])
        assert pos_m <= projector.tol_pos_m + AGREE
        assert rot_rad <= projector.tol_rot_rad + AGREE
        assert excess_rad <= 0.0
    else:
        assert r.reason in FAILURE_REASONS
        if r.reason == "not_converged":
            assert err.pos_m > projector.tol_pos_m or err.rot_rad > projector.tol_rot_rad


# -- validity -----------------------------------------------------------------------------------
@FAST
@given(data=st.data())
def test_validity_reason_for_any_finite_state(system: CoupledSystem, data) -> None:
    x = data.draw(states(system, margin_rad=0.5))
    m = system.model
    v = system.validity.is_valid(x)
    assert v.reason in REASONS and v.valid == (v.reason == "ok")
    outside = np.flatnonzero((x < m.x_lower) | (x > m.x_upper))
    if outside.size:
        assert v.reason == ("robot_limits" if outside[0] < 6 else "human_rom")
        assert JOINT_NAMES[outside[0]] in v.detail
        return
    assert v.reason not in ("robot_limits", "human_rom")
    err = system.constraint.error(x)
    assert (v.contact_pos_m, v.contact_rot_rad) == (err.pos_m, err.rot_rad)
    tol = system.scene.tolerances
    within = err.pos_m <= tol.contact_pos_m and err.rot_rad <= tol.contact_rot_rad
    assert (v.reason == "contact_residual") == (not within)
    assert MemoizedValidity(system.validity).is_valid(x) == v


@FAST
@given(data=st.data())
def test_validity_on_the_manifold_is_contact_clean(system: CoupledSystem, data) -> None:
    """Projected states pass the contact test: only limits or collisions can fail them."""
    x = data.draw(states(system))
    r = system.projector("analytic").project(x)
    assume(r.success)
    assert system.validity.is_valid(r.x).reason in ("ok", "collision")


# -- malformed states ---------------------------------------------------------------------------
@FAST
@given(bad=MALFORMED)
def test_malformed_states_raise_state_error(system: CoupledSystem, bad: object) -> None:
    for where, call in _entry_points(system).items():
        with pytest.raises(StateError) as info:
            call(bad)
        assert info.value.name == "x", where
