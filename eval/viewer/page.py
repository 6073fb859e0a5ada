"""One self-contained HTML page that animates a plan or an execution.

The page is drawn by meshcat's own browser viewer (its bundled ``main.min.js``, inlined, so it
opens offline): the UR5's visual meshes (example-robot-data, through the installed package), the
gripper, the person's arm capsules and the scene's primitive obstacles (body, furniture, mount),
which have collision geometry only. Each frame shows the contact residual, the smallest clearance
and the range-of-motion margins, computed with the toolkit's own model and validity checker.

The URL hash drives the page: ``#frame=K`` (from 0) or ``#t=SECONDS`` shows that frame, paused;
``hud=0`` hides the panel and the controls; ``eye=DX,DY,DZ`` places the camera at that offset
[m, world] from the scene's centre (``#frame=10&hud=0&eye=2,0.3,1.3``).
"""

from __future__ import annotations

import base64
import json
import math
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from eval.output import check_output_path, write_atomic
from eval.record_file import read_record, record_states
from toolkit.errors import ArgumentError

if TYPE_CHECKING:
    from toolkit.system import CoupledSystem

DEFAULT_RATE_HZ = 10.0  # playback rate of a path without timing [frames/s]
MAX_FRAMES = 1000  # longer motions are shown at this many evenly spaced samples
PROGRESS_MIN_FRAMES = 200  # a progress bar from this many frames on

_ROBOT_RGB = 0xB4BCC4
_COLORS = {"body": 0xE8B896, "furniture": 0x8FA3B8, "mount": 0x5A5F66, "arm": 0xD99A73}
_GRIPPER_RGB = 0x3A3F45
_BACKGROUND_RGB = (244, 246, 248)
_SHORT = {  # the panel's names of the arm joints
    "human_shoulder_flexion": "flexion",
    "human_shoulder_abduction": "abduction",
    "human_shoulder_external_rotation": "ext. rotation",
    "human_elbow_flexion": "elbow",
}


@dataclass(frozen=True)
class Motion:
    """States to show and, where the file has them, their times.

    Attributes:
        states: (n, 10) [rad], `toolkit.model.JOINT_NAMES` order.
        times_s: (n,) [s] from 0, or None (a path without timing).
        kind: ``"path"``, ``"trajectory"`` (a timed plan) or ``"execution"``.
        scene: The scene name the file names.
        label: One line about the source (planner, seed, success).
    """

    states: np.ndarray
    times_s: np.ndarray | None
    kind: str
    scene: str
    label: str


@dataclass(frozen=True)
class Overlay:
    """Objects drawn over a motion (a second robot, markers on the skin), each with a world pose
    per state of the motion and, optionally, a time at which it changes colour.

    Attributes:
        name: Its group in the page's scene tree.
        shapes: One coal shape per object (as the scene's geometry: box, sphere, cylinder,
            capsule, mesh).
        colors: Their colours (0xRRGGBB).
        poses: World poses per state of the motion (n, k, 4, 4).
        changes_at_s: Per object, the time it turns ``changed_color``, on the motion's clock
            (k,) [s]; NaN: never. None: no object changes.
        changed_color: The colour it turns (0xRRGGBB).
        counter: The panel's line that counts the objects changed so far (e.g. "wiped").
    """

    name: str
    shapes: tuple[Any, ...]
    colors: tuple[int, ...]
    poses: np.ndarray
    changes_at_s: np.ndarray | None = None
    changed_color: int = 0
    counter: str = ""


@dataclass(frozen=True)
class FrameMetrics:
    """Per-frame measures shown by the page.

    Attributes:
        contact_pos_m, contact_rot_rad: (n,) contact residual norms [m], [rad].
        clearance_m: (n,) smallest signed distance over the checked collision pairs [m].
        clearance_pair: The pair at that distance, per frame.
        rom_margin_rad: (n, 4) distance of each arm joint to its nearer range-of-motion limit
            [rad], negative outside the range.
        validity: The validity checker's reason per frame (``"ok"``, ``"collision"``, ...), with
            its detail.
    """

    contact_pos_m: np.ndarray
    contact_rot_rad: np.ndarray
    clearance_m: np.ndarray
    clearance_pair: tuple[str, ...]
    rom_margin_rad: np.ndarray
    validity: tuple[str, ...]


