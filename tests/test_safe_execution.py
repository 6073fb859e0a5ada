"""Safe execution: the monitor's actions, force limiting, repair from the physical state, slip,
the start as given, a record that agrees with itself, timed paths checked between waypoints.

Each action is triggered by a constructed disturbance, and where the action is what keeps the
task safe, the same task with the action switched off (the scene's thresholds moved out of
reach) is shown to fail.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from eval.cli import EXIT_USAGE, main
from planners.execution import (
    ExecutionContext,
    Push,
    certify_correction,
    correct,
    estimate_slip,
    execute,
    reconnect,
    timed_path,
)
from planners.execution.actions import ABORT, HOLD, REGRASP_ESTIMATE, REPAIR, YIELD
from planners.execution.repair import RECONNECT_OFFSETS
from planners.goals import sample_goal
from planners.plan import plan
from toolkit import (
    CoupledSystem,
    OffManifoldError,
    SceneError,
    TimingError,
    UnknownNameError,
    load_scene,
)
from toolkit.battery import load_battery, load_person
from toolkit.physics import Disturbance, Simulation

RESIST_SEED = 1  # a supine task the resisting person would push past the limit
RECORD_SEED = 404  # a short seated task


def _with(system: CoupledSystem, **execution) -> CoupledSystem:
    scene = system.scene
    spec = dataclasses.replace(scene.execution, **execution)
    return CoupledSystem(dataclasses.replace(scene, execution=spec))


def _condition(scene: str, name: str) -> CoupledSystem:
    return CoupledSystem(load_battery("clinical").condition(name).apply(load_scene(scene)))


def _past_range(system: CoupledSystem, amounts: tuple[float, ...]) -> tuple[list, int]:
    """States that can exist: an arm joint past its range by each of ``amounts`` [rad], the
    robot holding the arm, nothing colliding (built from sampled goals near a limit)."""
    m = system.model
    proj = system.projector("analytic")
    rng = np.random.default_rng(5)
    for _ in range(200):
        w = sample_goal(system, rng)
        j = 6 + int(np.argmin(np.minimum(w[6:] - m.x_lower[6:], m.x_upper[6:] - w[6:])))
        up = m.x_upper[j] - w[j] < w[j] - m.x_lower[j]
        out = []
        for a in amounts:
            x = w.copy()
            x[j] = m.x_upper[j] + a if up else m.x_lower[j] - a
            q_R, _ = proj.robot_for_arm(x[6:], w[:6])
            if q_R is None or np.abs(q_R - w[:6]).max() > 0.2:
                break
            x[:6] = q_R
            if m.first_collision(x) is not None:
                break
            out.append(x)
        if len(out) == len(amounts):
            return out, j
    pytest.fail("no collision-free state past the range")


@pytest.fixture(scope="module")
def short(supine: CoupledSystem):
    """A short supine query (goal seed 1) and its certified plan."""
    goal = sample_goal(supine, np.random.default_rng(1))
    r = plan(supine, supine.rest_state(), goal, seed=1)
    assert r.success, r.reason
    return goal, r.path


# ---- repair from the physical state


def test_a_correction_moves_the_robot_only_and_never_raises_the_residual(supine, short) -> None:
    _, path = short
    x = path[len(path) // 2].copy()
    x[:6] += np.array([0.02, -0.015, 0.01, 0.0, 0.02, -0.01])  # the robot drifted off
    c = correct(supine, supine, x, 0.1)
    assert c.success, c.reason
    np.testing.assert_array_equal(c.path[0], x)  # it starts where the robot is
    np.testing.assert_array_equal(c.path[:, 6:], np.repeat(x[None, 6:], len(c.path), 0))
    assert not c.recovered_rom
    # independent of certify_correction: Pinocchio's residual along it never exceeds the start's
    errs = [supine.constraint.error(w).pos_m for w in c.path]
    assert max(errs) <= errs[0] + 1e-9
    assert supine.validity.is_valid(c.end).valid
    assert np.abs(np.diff(c.path, axis=0)).max() <= supine.scene.tolerances.max_step_rad + 1e-9


def test_an_arm_past_its_range_is_brought_back_along_a_certified_path(supine) -> None:
    """The repair never clips the person's joints: the path starts at the measured
    out-of-range state and the overshoot only falls along it."""
    m = supine.model
    (x,), j = _past_range(supine, (0.03,))
    planning = ExecutionContext.of(supine).planning
    c = correct(supine, planning, x, 0.2)
    assert c.success, c.reason
    assert c.recovered_rom
    np.testing.assert_array_equal(c.path[0], x)
    over = [max(0.0, m.x_lower[j] - w[j], w[j] - m.x_upper[j]) for w in c.path]
    assert over[0] == pytest.approx(0.03) and over[-1] == 0.0
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(over))
    assert planning.model.x_lower[j] <= c.end[j] <= planning.model.x_upper[j]
    assert all(supine.constraint.error(w).pos_m <= 1e-3 for w in c.path)


def test_certify_correction_refuses_what_a_correction_must_not_do(supine, short) -> None:
    _, path = short
    a = path[5]
    away = a.copy()
    away[:6] += 0.01  # on the manifold, then off it: the residual grows
    cert = certify_correction(supine, np.stack([a, away]))
    assert not cert.ok and "grows" in cert.reason
    (b, c), _ = _past_range(supine, (0.01, 0.02))  # then further past the range
    cert = certify_correction(supine, np.stack([b, c]))
    assert not cert.ok and "further past its range" in cert.reason


def test_reconnection_joins_the_remaining_plan_by_a_certified_segment(supine, short) -> None:
    _, path = short
    start = path[10].copy()
    start[6:] += 0.02  # the arm was pushed a little
    q_R, _ = supine.projector("analytic").robot_for_arm(start[6:], start[:6])
    start[:6] = q_R
    joined = reconnect(supine, start, path[8:])
    assert joined is not None
    segment, tail = joined
    np.testing.assert_array_equal(segment[0], start)
    np.testing.assert_array_equal(segment[-1], tail[0])
    np.testing.assert_array_equal(tail[-1], path[-1])
    k = len(path) - len(tail)
    np.testing.assert_array_equal(tail, path[k:])  # the plan's own waypoints from there on
    assert all(supine.validity.is_valid(w).valid for w in segment)
    assert np.abs(np.diff(segment, axis=0)).max() <= supine.scene.tolerances.max_step_rad + 1e-9


# ---- the start is the start


def test_an_off_manifold_start_is_refused_unless_projection_is_asked_for(supine, short) -> None:
    goal, _ = short
    start = supine.rest_state() + 0.01
    with pytest.raises(OffManifoldError) as err:
        plan(supine, start, goal, seed=1)
    e = err.value
    assert e.contact_pos_m > supine.scene.tolerances.contact_pos_m
    assert np.isfinite(e.nearest_change_rad) and "project_start" in str(e)
    r = plan(supine, start, goal, seed=1, project_start=True)
    assert r.success
    change = float(np.abs(r.path[0] - start).max())
    assert r.stats["start_change_rad"] == pytest.approx(change)
    with pytest.raises(OffManifoldError):
        execute(supine, start, goal, seed=1, disturbance="none")


def test_m4c_plan_refuses_an_off_manifold_start(supine, capsys) -> None:
    start = ",".join(str(v) for v in supine.rest_state() + 0.01)
    assert main(["plan", "--scene", "supine", f"--start={start}"]) == EXIT_USAGE
    assert "--project-start" in capsys.readouterr().err
    assert main(["plan", "--scene", "supine", f"--start={start}", "--project-start", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stats"]["start_change_rad"] == pytest.approx(
        float(np.abs(np.array(out["path"][0]) - (supine.rest_state() + 0.01)).max())
    )


# ---- disturbances, batteries and persons as data


def test_disturbances_combine_and_unknown_ones_are_refused(supine) -> None:
    spec = supine.scene.disturbances
    v = np.array([0.0, 0.0, 0.0, -1.0])  # the elbow extends at 1 rad/s
    elbow = spec.spasticity_threshold_rad - 0.1
    parts = [
        Disturbance(n, spec, 1.0, np.random.default_rng(3)).arm_torque_nm(0.3, v, elbow)
        for n in ("tremor", "spasticity")
    ]
    both = Disturbance("tremor+spasticity", spec, 1.0, np.random.default_rng(3))
    np.testing.assert_allclose(both.arm_torque_nm(0.3, v, elbow), parts[0] + parts[1])
    # the reflex: its threshold rises with the stretch speed (slope x speed) on top of damping
    reflex = spec.spasticity_reflex_stiffness_nm_rad * (0.1 + spec.spasticity_threshold_slope_s)
    assert parts[1][3] == pytest.approx(spec.spasticity_damping_nms_rad + reflex)
    for bad in ("quake", "tremor+quake", "none+tremor"):
        with pytest.raises(UnknownNameError):
            Disturbance(bad, spec, 1.0, np.random.default_rng(0))


@pytest.mark.parametrize("scene_name", ["supine", "seated"])
def test_spasticity_reproduces_the_measured_elbow_resistance(scene_name) -> None:
    """The source's protocol (Sci Rep 2017, PMC5345015): the elbow, at rest, is extended 50 deg
    at a constant 5 or 100 deg/s; the peak resisting torque was 2.82 +- 0.41 and 6.28 +- 1.01
    N m in 14 persons with chronic hemiplegia. The model's arm rests at the reflex's static
    threshold (no reflex at rest, the strongest start the protocol allows). Checked for the
    scene's defaults and the battery's condition, and the battery's stress condition is above
    the measured range at both speeds."""
    scene = load_scene(scene_name)
    battery = load_battery("clinical")

    def peak_nm(spec, speed_deg_s: float) -> float:
        v = math.radians(speed_deg_s)
        disturbance = Disturbance("spasticity", spec, 1.0, np.random.default_rng(0))
        rest = spec.spasticity_threshold_rad
        elbows = rest - np.linspace(0.0, math.radians(50.0), 201)
        velocity = np.array([0.0, 0.0, 0.0, -v])  # extension: the flexors stretch
        return max(disturbance.arm_torque_nm(0.0, velocity, e)[3] for e in elbows)

    for spec in (scene.disturbances, battery.condition("spasticity").apply(scene).disturbances):
        assert abs(peak_nm(spec, 5.0) - 2.82) <= 0.41
        assert abs(peak_nm(spec, 100.0) - 6.28) <= 1.01
    stress = battery.condition("spasticity 5x the measured").apply(scene).disturbances
    assert peak_nm(stress, 5.0) > 2.82 + 0.41 and peak_nm(stress, 100.0) > 6.28 + 1.01


def test_battery_conditions_and_persons_apply_as_data(tmp_path) -> None:
    scene = load_scene("supine")
    battery = load_battery("clinical")
    c = battery.condition("resistance 30 N m")
    assert c.apply(scene).disturbances.resist_torque_nm == 30.0
    assert scene.disturbances.resist_torque_nm == 2.0  # the scene itself is unchanged
    big = battery.condition("111 kg person, resistance 20 N m").apply(scene)
    p95 = load_person("p95_man")
    assert big.physics.body_mass_kg == p95.body_mass_kg
    assert big.human.upper_arm_length_m == p95.upper_arm_length_m
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "b"\ndescription = "d"\n[[conditions]]\nname = "x"\ndisturbance = "tremor"\n'
        "tremor_torque_nn = 3.0\n"
    )
    with pytest.raises(SceneError, match="tremor_torque_nn"):
        load_battery(str(bad))
    bad.write_text(
        'name = "b"\ndescription = "d"\n[[conditions]]\nname = "x"\ndisturbance = "tremor"\n'
        "tremor_torque_nm = -3.0\n"
    )
    with pytest.raises(SceneError, match="tremor_torque_nm"):
        battery = load_battery(str(bad))
        battery.conditions[0].apply(scene)


def test_two_simulations_of_one_model_do_not_interfere(supine) -> None:
    ctx = ExecutionContext.of(supine)
    before = ctx.physics.model.eq_data.copy()
    spec = dataclasses.replace(supine.scene.disturbances, slip_rate_m_s=0.01, slip_max_m=0.01)
    slipping = Simulation(ctx.physics, Disturbance("slip", spec, 1.0, np.random.default_rng(0)))
    still = Simulation(ctx.physics, Disturbance("none", spec, 1.0, np.random.default_rng(0)))
    x = supine.rest_state()
    for sim in (slipping, still):
        sim.reset(x)
    for _ in range(500):
        for sim in (slipping, still):
            sim.step(x[:6], np.zeros(6))
    assert slipping.slip_m == pytest.approx(0.01, abs=1e-4)
    assert still.slip_m == 0.0 and still.grasp_residual()[0] < 2e-4
    np.testing.assert_array_equal(ctx.physics.model.eq_data, before)
    # the cuff sensor reads the slide along the forearm: the estimate is the simulated slip
    est = estimate_slip(slipping.grasp_offset_in_robot_frame_m(), ctx.grasp_distance_m)
    assert est.slip_m == pytest.approx(slipping.slip_m, abs=5e-4)
    assert est.grasp_distance_m == pytest.approx(ctx.grasp_distance_m - est.slip_m)
    mujoco.mj_forward(slipping.model, slipping.data)


def test_the_integral_action_does_not_wind_up_against_a_push(supine) -> None:
    """A person's push held by the robot for 0.3 s: integrating it winds the integral action
    up, and once the push stops the robot drives on past its target (toward where the person
    pushed from); frozen while the person pushes (as the executor does above the slow-down
    force), the robot stays at its target."""
    ctx = ExecutionContext.of(supine)
    x = supine.rest_state()
    spec = supine.scene.disturbances
    elbow = np.zeros(10)
    elbow[9] = 20.0  # [N m]

    def after_push(freeze: bool) -> float:
        sim = Simulation(ctx.physics, Disturbance("none", spec, 1.0, np.random.default_rng(0)))
        sim.reset(x)
        for _ in range(250):  # 0.5 s: the integral takes up the arm's weight
            sim.step(x[:6], np.zeros(6))
        start = sim.time_s
        sim.push = (start, start + 0.3, elbow)
        for _ in range(150):
            sim.step(x[:6], np.zeros(6), integrate=not freeze)
        pushed = sim.robot_position() - x[:6]  # where the push deflected it
        unit = pushed / np.linalg.norm(pushed)
        beyond = 0.0
        for _ in range(150):  # the 0.3 s after the push: how far it goes the other way
            sim.step(x[:6], np.zeros(6))
            beyond = max(beyond, -float((sim.robot_position() - x[:6]) @ unit))
        return beyond

    wound, frozen = after_push(False), after_push(True)
    assert wound > 3.0 * frozen, (wound, frozen)


@pytest.mark.parametrize(
    "reading",
    [
        "rotation 0.3 rad below its range",
        # flexion 0.2 rad below and rotation 0.22 above at the gimbal (a resisted seated run):
        # sliding along the singular direction puts neither inside; the nearest is 2.05 mrad
        # away, where the slide's corner alone had found 3.65
        "flexion below and rotation above",
    ],
)
def test_the_shoulder_nearest_inside_its_range_agrees_with_a_second_solver(supine, reading) -> None:
    """Near the shoulder's gimbal, an orientation a few milliradians out of range can read as
    angles a tenth of a radian out along the singular direction: clipping them turns the arm
    far, the nearest in-range angles do not. Checked against SciPy's bounded minimiser from
    many starts."""
    from scipy.optimize import minimize

    from toolkit.physics.shoulder import ShoulderAngles

    m = supine.model
    lo, hi = m.x_lower[6:9], m.x_upper[6:9]
    sh = ShoulderAngles(m.tree)
    out = {
        "rotation 0.3 rad below its range": np.array([0.5, np.pi / 2 + 0.01, lo[2] - 0.3]),
        "flexion below and rotation above": np.array([-1.24935809, 1.55435667, 1.79462077]),
    }[reading]
    target = sh.rotation(out)
    q, err = sh.nearest_inside(out, lo, hi)
    assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
    assert err == pytest.approx(np.linalg.norm(pin.log3(sh.rotation(q).T @ target)), abs=1e-9)

    def cost(a):
        return float(np.linalg.norm(pin.log3(sh.rotation(a).T @ target)) ** 2)

    rng = np.random.default_rng(0)
    starts = [np.clip(out, lo, hi)] + [lo + (hi - lo) * rng.random(3) for _ in range(20)]
    best = min(
        minimize(cost, s0, bounds=list(zip(lo, hi, strict=True)), method="L-BFGS-B").fun
        for s0 in starts
    )
    assert err <= np.sqrt(best) + 1e-5
    assert err < 0.02  # a few hundredths of a radian near the gimbal: a small turn ...
    clipped = np.linalg.norm(pin.log3(sh.rotation(np.clip(out, lo, hi)).T @ target))
    assert clipped > 5.0 * err  # ... clipping the reading would turn it far more


def test_an_orientation_inside_the_range_reads_as_inside_from_a_reference_a_turn_away(
    supine,
) -> None:
    """Near the gimbal the same orientation is flexion and rotation split another way or a
    whole turn apart: a reading anchored to a reference half a turn off in each (as a plan's at
    90 degrees of abduction is after a tremor) must still find the angles inside the range (it
    read 2.9 mrad "past its range" for an arm inside it, seated seed 40, tremor 3 N m)."""
    from toolkit.physics.shoulder import IN_RANGE_RAD, ShoulderAngles

    m = supine.model
    lo, hi = m.x_lower[6:9], m.x_upper[6:9]
    sh = ShoulderAngles(m.tree)
    rng = np.random.default_rng(3)
    for _ in range(30):
        inside = np.clip(lo + (hi - lo) * rng.random(3), lo + 0.05, hi - 0.05)
        inside[1] = np.pi / 2 + rng.normal(0.0, 0.02)
        reference = inside + np.array([np.pi, 0.0, -np.pi]) * rng.choice([-1, 1])
        reference += rng.normal(0.0, 0.05, 3)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, sh.rotation(inside).reshape(-1))
        q = sh.angles(quat, reference, lo, hi)
        assert sh.range_error_rad <= IN_RANGE_RAD, (inside, reference, sh.range_error_rad)
        assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
        assert np.linalg.norm(pin.log3(sh.rotation(q).T @ sh.rotation(inside))) <= IN_RANGE_RAD


# ---- timed paths checked between waypoints


def test_a_timed_path_is_valid_between_its_waypoints(supine, short) -> None:
    _, path = short
    coarse = path[::4] if len(path) % 4 == 1 else np.vstack([path[::4], path[-1]])
    traj = timed_path(supine, coarse)
    # every sample, one by one (not the batch the check used)
    assert all(supine.validity.is_valid(x).valid for x in traj.positions)


def test_a_timed_path_that_cannot_stay_valid_is_an_error(supine) -> None:
    """Two valid states whose chart segment runs through the body: the waypoints pass, the
    samples between them do not, and denser paths cannot help."""
    from planners.result import densify_path

    rng = np.random.default_rng(0)
    proj = supine.projector("analytic")
    start = supine.rest_state()
    for _ in range(200):
        goal = sample_goal(supine, rng)
        dense = densify_path(np.stack([start, goal]), proj, 0.05)
        if dense is None:
            continue
        bad = [not supine.validity.is_valid(w).valid for w in dense]
        if any(bad) and not bad[0] and not bad[-1]:
            break
    else:
        pytest.fail("no straight segment through an obstacle found")
    with pytest.raises(TimingError, match="between waypoints"):
        timed_path(supine, np.stack([start, goal]))


def test_a_spline_past_a_limit_between_waypoints_is_timed_as_straight_segments(supine) -> None:
    """Waypoints that approach the elbow's lower limit to 10 micro-rad and turn back: the
    spline through them overshoots the limit by about 2 mrad for a few samples (the check at
    half-step spacing alone misses it), denser paths still overshoot; the timed path is then
    straight segments between the waypoints, inside the limits at every sample."""
    from planners.timing import time_parameterize

    m, x0 = supine.model, supine.rest_state()
    proj = supine.projector("analytic")
    path, q = [], x0[:6]
    for inside in (0.2, 0.15, 0.1, 0.05, 1e-5, 0.01, 0.04):
        arm = x0[6:].copy()
        arm[3] = m.x_lower[9] + inside
        q, _ = proj.robot_for_arm(arm, q)
        path.append(np.concatenate([q, arm]))
    path = np.array(path)
    assert all(supine.validity.is_valid(x).valid for x in path)
    assert time_parameterize(supine, path).positions[:, 9].min() < m.x_lower[9] - 1e-3
    traj = timed_path(supine, path)
    assert traj.positions[:, 9].min() >= m.x_lower[9] - 1e-9
    assert all(supine.validity.is_valid(x).valid for x in traj.positions)
    # straight segments: every sample on the chord between the waypoints it lies between
    i = np.argmin(np.abs(traj.positions[:, 9] - path[4, 9]))
    np.testing.assert_allclose(traj.positions[i], path[4], atol=1e-3)


# ---- the monitor's actions in executions


def test_a_push_is_held_repaired_and_the_hold_lasts_as_long_as_the_repair(supine, short) -> None:
    goal, _ = short
    bump = Push(1.0, 0.3, (100.0,) + (0.0,) * 9)
    e = execute(supine, supine.rest_state(), goal, seed=1, disturbance="none", push=bump)
    assert e.success, e.reason
    assert e.repairs >= 1 and len(e.replan_latencies_s) >= 1
    holds = [ev for ev in e.events if ev.action == HOLD]
    after = [ev for ev in e.events if ev.action == REPAIR or ev.action == "replan"]
    assert holds and after
    tick = 1.0 / supine.scene.execution.monitor_rate_hz
    assert after[0].time_s - holds[0].time_s >= e.replan_latencies_s[0] - tick


def test_a_turn_of_the_guards_size_finds_the_range_the_angles_room_does_not_show(supine) -> None:
    """Near the gimbal (abduction 1.55 rad) every angle has 0.97 rad or more of room, yet a
    20 mrad turn of the upper arm leaves the range: where the supine 111 kg person's yield
    began (seed 12, resisting 20 N m). Each probed orientation's excess is checked against
    SciPy's bounded minimiser from many starts."""
    from scipy.optimize import minimize

    from toolkit.physics.shoulder import PROBE_DIRECTIONS, ShoulderAngles

    m = supine.model
    lo, hi = m.x_lower[6:9], m.x_upper[6:9]
    sh = ShoulderAngles(m.tree)
    x = np.array([0.4542, 1.55, -0.2463])
    assert np.minimum(x - lo, hi - x).min() > 0.97 and sh.nearest_inside(x, lo, hi)[1] < 1e-6
    rng = np.random.default_rng(0)
    starts = [x] + [lo + (hi - lo) * rng.random(3) for _ in range(20)]

    def excess(R: np.ndarray) -> float:
        def cost(a):
            return float(np.linalg.norm(pin.log3(sh.rotation(a).T @ R)) ** 2)

        bounds = list(zip(lo, hi, strict=True))
        return math.sqrt(
            min(minimize(cost, a, bounds=bounds, method="L-BFGS-B").fun for a in starts)
        )

    R = sh.rotation(x)
    second = max(excess(R @ pin.exp3(0.02 * u)) for u in PROBE_DIRECTIONS)
    ours = sh.range_error_within(x, lo, hi, 0.02)
    assert ours == pytest.approx(second, abs=2e-5) and ours > 1e-3
    assert sh.range_error_within(x, lo, hi, 0.005) < 1e-4  # 5 mrad turns stay inside


