"""``m4c execute``: plan, time, execute in MuJoCo under a disturbance, repair and replan."""

from __future__ import annotations

import argparse
import json
import sys

from eval import arguments as arg
from toolkit.execution_spec import DEFAULT_DISTURBANCE, DISTURBANCES, disturbance_components


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default="supine", help="supine, seated, or a scene TOML path")
    p.add_argument("--seed", type=int, default=0, help="plan, goal and disturbance seed")
    p.add_argument("--goal-seed", type=int, help="seed of the goal sampler (default: --seed)")
    p.add_argument("--planner", default="crrtc", help="any planner of m4c plan")
    p.add_argument("--projector", default="analytic", help="as for m4c plan")
    arg.add_time_limits(p, mppi=False)
    p.add_argument(
        "--checker",
        metavar="CHECKPOINT",
        help="learned checker (filter mode): a checkpoint, or builtin (shipped: supine, seated)",
    )
    arg.add_threshold(p)
    p.add_argument(
        "--disturbance",
        default=DEFAULT_DISTURBANCE,
        help=f"what disturbs the execution: {', '.join(DISTURBANCES)}, or several joined by + "
        "(tremor+spasticity); magnitudes in the scene's [disturbances]",
    )
    p.add_argument(
        "--condition",
        metavar="BATTERY:NAME",
        help="run under a battery's condition (its disturbance, magnitudes and person), e.g. "
        "'clinical:resistance 30 N m' (urdf/batteries); replaces --disturbance",
    )
    p.add_argument(
        "--person", help="the arm of a person of urdf/persons (p5_woman, p95_man) or a TOML path"
    )
    p.add_argument(
        "--disturbance-scale", type=float, default=1.0, help="multiplies the magnitudes (>= 0)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout, only")
    p.add_argument("-o", "--output", help="also write the JSON result to this file")
    p.add_argument("--view", help="also write an HTML animation of the execution to this file")
    p.add_argument(
        "--record",
        metavar="NAME.mcap",
        help="also record the run as a rosbag2 (MCAP, ROS 2 CDR) in the new directory NAME: "
        "both chains' joints, the grasp force and the monitor's events at the monitor rate, for "
        "Foxglove and ros2 bag play (needs the 'ros' extra)",
    )


def _summary(r) -> str:
    lines = [
        f"scene {r.scene}  seed {r.seed}  planner {r.planner}  disturbance {r.disturbance}",
        f"success: {r.success}" + (f"  ({r.reason})" if r.reason else ""),
        f"executed {r.executed_time_s:.2f} s simulated in {r.wall_time_s:.2f} s wall "
        f"({r.real_time_factor:.1f}x real time); replans {r.replans}, repairs {r.repairs}",
        f"monitor: slow-downs {r.slowdowns}, holds {r.holds}, yields {r.yields}, "
        f"re-grasp estimates {r.regrasps}"
        + (
            f" (slip {r.slip_simulated_m * 1e3:.2f} mm simulated, "
            f"{r.slip_estimated_m * 1e3:.2f} mm estimated)"
            if r.slip_simulated_m or r.slip_estimated_m
            else ""
        ),
        f"planning: initial {r.initial_planning_time_s * 1e3:.0f} ms, "
        f"total {r.total_planning_time_s * 1e3:.0f} ms",
        f"grasp: max residual {r.max_contact_pos_error_m:.1e} m, "
        f"{r.max_contact_rot_error_rad:.1e} rad; force: peak {r.peak_grasp_force_n:.0f} N, "
        f"held {r.quasi_static_force_n:.0f} N",
        f"min clearance {r.min_clearance_m * 1e3:.1f} mm; max ROM overshoot "
        f"{r.max_rom_overshoot_rad:.3f} rad; peak arm speed {r.peak_arm_speed_rad_s:.2f} rad/s; "
        f"goal error {r.goal_error_m * 1e3:.1f} mm",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import math

    import numpy as np

    from eval.output import check_new_directory, check_output_path, write_atomic
    from eval.record_file import scene_reference
    from planners.execution import execute
    from planners.goals import sample_goal
    from toolkit import ArgumentError, CoupledSystem, load_scene

    if not (math.isfinite(args.disturbance_scale) and args.disturbance_scale >= 0):
        raise ArgumentError("--disturbance-scale", f"must be >= 0, got {args.disturbance_scale}")
    disturbance_components(args.disturbance)
    from planners.registry import planner_spec

    spec = planner_spec(args.planner)
    arg.check_checker_options(args.checker, args.threshold, spec)
    for flag, path in (("-o", args.output), ("--view", args.view)):
        if path:
            check_output_path(path, flag)
    if args.record:
        from eval.export.ros2_bag import recording_path, typestore

        check_new_directory(recording_path(args.record), "--record")
        typestore("--record")  # rosbags installed: refused now, not after the run
    scene = base_scene = load_scene(args.scene)
    disturbance = args.disturbance
    if args.condition:
        from toolkit.battery import load_condition

        condition = load_condition(args.condition)
        scene, disturbance = condition.apply(scene), condition.disturbance
    if args.person:
        from toolkit.battery import load_person

        scene = load_person(args.person).apply(scene)
    system = CoupledSystem(scene)
    start = system.rest_state()
    goal_seed = args.seed if args.goal_seed is None else args.goal_seed
    goal = sample_goal(system, np.random.default_rng(goal_seed), reference=start)
    checker = arg.learned_checker(args.checker, args.threshold, system.scene.name)
    result = execute(
        system,
        start,
        goal,
        planner=args.planner,
        seed=args.seed,
        disturbance=disturbance,
        disturbance_scale=args.disturbance_scale,
        projector=args.projector,
        time_limit_s=args.time_limit,
        options=spec.options("filter" if checker else "off"),
        checker=checker,
    )
    out = {
        **result.to_json(),
        **scene_reference(base_scene),
        "condition": args.condition,
        "person": args.person,
    }
    if args.output:
        write_atomic(args.output, json.dumps(out), "-o")
    if args.view:
        from eval.viewer.page import write_view

        write_view(system, result.executed_states, args.view, times_s=result.executed_times_s)
    recording = None
    if args.record:
        from eval.export.ros2_bag import write_recording

        recording = write_recording(out, args.record)
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    else:
        print(_summary(result))
        for e in result.events:
            print(f"  {e.time_s:7.2f} s  {e.action:<17} {e.detail}")
        for flag, path in (
            ("result", args.output),
            ("animation", args.view),
            ("recording", recording),
        ):
            if path:
                print(f"{flag} written to {path}")
    return 0 if result.success else 1