def frame_metrics(system: CoupledSystem, states: np.ndarray) -> FrameMetrics:
    """Contact residual, clearance, ROM margins and validity of each state (toolkit's own code)."""
    from tqdm import tqdm

    from toolkit.batched_validity import batched_validity
    from toolkit.human_arm import HUMAN_JOINT_NAMES

    m = system.model
    h = len(HUMAN_JOINT_NAMES)
    lower, upper = m.x_lower[-h:], m.x_upper[-h:]
    pos, rot, valid = [], [], []
    bar = tqdm(
        states, "view: frames", unit="frame", leave=False, disable=len(states) < PROGRESS_MIN_FRAMES
    )
    for x in bar:
        err = system.constraint.error(x)
        v = system.validity.is_valid(x)
        pos.append(err.pos_m)
        rot.append(err.rot_rad)
        valid.append(v.reason if v.valid else f"{v.reason}: {v.detail}")
    # the model's min_distance, by branch and bound over the pairs' bounds
    clear, closest = batched_validity(system).closest_pairs(states)
    arm = states[:, -h:]
    return FrameMetrics(
        np.array(pos),
        np.array(rot),
        clear,
        tuple(str(m.pairs[k]) for k in closest),
        np.minimum(arm - lower, upper - arm),
        tuple(valid),
    )


# -- reading plan and execution files ---------------------------------------------------------
def load_motion(path: str | Path) -> Motion:
    """Read a plan JSON (``m4c plan --json``/``-o``: ``path``, optional ``trajectory``) or an
    execution JSON (``m4c execute``: ``executed_states``, ``executed_times_s``).

    Raises:
        ArgumentError: (named by the file) it is missing, not JSON, or holds neither.
    """
    src = str(path)
    data = read_record(path)
    status = "solved" if data.get("success") else f"not solved: {data.get('reason') or '?'}"
    label = f"{data.get('planner', '?')}, seed {data.get('seed', '?')}, {status}"
    scene = str(data.get("scene") or "")
    if "executed_states" in data:
        states = record_states(data["executed_states"], "executed_states", src)
        times = data.get("executed_times_s")
        if times is None:
            raise ArgumentError(src, "has executed_states but no executed_times_s")
        times_s = _times(times, len(states), src, "executed_times_s")
        disturbance = data.get("disturbance", "?")
        return Motion(states, times_s, "execution", scene, f"execution ({disturbance}), {label}")
    if "path" not in data:
        raise ArgumentError(
            src, "is neither a plan (key 'path') nor an execution (key 'executed_states')"
        )
    traj = data.get("trajectory")
    if isinstance(traj, dict) and traj.get("positions"):
        states = record_states(traj["positions"], "trajectory.positions", src)
        times_s = _times(traj.get("times_s"), len(states), src, "trajectory.times_s")
        return Motion(states, times_s, "trajectory", scene, f"timed plan, {label}")
    if not data["path"]:
        raise ArgumentError(src, f"holds an empty path ({status}): nothing to show")
    return Motion(record_states(data["path"], "path", src), None, "path", scene, f"plan, {label}")


def _times(value: object, n: int, source: str, key: str) -> np.ndarray:
    try:
        t = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ArgumentError(source, f"{key} is not a numeric array: {exc}") from exc
    if t.shape != (n,) or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise ArgumentError(source, f"{key} must be {n} finite, non-decreasing times [s]")
    return t


# -- the scene as meshcat commands --------------------------------------------------------------
@dataclass(frozen=True)
class _Drawable:
    """One meshcat object that follows a Pinocchio geometry object (times ``correction``)."""

    path: str
    geom: Any  # meshcat geometry
    color: int
    geometry_index: int
    visual: bool  # of the visual geometry model, else of the collision one
    correction: np.ndarray  # 4x4, meshcat shape frame in the coal shape frame