def test_a_yield_that_begins_near_the_range_holds_instead_of_floating(monkeypatch) -> None:
    """Supine 111 kg, resisting 20 N m, goal seed 12: the robot yields at 9.33 s with the
    shoulder 20 mrad of turn from its range (near the gimbal). Floating, the person's stored
    push flings the arm at 0.9 rad/s within 25 ms and 6.4 mrad past its range before the
    float can be stopped; held from the start of the yield, it stays inside."""
    import planners.execution.executor as executor

    system = _with(_condition("supine", "111 kg person, resistance 20 N m"), task_time_limit_s=9.45)
    goal = sample_goal(system, np.random.default_rng(12))
    tol = system.scene.execution.rom_tolerance_rad

    def run():
        return execute(system, system.rest_state(), goal, seed=12, disturbance="resist")

    held = run()
    assert held.yields == 1 and held.max_rom_overshoot_rad < 0.1 * tol, held.reason
    assert held.quasi_static_force_n <= system.scene.physics.max_grasp_force_n
    monkeypatch.setattr(executor._Task, "_near_range", lambda self, x: False)
    floated = run()
    assert floated.yields == 1 and floated.max_rom_overshoot_rad > tol


def test_a_resisting_person_is_yielded_to_and_the_force_limit_holds(supine) -> None:
    """A person who holds every joint with up to 40 N m, once a second: without slowing down
    and yielding the robot would push through with more than the quasi-static limit."""
    scene = supine.scene
    strong = dataclasses.replace(
        scene.disturbances, resist_torque_nm=40.0, shoulder_fraction=1.0, resist_interval_s=1.0
    )
    system = CoupledSystem(dataclasses.replace(scene, disturbances=strong))
    limit = system.scene.physics.max_grasp_force_n
    goal = sample_goal(system, np.random.default_rng(RESIST_SEED))
    e = execute(system, system.rest_state(), goal, seed=RESIST_SEED, disturbance="resist")
    assert e.quasi_static_force_n <= limit, e.reason
    assert e.peak_grasp_force_n <= system.scene.physics.transient_grasp_force_n
    assert e.yields >= 1 and any(ev.action == YIELD for ev in e.events)
    assert e.success or e.outcome == "person resisting", e.reason
    # the same person and task with force limiting out of reach: the limit is crossed
    off = _with(system, force_slow_fraction=50.0, force_yield_fraction=50.0, task_time_limit_s=6.0)
    f = execute(off, off.rest_state(), goal, seed=RESIST_SEED, disturbance="resist")
    assert f.yields == 0 and f.slowdowns == 0
    assert f.quasi_static_force_n > limit and not f.success, f.reason


