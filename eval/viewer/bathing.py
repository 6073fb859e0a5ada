"""The page of a bathing trial: the holder and the arm as `eval.viewer.page` draws any motion,
with the wiper and the skin targets over it (`eval.viewer.page.Overlay`).

The motion is the trial's record in simulated time: each round's wiping (the holder holding,
the wiper as measured) and the holder's repositionings after it (the wiper at its rest). The
wiper is drawn with its robot's visual meshes and its tool's collision shapes (rod, plate,
pad); each target is a small sphere on the skin that turns from red to green at the time it was
wiped (with the pad's force in the band), and the panel counts them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from eval.viewer.page import Overlay, write_view

if TYPE_CHECKING:
    from planners.bathing import BathingResult
    from toolkit.bathing import BathingTask

TARGET_RADIUS_M = 0.006  # a target's marker [m]
UNWIPED_RGB = 0xC0392B
WIPED_RGB = 0x27AE60
WIPER_RGB = 0x9AA5B1
TOOL_RGB = 0x2E86C1


def trial_motion(result: BathingResult, rest: np.ndarray) -> tuple[np.ndarray, ...]:
    """The trial's times (n,) [s], holder-and-arm states (n, 10) and wiper angles (n, 6) [rad],
    in time order: each round's wiping, then its repositionings (the wiper at ``rest``)."""
    times, states, wiper = [], [], []
    for r in result.rounds:
        w = r.wiping
        times.append(w.times_s)
        states.append(w.states)
        wiper.append(w.wiper_q)
        for e in r.repositioning:
            times.append(e.executed_times_s)
            states.append(e.executed_states)
            wiper.append(np.repeat(rest[None], len(e.executed_states), axis=0))
    t = np.concatenate(times) if times else np.empty(0)
    order = np.argsort(t, kind="stable")
    return (
        t[order],
        np.concatenate(states).reshape(-1, 10)[order],
        np.concatenate(wiper).reshape(-1, 6)[order],
    )


def write_bathing_view(
    task: BathingTask, result: BathingResult, path: str | Path, flag: str = ""
) -> Path:
    """Write the page of ``result`` (a trial of ``task``) to ``path``.

    Raises:
        ArgumentError: the trial recorded no motion.
        OutputPathError: ``path`` cannot be written.
    """
    import coal
    import pinocchio as pin

    from toolkit import ArgumentError, CoupledSystem
    from toolkit.bathing import WiperModel, skin_targets
    from toolkit.model import robot_resources

    system = CoupledSystem(task.scene)
    wiper = WiperModel(system.scene, task)
    times, states, wiper_q = trial_motion(result, wiper.rest)
    if not len(times):
        raise ArgumentError("result", "the trial recorded no motion to show")
    res = robot_resources(system.scene.robot.urdf, system.scene.robot.srdf)
    visual = pin.buildGeomFromUrdfString(
        wiper.model, wiper.urdf_text, pin.VISUAL, package_dirs=[str(res.package_dir)]
    )
    tool = [
        k
        for k, o in enumerate(wiper.geometry.geometryObjects)
        if wiper.parts[k] in ("rod", "plate", "pad_link")
    ]
    vdata, cdata = pin.GeometryData(visual), pin.GeometryData(wiper.geometry)
    shapes = [o.geometry for o in visual.geometryObjects] + [
        wiper.geometry.geometryObjects[k].geometry for k in tool
    ]
    poses = np.empty((len(times), len(shapes), 4, 4))
    for f, q in enumerate(wiper_q):
        pin.updateGeometryPlacements(wiper.model, wiper.data, visual, vdata, q)
        pin.updateGeometryPlacements(wiper.model, wiper.data, wiper.geometry, cdata, q)
        poses[f] = [M.homogeneous for M in vdata.oMg] + [cdata.oMg[k].homogeneous for k in tool]
    robot = Overlay(
        "wiper",
        tuple(shapes),
        (WIPER_RGB,) * len(visual.geometryObjects) + (TOOL_RGB,) * len(tool),
        poses,
    )
    targets = skin_targets(system.scene, task.targets)
    m = system.model
    frames = {link: m.model.getFrameId(link) for link in set(targets.links)}
    spots = np.empty((len(times), len(targets), 4, 4))
    spots[:] = np.eye(4)
    for f, x in enumerate(states):
        m.forward(x)
        for i, link in enumerate(targets.links):
            M = m.data.oMf[frames[link]]
            spots[f, i, :3, 3] = M.rotation @ targets.positions_link_m[i] + M.translation
    markers = Overlay(
        "targets",
        (coal.Sphere(TARGET_RADIUS_M),) * len(targets),
        (UNWIPED_RGB,) * len(targets),
        spots,
        changes_at_s=np.asarray(result.wiped_at_s, dtype=float),
        changed_color=WIPED_RGB,
        counter="targets wiped",
    )
    title = (
        f"m4c bathe: {task.name}, {result.options.next_pose} next pose, seed {result.seed}, "
        f"coverage {result.coverage:.2f}"
    )
    return write_view(system, states, path, times, title, flag=flag, overlays=(robot, markers))