def _capsule_mesh(
    radius_m: float, length_m: float, segments: int = 24
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a capsule along z (cap centres at +-length/2), as a surface of
    revolution; three.js computes its normals."""
    a = np.linspace(0.0, 0.5 * math.pi, segments // 2 + 1)
    rho = np.concatenate([radius_m * np.sin(a), radius_m * np.sin(a[::-1])])
    z = np.concatenate(
        [0.5 * length_m + radius_m * np.cos(a), -0.5 * length_m - radius_m * np.cos(a[::-1])]
    )
    th = np.linspace(0.0, 2 * math.pi, segments, endpoint=False)
    V = np.stack(
        [np.outer(rho, np.cos(th)), np.outer(rho, np.sin(th)), np.repeat(z[:, None], segments, 1)],
        axis=-1,
    ).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(len(z) - 1), np.arange(segments), indexing="ij")
    p, q = i * segments + j, i * segments + (j + 1) % segments
    F = np.concatenate(
        [np.stack([p, p + segments, q], -1), np.stack([q, p + segments, q + segments], -1)]
    )
    return V, F.reshape(-1, 3)


def _meshcat_geometry(shape: Any) -> tuple[Any, np.ndarray] | None:
    """A meshcat geometry for a coal shape and the correction of its frame, or None."""
    import coal
    import meshcat.geometry as g

    eye = np.eye(4)
    if isinstance(shape, coal.Box):
        return g.Box(list(2.0 * np.asarray(shape.halfSide))), eye
    if isinstance(shape, coal.Sphere):
        return g.Sphere(shape.radius), eye
    if isinstance(shape, coal.Cylinder):
        y_to_z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
        return g.Cylinder(2.0 * shape.halfLength, shape.radius), y_to_z
    if isinstance(shape, coal.Capsule):
        return g.TriangularMeshGeometry(*_capsule_mesh(shape.radius, 2.0 * shape.halfLength)), eye
    if isinstance(shape, coal.BVHModelBase):
        V = np.asarray(shape.vertices())
        F = np.array(
            [[t[0], t[1], t[2]] for t in (shape.tri_indices(k) for k in range(shape.num_tris))]
        )
        return g.TriangularMeshGeometry(V, F), eye
    return None


class _SceneDrawing:
    """The robot's visual meshes and the collision primitives of everything else."""

    def __init__(self, system: CoupledSystem) -> None:
        import warnings

        import pinocchio as pin

        with warnings.catch_warnings():  # meshcat 0.3.2 imports pyzmq's deprecated ioloop
            warnings.simplefilter("ignore", DeprecationWarning)
            import meshcat  # noqa: F401

        from toolkit.model import GRIPPER_LINK, robot_resources

        m = system.model
        self.model = m
        res = robot_resources(system.scene.robot.urdf, system.scene.robot.srdf)
        self.visual = pin.buildGeomFromUrdfString(
            m.model, m.urdf_text, pin.VISUAL, package_dirs=[str(res.package_dir)]
        )
        self.visual_data = pin.GeometryData(self.visual)
        self.collision_data = pin.GeometryData(m.geom_model)
        kind = {o.name: o.kind for o in system.scene.obstacles}
        drawn_links = set()
        items: list[_Drawable] = []
        for k, obj in enumerate(self.visual.geometryObjects):
            made = _meshcat_geometry(obj.geometry)
            if made is not None:  # Pinocchio's meshes come scaled already
                link = m.model.frames[obj.parentFrame].name
                drawn_links.add(link)
                items.append(_Drawable(f"robot/{obj.name}", made[0], _ROBOT_RGB, k, True, made[1]))
        for k, obj in enumerate(m.geom_model.geometryObjects):
            owner = m.owners[k]
            if owner in drawn_links:
                continue
            made = _meshcat_geometry(obj.geometry)
            if made is None:
                continue
            if owner == GRIPPER_LINK:
                group, color = "robot", _GRIPPER_RGB
            elif owner in kind:
                group, color = kind[owner], _COLORS.get(kind[owner], _COLORS["furniture"])
            else:
                group, color = "arm", _COLORS["arm"]
            items.append(_Drawable(f"{group}/{obj.name}", made[0], color, k, False, made[1]))
        self.items = tuple(items)
        models = (m.geom_model, self.visual)
        self.moving = tuple(
            d for d in items if models[d.visual].geometryObjects[d.geometry_index].parentJoint != 0
        )

    def poses(self, x: np.ndarray) -> list[np.ndarray]:
        """World 4x4 pose of every drawable at state ``x``."""
        import pinocchio as pin

        m = self.model
        q = m.q_from_x(x)
        pin.updateGeometryPlacements(m.model, m.data, m.geom_model, self.collision_data, q)
        pin.updateGeometryPlacements(m.model, m.data, self.visual, self.visual_data, q)
        datas = (self.collision_data, self.visual_data)
        return [
            datas[d.visual].oMg[d.geometry_index].homogeneous @ d.correction for d in self.items
        ]

    def commands(self, x0: np.ndarray) -> list[bytes]:
        """msgpack-encoded meshcat commands that build the scene at state ``x0``."""
        import meshcat.commands as mc
        import meshcat.geometry as g
        import umsgpack
        from meshcat.path import Path as MeshcatPath

        out = []
        for i, (d, T) in enumerate(zip(self.items, self.poses(x0), strict=True)):
            path = MeshcatPath(("m4c", *d.path.split("/")))
            material = g.MeshLambertMaterial(color=d.color)
            obj = g.Mesh(d.geom, material)
            # deterministic ids: the same motion writes the same page
            d.geom.uuid, material.uuid, obj.uuid = f"g{i}", f"m{i}", f"o{i}"
            out.append(umsgpack.packb(mc.SetObject(obj, path=path).lower()))
            out.append(umsgpack.packb(mc.SetTransform(T, path).lower()))
        return out


_DRAWINGS: weakref.WeakKeyDictionary[CoupledSystem, _SceneDrawing] = weakref.WeakKeyDictionary()


def _drawing(system: CoupledSystem) -> _SceneDrawing:
    """The system's drawing, built once per system (the meshes take a second to load)."""
    if system not in _DRAWINGS:
        _DRAWINGS[system] = _SceneDrawing(system)
    return _DRAWINGS[system]


def _pose7(T: np.ndarray) -> np.ndarray:
    """Position and quaternion (x, y, z, w) of a 4x4 transform."""
    import pinocchio as pin

    quat = pin.Quaternion(T[:3, :3]).coeffs()  # x, y, z, w
    return np.concatenate([T[:3, 3], quat])


def _camera(poses: list[np.ndarray]) -> dict[str, list[float]]:
    """Eye and target [m, world] that frame the scene: from +x (the supine person's head, the
    seated person's front), a little +y and above, looking at the centre of the drawn shapes."""
    pts = np.array([T[:3, 3] for T in poses])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.6)  # of the shapes' centres [m]
    direction = np.array([1.8, 0.3, 1.2])
    eye = centre + 3.2 * radius * direction / np.linalg.norm(direction)
    return {"eye": eye.tolist(), "target": centre.tolist()}