def test_a_short_impulse_is_carried_still_not_floated(supine, short) -> None:
    """A spasm-like impulse (0.1 s, 20 N m at the elbow, 10 N m about each shoulder axis)
    lifts the grasp force over the yield level for less than ``yield_delay_s``: the robot
    carries it still, below the transient limit. Yielding at once (no delay) floats through
    it: the force is not lower (the robot's own inertia carries the impulse), but the arm is
    flung several times faster."""
    goal, _ = short
    spasm = Push(1.5, 0.1, (0.0,) * 6 + (10.0, 10.0, 10.0, 20.0))
    e = execute(supine, supine.rest_state(), goal, seed=1, disturbance="none", push=spasm)
    level = supine.scene.execution.force_yield_fraction * supine.scene.physics.max_grasp_force_n
    assert e.peak_grasp_force_n > level  # the impulse is above the yield level ...
    assert e.yields == 0 and e.success, e.reason  # ... and carried
    assert e.peak_grasp_force_n <= supine.scene.physics.transient_grasp_force_n
    at_once = _with(supine, yield_delay_s=0.0)
    f = execute(at_once, at_once.rest_state(), goal, seed=1, disturbance="none", push=spasm)
    assert f.yields >= 1
    assert f.peak_grasp_force_n > 0.8 * e.peak_grasp_force_n
    assert f.peak_arm_speed_rad_s > 2.0 * e.peak_arm_speed_rad_s
    first = next(ev for ev in f.events if ev.action == YIELD)
    assert first.time_s - spasm.time_s <= 0.02  # (within a step or two of the impulse)


