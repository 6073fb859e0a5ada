"""One trial of an experiment: a planner label on a scene, planned or executed, as a flat record.

A `Trial` carries everything its result depends on (the scene, the seed, the goal if it is not
drawn from the seed), so any worker produces the same record. Trial ``i`` of an experiment with
``--seed S`` uses seed ``S + i`` both for the goal (``planners.sample_goal``) and for the planner,
exactly as ``m4c plan --scene SCENE --seed S+i`` (and ``m4c execute``) do.

Each worker process builds a scene's system and loads a checkpoint once (`functools.cache`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from eval.arguments import learned_checker
from toolkit import ArgumentError, CoupledSystem, UnknownNameError


@dataclass(frozen=True)
class PlannerLabel:
    """A row of the paper's comparison: a registry planner with its space and checker mode.

    Attributes:
        label: The name in our tables and records.
        display: The paper's name for it.
        planner, space, projector: For `planners.plan` / ``execute``.
        checker_mode: ``off``, or the mode the checker is used in (then a checkpoint is needed).
        paper_configuration_of: For a row run in the paper's configuration (our code, the
            paper's settings), the label of our row it is the ablation of.
        derived: The row is not run but summarised from its own row's trials (`runnable`
            leaves it out).
    """

    label: str
    display: str
    planner: str
    space: str | None = None
    checker_mode: str = "off"
    projector: str = "analytic"
    paper_configuration_of: str | None = None
    derived: bool = False


PLANNER_LABELS: dict[str, PlannerLabel] = {
    p.label: p
    for p in (
        PlannerLabel("crrtc", "Constraint-RRTConnect", "crrtc"),
        PlannerLabel("learned-filter", "Learned-filter C-RRTConnect", "crrtc", None, "filter"),
        PlannerLabel("mppi", "MPPI", "mppi"),
        PlannerLabel("atlas-rrtc", "OMPL Atlas RRTConnect", "RRTConnect", "atlas"),
        # the paper's configuration on our code: steering in the robot's joints, each step
        # projected by the handshake IK (the paper's Section III), the same trials as ours
        PlannerLabel(
            "crrtc-paper",
            "C-RRTConnect, the paper's configuration",
            "crrtc",
            "joint",
            projector="handshake",
            paper_configuration_of="crrtc",
        ),
        PlannerLabel(
            "learned-filter-paper",
            "Learned-filter C-RRTConnect, the paper's configuration",
            "crrtc",
            "joint",
            "filter",
            projector="handshake",
            paper_configuration_of="learned-filter",
        ),
        # MPPI on the trials whose goals the original's goal filter admits
        # (`planners.goals.original_goal_filter`): summarised from the mppi row's trials
        PlannerLabel(
            "mppi-paper",
            "MPPI on the goals the original admits",
            "mppi",
            paper_configuration_of="mppi",
            derived=True,
        ),
    )
}


def planning_arguments(spec: PlannerLabel) -> dict[str, Any]:
    """The arguments a row's label gives `planners.plan` and ``execute``: planner, space,
    projector and the planner's options for its checker mode."""
    from planners import planner_spec

    return {
        "planner": spec.planner,
        "space": spec.space,
        "projector": spec.projector,
        "options": planner_spec(spec.planner).options(spec.checker_mode),
    }


def runnable() -> list[str]:
    """The planner labels a trial can run (the derived rows left out)."""
    return [k for k, v in PLANNER_LABELS.items() if not v.derived]


def uses_checker(name: str) -> bool:
    """Whether the planner label ``name`` needs a learned checker."""
    return planner_label(name).checker_mode != "off"


def paper_row(name: str) -> str:
    """The label whose paper numbers a row of label ``name`` stands beside (an ablation row
    stands beside its own row's)."""
    return planner_label(name).paper_configuration_of or name


def planner_label(name: str) -> PlannerLabel:
    """The planner label ``name``; `UnknownNameError` otherwise."""
    if name not in PLANNER_LABELS:
        raise UnknownNameError("planner", name, tuple(PLANNER_LABELS))
    return PLANNER_LABELS[name]


@dataclass(frozen=True)
class Trial:
    """One trial.

    Attributes:
        index: The trial's index in its experiment (seeds derive from it, never from a worker).
        scene: A built-in scene name or a scene TOML path.
        seed: Seed of the goal (unless ``goal`` is given) and of the planner / executor.
        planner: A `PLANNER_LABELS` key.
        execute: Execute in the physics model (task success), or only plan.
        disturbance: The execution's disturbance (`toolkit.physics.DISTURBANCES`; None: its
            default).
        checker: Checkpoint path for a planner label with a checker mode.
        threshold: The checker's operating point (``f1``, ``recall`` or a probability).
        time_limit_s: Planning time limit [s] (None: the planner's default).
        goal: The goal state (10,) [rad], or None to draw it from ``seed``.
        battery, condition: A battery (`toolkit.battery`) and one of its conditions to execute
            under (its disturbance and magnitudes, its person), or None.
    """

    index: int
    scene: str
    seed: int
    planner: str = "crrtc"
    execute: bool = False
    disturbance: str | None = None
    checker: str | None = None
    threshold: str | float = "f1"  # f1, recall or a probability
    time_limit_s: float | None = None
    goal: tuple[float, ...] | None = None
    battery: str | None = None
    condition: str | None = None


@cache
def system_of(
    scene: str, battery: str | None = None, condition: str | None = None
) -> CoupledSystem:
    """The scene's system (under a battery's condition), built once per process."""
    if battery is None or condition is None:
        return CoupledSystem(scene)
    from toolkit import load_scene
    from toolkit.battery import load_battery

    return CoupledSystem(load_battery(battery).condition(condition).apply(load_scene(scene)))