def _fmt(values: np.ndarray, spec: str = ".4g") -> list[float | None]:
    """JSON numbers at the panel's precision (``None`` for NaN or infinity)."""
    return [float(f"{v:{spec}}") if math.isfinite(v) else None for v in np.ravel(values)]


def write_view(
    system: CoupledSystem,
    states: np.ndarray,
    path: str | Path,
    times_s: np.ndarray | None = None,
    title: str = "",
    rate_hz: float = DEFAULT_RATE_HZ,
    flag: str = "",
    overlays: tuple[Overlay, ...] = (),
) -> Path:
    """Write one offline HTML page that animates ``states`` on ``system``'s scene.

    Args:
        system: The scene's system (its model draws and measures every frame).
        states: (n, 10) states [rad], `toolkit.model.JOINT_NAMES` order.
        path: The ``.html`` file to write (checked before any work, written atomically).
        times_s: (n,) times [s], non-decreasing: played at this timing. None: ``rate_hz``.
        title: Shown in the page's title and panel.
        rate_hz: Frames per second for a motion without times [1/s].
        flag: The option that named ``path``, for error messages (``"--view"``).
        overlays: More objects moving with the motion (`Overlay`).

    Returns:
        The path written. Motions longer than `MAX_FRAMES` are shown at that many evenly
        spaced samples, each at its own time.

    Raises:
        ArgumentError: bad ``states``, ``times_s`` or ``rate_hz``.
        OutputPathError: ``path`` cannot be written.
    """
    out = check_output_path(path, flag)
    from toolkit.model import JOINT_NAMES

    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or states.shape[1] != len(JOINT_NAMES) or len(states) == 0:
        raise ArgumentError(
            "states", f"expected shape (n>=1, {len(JOINT_NAMES)}), got {states.shape}"
        )
    if not np.all(np.isfinite(states)):
        raise ArgumentError("states", "holds NaN or infinite values")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ArgumentError("rate_hz", f"must be a positive number, not {rate_hz}")
    timed = times_s is not None
    if timed:
        times_s = np.asarray(times_s, dtype=float)
        if times_s.shape != (len(states),) or not np.all(np.isfinite(times_s)):
            raise ArgumentError(
                "times_s", f"expected {len(states)} finite times, got {times_s.shape}"
            )
        if np.any(np.diff(times_s) < 0):
            raise ArgumentError("times_s", "must not decrease")
        t0 = float(times_s[0])
        times_s = times_s - t0
    else:
        t0 = 0.0
        times_s = np.arange(len(states)) / rate_hz
    for o in overlays:
        k = len(o.shapes)
        if len(o.colors) != k or np.shape(o.poses) != (len(states), k, 4, 4):
            need = f"{k} colours and ({len(states)}, {k}, 4, 4) poses"
            raise ArgumentError("overlays", f"{o.name}: {k} shapes need {need}")
        if o.changes_at_s is not None and np.shape(o.changes_at_s) != (k,):
            raise ArgumentError("overlays", f"{o.name}: changes_at_s needs {k} times")
    n_given = len(states)
    keep = np.unique(np.round(np.linspace(0, n_given - 1, min(n_given, MAX_FRAMES))).astype(int))
    states, times_s = states[keep], times_s[keep]

    drawing = _drawing(system)
    metrics = frame_metrics(system, states)
    moving = [drawing.items.index(d) for d in drawing.moving]
    extra = sum(len(o.shapes) for o in overlays)
    poses = np.empty((len(states), len(moving) + extra, 7), dtype=np.float32)
    for f, x in enumerate(states):
        all_poses = drawing.poses(x)
        poses[f, : len(moving)] = [_pose7(all_poses[i]) for i in moving]
    commands = drawing.commands(states[0])
    paths, recolor, counters = [], [], []
    column = len(moving)
    for o in overlays:
        own = np.asarray(o.poses)[keep]
        for i, (shape, color) in enumerate(zip(o.shapes, o.colors, strict=True)):
            path = f"{o.name}/{i}"
            drawn, correction = _overlay_commands(path, shape, color, own[0, i], f"{o.name}{i}")
            commands += drawn
            poses[:, column] = [_pose7(T @ correction) for T in own[:, i]]
            paths.append("/m4c/" + path)
            column += 1
            if o.changes_at_s is not None and math.isfinite(o.changes_at_s[i]):
                at = float(o.changes_at_s[i]) - t0
                recolor.append({"path": "/m4c/" + path, "at_s": at, "before": color,
                                "after": o.changed_color})  # fmt: skip
        if o.counter and o.changes_at_s is not None:
            at = np.asarray(o.changes_at_s, dtype=float) - t0
            counters.append({"label": o.counter, "total": len(o.shapes),
                             "at_s": _fmt(np.sort(at[np.isfinite(at)]), ".6f")})  # fmt: skip
    from toolkit.human_arm import HUMAN_JOINT_NAMES

    timing = "real timing" if timed else f"no timing: {rate_hz:g} frames/s"
    if len(keep) < n_given:
        timing += f"; {len(keep)} of {n_given} samples"
    data = {
        "title": title or f"m4c: {system.scene.name}",
        "scene": system.scene.name,
        "timing": timing,
        "commands": [base64.b64encode(c).decode("ascii") for c in commands],
        "moving": ["/m4c/" + drawing.items[i].path for i in moving] + paths,
        "recolor": recolor,
        "counters": counters,
        "poses": base64.b64encode(poses.tobytes()).decode("ascii"),
        "times_s": _fmt(times_s, ".6f"),
        "camera": _camera(drawing.poses(states[0])),
        "background": list(_BACKGROUND_RGB),
        "metrics": {
            "contact_pos_m": _fmt(metrics.contact_pos_m),
            "contact_rot_rad": _fmt(metrics.contact_rot_rad),
            "clearance_m": _fmt(metrics.clearance_m),
            "clearance_pair": list(metrics.clearance_pair),
            "rom_margin_rad": [_fmt(r) for r in metrics.rom_margin_rad],
            "rom_joints": [_SHORT.get(n, n) for n in HUMAN_JOINT_NAMES],
            "validity": list(metrics.validity),
        },
    }
    return write_atomic(out, _page(data), flag)