def test_a_slipping_cuff_is_estimated_and_the_task_succeeds(supine, short) -> None:
    goal, _ = short
    system = _condition("supine", "slip 10 mm")
    e = execute(system, system.rest_state(), goal, seed=1, disturbance="slip")
    assert e.success, e.reason
    assert e.regrasps >= 1 and any(ev.action == REGRASP_ESTIMATE for ev in e.events)
    # refined once it comes to rest: at most two steps of the estimate's resolution (0.1 mm) off
    assert abs(e.slip_estimated_m - e.slip_simulated_m) <= 2e-4 + 1e-12
    # the record's states hold the grasp on the estimated model, as Pinocchio reads them
    assert e.executed_model_residuals[:, 0].max() <= system.scene.tolerances.contact_pos_m
    # without the re-grasp estimate (its step out of reach) the cuff's gap is a violation
    off = _with(system, regrasp_step_m=0.1, task_time_limit_s=2.0)  # it fails within a second
    f = execute(off, off.rest_state(), goal, seed=1, disturbance="slip")
    assert not f.success and "grasp gap" in f.reason and f.regrasps == 0


def test_the_record_reproduces_the_grasp_through_pinocchio(seated) -> None:
    goal = sample_goal(seated, np.random.default_rng(RECORD_SEED))
    e = execute(seated, seated.rest_state(), goal, seed=RECORD_SEED, disturbance="tremor")
    assert e.success, e.reason
    tol = seated.scene.tolerances
    errs = np.array(
        [
            [seated.constraint.error(x).pos_m, seated.constraint.error(x).rot_rad]
            for x in e.executed_states
        ]
    )
    np.testing.assert_allclose(errs, e.executed_model_residuals, atol=1e-12)
    assert errs[:, 0].max() <= tol.contact_pos_m and errs[:, 1].max() <= tol.contact_rot_rad
    # and the planning model's reading agrees with the simulated gap to a fraction of a mm
    assert np.abs(errs[:, 0] - e.executed_weld_gaps[:, 0]).max() < 5e-4