def _system(trial: Trial) -> CoupledSystem:
    return system_of(trial.scene, trial.battery, trial.condition)


@cache
def _checker(path: str, threshold: str | float, scene: str) -> Any:
    import torch

    torch.set_num_threads(1)  # two workers on two cores: one thread each
    return learned_checker(path, threshold, scene)


def goal_of(trial: Trial) -> np.ndarray:
    """The trial's goal: given, or drawn from its seed (as ``m4c plan --seed`` draws it)."""
    from planners import sample_goal

    if trial.goal is not None:
        return np.asarray(trial.goal, dtype=float)
    return sample_goal(_system(trial), np.random.default_rng(trial.seed))


def grasp_positions_m(system: CoupledSystem, states: np.ndarray) -> np.ndarray:
    """World positions (n, 3) [m] of the robot's grasp frame at ``states`` (n, 10)."""
    m = system.model
    return np.array([m.transform_grasp_robot_to_world(x).translation for x in states]).reshape(
        -1, 3
    )


def path_length_m(points: np.ndarray) -> float:
    """Length [m] of the polyline through ``points`` (n, 3)."""
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def digest(arr: np.ndarray) -> str:
    """SHA-256 of an array's float64 bytes (a path or executed states, compared across runs)."""
    return hashlib.sha256(np.ascontiguousarray(arr, dtype=np.float64).tobytes()).hexdigest()


def _acceptance(stats: dict[str, Any]) -> float | None:
    offered = stats.get("offered", 0)
    return stats.get("checker_accepted", 0) / offered if offered else None


def _plan_record(
    trial: Trial, spec: PlannerLabel, checker: Any, goal: np.ndarray
) -> dict[str, Any]:
    from planners import plan

    system = system_of(trial.scene)
    r = plan(
        system,
        system.rest_state(),
        goal,
        time_limit_s=trial.time_limit_s,
        seed=trial.seed,
        checker=checker,
        **planning_arguments(spec),
    )
    return {
        "task_success": None,
        "initial_plan_success": r.success,
        "reason": r.reason,
        "initial_planning_time_s": r.planning_time_s,
        "projection_calls": r.projection_calls,
        "projection_successes": r.projection_successes,
        "tree_sizes": list(r.tree_sizes),
        "iterations": r.stats.get("iterations"),
        "waypoints": len(r.path),
        "max_contact_pos_error_m": r.max_contact_pos_error_m,
        "max_contact_rot_error_rad": r.max_contact_rot_error_rad,
        "ee_move_distance_m": path_length_m(grasp_positions_m(system, r.path))
        if r.success
        else None,
        "checker_acceptance_rate": _acceptance(r.stats),
        "path_sha256": digest(r.path),
    }


_BULKY = (
    "executed_states",
    "executed_times_s",
    "executed_model_residuals",
    "executed_weld_gaps",
    "joint_names",
    "trajectory",
)


def _execute_record(
    trial: Trial, spec: PlannerLabel, checker: Any, goal: np.ndarray
) -> dict[str, Any]:
    from planners.execution import execute

    system = _system(trial)
    disturbance = trial.disturbance
    if trial.battery is not None and trial.condition is not None:
        from toolkit.battery import load_battery

        disturbance = load_battery(trial.battery).condition(trial.condition).disturbance
    r = execute(
        system,
        system.rest_state(),
        goal,
        seed=trial.seed,
        disturbance=disturbance,
        time_limit_s=trial.time_limit_s,
        checker=checker,
        **planning_arguments(spec),
    )
    out = r.to_json()
    record = {
        k: v for k, v in out.items() if k not in _BULKY and k not in ("scene", "seed", "planner")
    }
    record["task_success"] = record.pop("success")
    record["executed_states_sha256"] = digest(np.asarray(out.get("executed_states", [])))
    return record


def run_trial(trial: Trial) -> dict[str, Any]:
    """Plan or execute one trial; a flat record of every metric (JSON-ready, `jsonable`)."""
    from planners.goals import original_goal_filter

    spec = planner_label(trial.planner)
    if spec.derived:
        raise ArgumentError("--planners", f"{spec.label} is summarised from other rows, not run")
    if (spec.checker_mode != "off") != (trial.checker is not None):
        raise ArgumentError(
            "--checkpoint",
            f"planner {spec.label} {'needs' if trial.checker is None else 'takes no'} checkpoint",
        )
    checker = (
        _checker(trial.checker, trial.threshold, system_of(trial.scene).scene.name)
        if trial.checker is not None
        else None
    )
    system = _system(trial)
    goal = goal_of(trial)
    ends = grasp_positions_m(system, np.stack([system.rest_state(), goal]))
    head = {
        "index": trial.index,
        "scene": system.scene.name,
        "seed": trial.seed,
        "planner": spec.label,
        "registry_planner": spec.planner,
        "executed": trial.execute,
        "disturbance": trial.disturbance if trial.execute else None,
        "condition": trial.condition,
        "threshold": trial.threshold if checker is not None else None,
        "goal": [float(v) for v in goal],
        "ee_displacement_m": float(np.linalg.norm(ends[1] - ends[0])),
        "original_goal_admitted": original_goal_filter(system, system.rest_state(), goal).admitted,
    }
    body = (_execute_record if trial.execute else _plan_record)(trial, spec, checker, goal)
    return {**head, **body}


def preload(execute: bool = False, checker: bool = False) -> None:
    """Import what trials will need in this process, so that forked workers inherit it instead
    of importing it each (toppra alone imports SciPy and matplotlib: seconds per worker)."""
    import planners

    if execute:
        import toppra  # noqa: F401

        import planners.execution  # noqa: F401
        import toolkit.physics  # noqa: F401
    if checker:
        import learn.checker  # noqa: F401