def _overlay_commands(
    path: str, shape: Any, color: int, T: np.ndarray, uid: str
) -> tuple[list[bytes], np.ndarray]:
    """msgpack-encoded meshcat commands that draw one overlay object at ``T``, and the
    correction of its frame (`_meshcat_geometry`)."""
    import meshcat.commands as mc
    import meshcat.geometry as g
    import umsgpack
    from meshcat.path import Path as MeshcatPath

    made = _meshcat_geometry(shape)
    if made is None:
        raise ArgumentError("overlays", f"cannot draw a {type(shape).__name__}")
    geom, correction = made
    where = MeshcatPath(("m4c", *path.split("/")))
    material = g.MeshLambertMaterial(color=color)
    obj = g.Mesh(geom, material)
    geom.uuid, material.uuid, obj.uuid = f"g{uid}", f"m{uid}", f"o{uid}"
    return [
        umsgpack.packb(mc.SetObject(obj, path=where).lower()),
        umsgpack.packb(mc.SetTransform(T @ correction, where).lower()),
    ], correction


def _page(data: dict[str, Any]) -> str:
    """The page: `view_page.html` with meshcat's viewer script and the data inlined."""
    from importlib.resources import files

    import meshcat

    js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text("utf-8")
    template = files("eval.viewer").joinpath("view_page.html").read_text("utf-8")
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    title = data["title"].replace("&", "&amp;").replace("<", "&lt;")
    return (
        template.replace("@TITLE@", title)
        .replace("@DATA@", payload)
        .replace("@MESHCAT_JS@", js.replace("</script", "<\\/script"))
    )