def test_the_task_time_limit_aborts(supine, short) -> None:
    goal, _ = short
    system = _with(supine, task_time_limit_s=0.5)
    e = execute(system, system.rest_state(), goal, seed=1, disturbance="none")
    assert not e.success and "time limit" in e.reason
    assert e.events[-1].action == ABORT
    # independently: the last executed state really is farther from the goal than the tolerance
    a = supine.model.transform_grasp_human_to_world(e.executed_states[-1])
    b = supine.model.transform_grasp_human_to_world(goal)
    assert (
        np.linalg.norm(a.translation - b.translation) > 2e-5
        or np.linalg.norm(pin.log3(a.rotation.T @ b.rotation)) > 2e-5
    )
    assert e.executed_time_s == pytest.approx(0.5, abs=0.05)


def test_the_battery_runs_every_condition_and_tabulates_it(tmp_path, seated, capsys) -> None:
    """`python -m eval.experiments.execute_50 --battery FILE` at a tiny size: one row per scene and
    condition, each trial as `execute` itself would run it."""
    from eval.experiments.execute_50 import main as execute_50
    from eval.experiments.trials import digest

    battery = tmp_path / "tiny.toml"
    battery.write_text(
        'name = "tiny"\ndescription = "two conditions"\n'
        '[[conditions]]\nname = "none"\ndisturbance = "none"\n'
        '[[conditions]]\nname = "tremor 3 N m"\ndisturbance = "tremor"\ntremor_torque_nm = 3.0\n'
    )
    out = tmp_path / "out"
    argv = ["--battery", str(battery), "--trials", "1", "--scenes", "seated"]
    argv += ["--seed", str(RECORD_SEED), "--out", str(out), "--workers", "1", "--no-progress"]
    assert execute_50(argv) == 0
    results = json.loads((out / "results.json").read_text())
    rows = {r["condition"]: r for r in results["summary"]}
    assert set(rows) == {"none", "tremor 3 N m"} and all(r["trials"] == 1 for r in rows.values())
    table = (out / "table.md").read_text()
    assert "| seated | none |" in table and "| seated | tremor 3 N m |" in table
    trial = next(t for t in results["trials"] if t["condition"] == "none")
    goal = sample_goal(seated, np.random.default_rng(RECORD_SEED))
    e = execute(seated, seated.rest_state(), goal, seed=RECORD_SEED, disturbance="none")
    assert trial["task_success"] == e.success and e.repairs == 0
    assert trial["executed_states_sha256"] == digest(e.executed_states)
    assert rows["none"]["success"] == int(e.success)
    # the scenes side by side, and the same tables printed again from results.json
    from eval.experiments.battery_table import main as reprint

    assert f"| none | {int(e.success)}/1 | 0 / 0 |" in table
    capsys.readouterr()
    assert reprint([str(out / "results.json")]) == 0
    body = capsys.readouterr().out.strip()
    assert body.startswith("Battery `tiny`") and table.strip().endswith(body)
    (tmp_path / "bad.json").write_text("{")
    assert reprint([str(tmp_path / "bad.json")]) == 1
    # an unknown condition is refused by name before anything runs
    assert execute_50([*argv[:6], "--conditions", "quake", "--out", str(tmp_path / "x")]) != 0


def test_a_trajectory_that_ends_away_from_the_goal_is_replanned(supine, short) -> None:
    """A goal test stricter than the robot tracks (20 um; it ends about 30 um / 0.16 mrad
    away): every trajectory ends 'away', so the monitor replans from where the arm is, until
    its budget is used up."""
    goal, _ = short
    system = _with(supine, goal_tolerance_m=2e-5, goal_tolerance_rad=2e-5, max_replans=2)
    e = execute(system, system.rest_state(), goal, seed=1, disturbance="none", hold_s=0.05)
    replans = [ev for ev in e.events if ev.action == "replan"]
    assert e.replans == 2 and len(replans) == 2
    assert all("ended away from the goal" in ev.detail for ev in replans)
    assert not e.success and "budget (2) used up" in e.reason
    assert e.events[-1].action == ABORT


def test_the_battery_table_counts_violations_by_the_measured_force() -> None:
    """A "person resisting" task that held 381 N is a quasi-static violation, whatever ended
    the task; a task whose peak is over the transient limit is a transient one; an overshoot
    past the tolerance counts (the table used to count by the failure's reason)."""
    from eval.experiments.battery_table import battery_rows

    def record(seed, outcome, reason, quasi, peak, overshoot):
        return {
            "scene": "supine",
            "condition": "spasms",
            "seed": seed,
            "outcome": outcome,
            "reason": reason,
            "task_success": outcome == "success",
            "executed_time_s": 10.0,
            "replan_latencies_s": [],
            "initial_planning_time_s": 0.02,
            "quasi_static_force_n": quasi,
            "peak_grasp_force_n": peak,
            "force_limit_n": 160.0,
            "transient_force_limit_n": 320.0,
            "max_rom_overshoot_rad": overshoot,
            "rom_tolerance_rad": 0.005,
            "slip_estimated_m": 0.0,
            "slip_simulated_m": 0.0,
            "real_time_factor": 4.0,
            **{k: 0 for k in ("slowdowns", "holds", "yields", "repairs", "replans", "regrasps")},
        }

    rows = battery_rows(
        [
            record(0, "person resisting", "person resisting: yielded for 30 s", 381.0, 557.0, 0.0),
            record(1, "success", "", 90.0, 330.0, 0.0),
            record(2, "failed", "task time limit 180 s reached", 60.0, 100.0, 0.02),
            record(3, "success", "", 150.0, 250.0, 0.004),
        ]
    )
    (row,) = rows
    assert row["quasi_static_violations"] == 1
    assert row["transient_violations"] == 2
    assert row["rom_overshoot_tasks"] == 1
    assert row["success"] == 2 and row["person_resisting"] == 1


def test_a_robot_held_at_speed_brakes_to_a_stop_without_a_force_spike(monkeypatch) -> None:
    """Seated goal seed 41, the cuff slipping: the first hold comes at 1.16 s, the robot moving
    at about 0.7 rad/s. Braking over `BRAKE_S` the grasp force stays that of the motion; a stop
    at once (every speed counted as still) spikes past the transient limit."""
    import planners.execution.executor as executor

    system = _with(_condition("seated", "slip 10 mm"), task_time_limit_s=1.4)
    goal = sample_goal(system, np.random.default_rng(41))

    def run():
        return execute(system, system.rest_state(), goal, seed=41, disturbance="slip")

    braked = run()
    assert any(ev.action == HOLD for ev in braked.events)
    assert braked.peak_grasp_force_n < 0.5 * system.scene.physics.max_grasp_force_n
    monkeypatch.setattr(executor, "STILL_RAD_S", math.inf)
    at_once = run()
    assert at_once.peak_grasp_force_n > system.scene.physics.transient_grasp_force_n


def test_a_slip_repair_waits_for_the_reconnection_not_for_the_whole_plan(monkeypatch) -> None:
    """The cuff slipping (supine goal seed 3): a repair re-solves the plan's waypoints for the
    moved grasp, but the robot waits only for those a reconnection can reach; the rest (made
    0.2 s slower here) is done while it moves, and the repair still succeeds."""
    import time as time_module

    from planners.execution.executor import _Task

    resolved = _Task._resolved
    heads = []  # (waypoints re-solved before the reconnection, the plan's waypoints left)

    def slow_later(self, waypoints, before, joins=True):
        if joins:  # the waypoints past the reconnection's reach
            time_module.sleep(0.2)
        else:
            heads.append(len(waypoints))
        return resolved(self, waypoints, before, joins)

    monkeypatch.setattr(_Task, "_resolved", slow_later)
    system = _with(_condition("supine", "slip 10 mm"), task_time_limit_s=1.6)
    goal = sample_goal(system, np.random.default_rng(3), reference=system.rest_state())
    e = execute(system, system.rest_state(), goal, seed=3, disturbance="slip")
    assert e.repairs >= 1 and any(ev.action == REPAIR for ev in e.events)
    assert max(e.replan_latencies_s) < 0.2
    # and waits for the nearer reconnections' waypoints only (they joined): the arm's nearest
    # waypoint and the two nearest offsets, not the farthest one (30 waypoints on)
    assert heads and max(heads) < max(RECONNECT_OFFSETS), heads


def test_a_held_robot_keeps_bearing_the_load_of_a_person_pushing(monkeypatch) -> None:
    """Seated goal seed 0 resisting with 20 N m near the shoulder's gimbal: the monitor holds
    as the shoulder is pushed past its range. Holding from the robot's position plus its
    target's lead keeps the load; a target at the bare position lets go of it and the person
    pushes the robot on while it is held (measured: 1.6 against 9.8 mrad of its largest joint
    motion over the hold). The robot's own joints are the measure: the shoulder's excess past
    its range is read at the gimbal, where it turns with every reading of the angles."""
    import planners.execution.executor as executor

    system = _with(_condition("seated", "resistance 20 N m"), task_time_limit_s=5.2)
    goal = sample_goal(system, np.random.default_rng(0), reference=system.rest_state())

    def pushed_while_held_rad() -> float:
        """The robot's largest joint motion [rad] from its first hold to the monitor's next
        action (the repair that ends it)."""
        e = execute(system, system.rest_state(), goal, seed=0, disturbance="resist")
        assert e.peak_grasp_force_n < system.scene.physics.max_grasp_force_n
        k = next(i for i, ev in enumerate(e.events) if ev.action == HOLD)
        t = np.asarray(e.executed_times_s)
        held = (t >= e.events[k].time_s) & (t <= e.events[k + 1].time_s)
        robot = np.asarray(e.executed_states)[held, :6]
        assert len(robot) >= 3  # the hold lasted ticks
        return float(np.abs(robot - robot[0]).max())

    kept = pushed_while_held_rad()
    monkeypatch.setattr(executor, "HOLD_LEAD_RAD", 0.0)
    let_go = pushed_while_held_rad()
    assert kept < 0.5 * let_go, (kept, let_go)


def test_a_robot_behind_its_schedule_on_the_path_is_on_the_plan(monkeypatch) -> None:
    """Seated goal seed 41 with five times the tracking lag (0.15 s): the robot follows the path
    more than 0.05 rad behind the schedule at full speed, which is no drift (no repair in 2 s);
    measured against the schedule alone, the monitor repairs it again and again."""
    import planners.execution.executor as executor

    system = _with(_condition("seated", "tracking lag/noise x5"), task_time_limit_s=2.0)
    goal = sample_goal(system, np.random.default_rng(41))

    def run():
        return execute(system, system.rest_state(), goal, seed=41, disturbance="tracking")

    assert run().repairs == 0
    monkeypatch.setattr(executor, "BEHIND_S", 0.0)
    lagging = run()
    assert lagging.repairs >= 1
    assert all("off the plan" in ev.detail for ev in lagging.events if ev.action == HOLD)


# ---- margins at the shoulder's gimbal: a goal inside them, a correction's timing

GIMBAL_GOAL_SEED = 17  # a seated goal at 98 degrees of abduction, rotation 0.02 rad from its range


def test_a_goal_inside_the_margins_is_moved_into_them_within_half_the_tolerance(seated) -> None:
    """The goal keeps too little room near the gimbal for the plans' margins: the moved goal
    is valid with them, within half the goal tolerance, and turns the shoulder no further than
    the coordinates clipped into the same narrowed box would (an independent candidate)."""
    from planners.execution.goal import at_goal, goal_inside_margins
    from toolkit.gimbal import gimbal_room_rad
    from toolkit.physics.shoulder import ShoulderAngles

    ctx = ExecutionContext.of(seated)
    goal = sample_goal(
        seated, np.random.default_rng(GIMBAL_GOAL_SEED), reference=seated.rest_state()
    )
    assert not ctx.planning.validity.is_valid(goal).valid and seated.validity.is_valid(goal).valid
    moved = goal_inside_margins(seated, ctx.planning, goal)
    assert moved is not None
    assert ctx.planning.validity.is_valid(moved).valid and at_goal(seated, moved, goal, 0.5)
    np.testing.assert_allclose(moved[9], goal[9])  # the elbow had room: it stays
    m, shoulder = ctx.planning.model, ShoulderAngles(seated.model.tree)
    need = float(gimbal_room_rad(moved[7], ctx.planning.scene.tolerances.gimbal_margin_rad))
    lo, hi = m.x_lower[6:9].copy(), m.x_upper[6:9].copy()
    lo[[0, 2]] += need
    hi[[0, 2]] -= need
    clipped = np.clip(goal[6:9], lo, hi)

    def turn(a: np.ndarray) -> float:
        return float(
            np.linalg.norm(pin.log3(shoulder.rotation(a).T @ shoulder.rotation(goal[6:9])))
        )

    assert turn(moved[6:9]) <= turn(clipped) + 1e-9


def test_a_goal_inside_the_collision_margin_is_moved_clear_of_it(supine) -> None:
    """A goal 2.5 mm from a collision (the plans keep 5 mm): no shoulder orientation helps, a
    valid state within half the tolerance does; the first plan goes there, and says so, rather
    than planning the whole motion without margins (the task is cut short after 0.2 s)."""
    from planners.execution.actions import NOTE

    goal = sample_goal(supine, np.random.default_rng(153), reference=supine.rest_state())
    margin = supine.scene.execution.planning_collision_margin_m
    assert 0.0 < supine.model.distances(goal).min() < margin
    short_task = _with(supine, task_time_limit_s=0.2)
    run = execute(short_task, supine.rest_state(), goal, seed=153, disturbance="none")
    notes = [e for e in run.events if e.action == NOTE and "execution's margins" in e.detail]
    assert len(notes) == 1
    assert 0.0 < run.goal_moved_m <= 0.5 * supine.scene.execution.goal_tolerance_m


def test_executing_to_a_goal_inside_the_margins_says_where_it_planned_to(seated) -> None:
    """The record says the goal was moved and by how much (the task is cut short after 0.2 s:
    what is checked is said before the robot moves)."""
    from planners.execution.actions import NOTE
    from planners.execution.context import execution_context
    from planners.execution.goal import goal_inside_margins

    goal = sample_goal(
        seated, np.random.default_rng(GIMBAL_GOAL_SEED), reference=seated.rest_state()
    )
    short_task = _with(seated, task_time_limit_s=0.2)
    run = execute(short_task, seated.rest_state(), goal, seed=GIMBAL_GOAL_SEED, disturbance="none")
    notes = [e for e in run.events if e.action == NOTE and "execution's margins" in e.detail]
    assert len(notes) == 1 and notes[0].time_s == 0.0 and "mm from the given one" in notes[0].detail
    planning = execution_context(short_task).planning  # the run's own, cached
    moved = goal_inside_margins(short_task, planning, goal)
    assert run.goal_moved_m == pytest.approx(
        np.linalg.norm(
            seated.model.transform_grasp_human_to_world(moved).translation
            - seated.model.transform_grasp_human_to_world(goal).translation
        )
    )
    assert 0.0 < run.goal_moved_m <= 0.5 * seated.scene.execution.goal_tolerance_m
    # the goal given is the one judged: the error is measured to it, not to the moved one
    last = seated.model.transform_grasp_human_to_world(run.executed_states[-1]).translation
    given = seated.model.transform_grasp_human_to_world(goal).translation
    assert run.goal_error_m == pytest.approx(float(np.linalg.norm(last - given)))


def test_a_timed_correction_adds_no_residual_between_its_waypoints(seated) -> None:
    """Near the gimbal a recovery turns flexion and rotation by much more than the robot moves; a
    spline through such a path leaves the manifold between waypoints (by more than between the
    samples the rest is checked at), and the robot's reference, which is what holds the arm,
    then turns the arm past its range while the sample's angles are not. The timed correction
    keeps the residual of every sample within the waypoints' own plus
    `CORRECTION_RESIDUAL_SLACK`, where the plain spline does not."""
    from planners.execution.timed_path import (
        CORRECTION_RESIDUAL_SLACK,
        _short_grid,
        timed_correction,
    )
    from planners.timing import time_parameterize

    ctx = ExecutionContext.of(seated)
    m, proj = seated.model, seated.projector("analytic")
    goal = sample_goal(
        seated, np.random.default_rng(GIMBAL_GOAL_SEED), reference=seated.rest_state()
    )
    arm = goal[6:].copy()
    arm[2] = m.x_lower[8] - 0.02  # the rotation past its range at 98 degrees of abduction
    q_R, _ = proj.robot_for_arm(arm, goal[:6])
    x = np.concatenate([q_R + np.array([0.0, 0.0, 0.0, 0.0, 0.001, -0.001]), arm])
    corr = correct(seated, ctx.planning, x, 0.1)
    assert corr.success and corr.recovered_rom and len(corr.path) > 3

    def worst_rot(positions: np.ndarray) -> float:
        return max(seated.constraint.error(p).rot_rad for p in positions)

    cap = worst_rot(corr.path) + CORRECTION_RESIDUAL_SLACK[1]
    spline = time_parameterize(seated, corr.path, _short_grid(corr.path))
    assert worst_rot(spline.positions) > cap  # what the check is there for
    assert worst_rot(timed_correction(seated, corr.path).positions) <= cap + 1e-9


def _pushed_into_contact(system: CoupledSystem) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """A valid state with a robot link near the bed or the body, and the state its arm is
    pushed to, along the distance's gradient, until that pair collides (the robot solved for
    the arm at each step); also the pair's index and the push direction (arm angles)."""
    m, proj = system.model, system.projector("analytic")
    rng = np.random.default_rng(5)
    for _ in range(60):
        g = sample_goal(system, rng, reference=system.rest_state())
        d, pair = m.min_distance(g)
        if d > 0.03 or pair.first.startswith("human_") or pair.second.startswith("human_"):
            continue
        k, x, step = m.pairs.index(pair), g.copy(), np.zeros(4)
        for _ in range(30):
            if m.first_collision(x) is not None:
                return g, x, k, step
            base, grad = m.distances(x, [k])[0], np.zeros(4)
            for j in range(4):
                a = x[6:].copy()
                a[j] += 1e-4
                q, _ = proj.robot_for_arm(a, x[:6])
                grad[j] = 0.0 if q is None else (m.distances(np.r_[q, a], [k])[0] - base) / 1e-4
            if not grad.any():
                break
            step = -0.01 * grad / np.abs(grad).max()
            q, _ = proj.robot_for_arm(x[6:] + step, x[:6])
            if q is None:
                break
            x = np.r_[q, x[6:] + step]
    raise AssertionError("no state near a contact found")  # pragma: no cover


def test_a_correction_leaves_a_contact_the_state_was_pushed_into(supine) -> None:
    """A spasm can push the arm, and the robot holding it, into the bed: a correction must
    start there. Robot-only onto the measured arm it stays in contact; toward where the plan has
    the arm it leaves it, the touching pair never deeper on the way (signed distances, coal);
    a path that goes deeper is refused."""
    ctx = ExecutionContext.of(supine)
    m, proj = supine.model, supine.projector("analytic")
    valid, pushed, k, step = _pushed_into_contact(supine)
    assert supine.validity.is_valid(valid).valid and m.first_collision(pushed) is not None
    alone = correct(supine, ctx.planning, pushed, 0.1)
    assert not alone.success and "collision" in alone.reason
    corr = correct(supine, ctx.planning, pushed, 0.1, toward=valid)
    assert corr.success and supine.validity.is_valid(corr.end).valid
    depth = [m.distances(w, [k])[0] for w in corr.path]
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(depth)) and depth[-1] > 0.0
    q, _ = proj.robot_for_arm(pushed[6:] + step, pushed[:6])
    deeper = np.r_[q, pushed[6:] + step]
    assert m.distances(deeper, [k])[0] < m.distances(pushed, [k])[0]
    assert "deeper" in certify_correction(supine, np.stack([pushed, deeper])).reason


def test_the_context_cache_lets_a_system_go() -> None:
    """`execution_context` keeps a system's context while the system lives, and no longer: the
    cache holds the system weakly (a context holding its system as the cache's value kept every
    system alive)."""
    import gc
    import weakref

    from planners.execution.context import execution_context

    system = CoupledSystem("supine")
    first = execution_context(system)
    again = execution_context(system)
    assert again.system is system and again.planning is first.planning  # cached, not rebuilt
    assert again.physics is first.physics
    moved = first.with_grasp_distance(first.grasp_distance_m + 0.01)
    assert again.with_grasp_distance(first.grasp_distance_m + 0.01) is moved  # variants shared
    gone = weakref.ref(system)
    del system, first, again, moved
    gc.collect()
    assert gone() is None
