"""Grasp selection: the roll about the forearm and the distance from the elbow that leave the
largest share of the arm's range of motion valid.

The yield of a grasp is the share of arm angles ``q_H``, drawn uniformly in the range of motion,
for which the robot holds the arm on the inverse-kinematics branch of the rest pose (the way
`planners.sample_goal` solves it: same configuration flags) and the state passes every validity
test. The share for the in-limit branch nearest the rest angles (the analytic projector's rule, as
in ``eval.bench.plan``'s projection table) is counted too. A grasp whose rest pose is not valid is
never chosen: every plan starts there.

The search: a grid of rolls and distances on one sample of arm states (common random numbers, so
that candidates differ only by the grasp); the best distance of each roll, the best rolls first,
are the finalists, re-measured with the scene's own grasp on a fresh sample, so that the reported
yields carry no selection bias. Finalists differ in roll because neighbouring grasps tend to share
whatever splits their valid set (a plan benchmark then picks among them). Each state gets the
answer of `ValidityChecker.is_valid`: limits and contact residual one state at a time, collisions
batched by `BatchedValidity` (one per scene: the collision geometry does not depend on the grasp).
The arm's collisions with the body and furniture do not depend on the grasp either and are tested
once per state.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from tqdm import tqdm

from toolkit.batched_validity import BatchedValidity
from toolkit.errors import ArgumentError, SceneError, StateError
from toolkit.model import CoupledModel
from toolkit.projectors import AnalyticProjector
from toolkit.scene import GraspSpec, Scene
from toolkit.system import CoupledSystem

BRANCHES: tuple[str, ...] = ("rest", "nearest")
GRASP_KEYS: tuple[str, ...] = ("distance_from_elbow_m", "roll_about_forearm_deg")


@dataclass(frozen=True)
class GraspSearchConfig:
    """What the grasp search tries and how many arm states it spends.

    Attributes:
        rolls_deg: Rolls about the forearm of the grid [deg], each in (-180, 180].
        distances_m: Grasp distances from the elbow of the grid [m], each in (0, forearm
            length]; None: every 0.02 m from 0.05 m to the end of the forearm.
        samples: Arm states per candidate in the search (the same states for every candidate).
        finalists: How many rolls (each at its best distance) are re-measured on a fresh sample.
        holdout_samples: Arm states of that fresh sample.
        branch: Which yield ranks the candidates: ``rest`` (the rest pose's branch, default) or
            ``nearest`` (the in-limit branch nearest the rest angles).
    """

    rolls_deg: tuple[float, ...] = tuple(float(r) for r in range(-165, 181, 15))
    distances_m: tuple[float, ...] | None = None
    samples: int = 1000
    finalists: int = 8
    holdout_samples: int = 2000
    branch: str = "rest"

    def distances_for(self, scene: Scene) -> tuple[float, ...]:
        """The grid's distances [m]: ``distances_m``, or every 0.02 m from 0.05 m to the end of
        the scene's forearm."""
        if self.distances_m is not None:
            return self.distances_m
        fore = scene.human.forearm_length_m
        return tuple(round(d, 4) for d in np.arange(0.05, fore + 1e-9, 0.02))

    def check(self, scene: Scene) -> None:
        """Raise `ArgumentError`, naming the field, for a value this scene cannot use."""
        fore = scene.human.forearm_length_m
        if not self.rolls_deg or any(not -180.0 < r <= 180.0 for r in self.rolls_deg):
            raise ArgumentError("rolls_deg", f"need values in (-180, 180], got {self.rolls_deg}")
        distances = self.distances_for(scene)
        if not distances or any(not 0.0 < d <= fore for d in distances):
            raise ArgumentError(
                "distances_m", f"need values in (0, {fore}] (the forearm), got {distances}"
            )
        for name in ("samples", "finalists", "holdout_samples"):
            if getattr(self, name) < 1:
                raise ArgumentError(name, f"must be at least 1, got {getattr(self, name)}")
        if self.branch not in BRANCHES:
            raise ArgumentError("branch", f"{self.branch!r} is not one of {', '.join(BRANCHES)}")


@dataclass(frozen=True)
class GraspYield:
    """How much of the range of motion one grasp leaves valid, on one sample of arm states.

    Attributes:
        distance_from_elbow_m: Grasp distance from the elbow [m].
        roll_about_forearm_deg: Grasp roll about the forearm [deg].
        samples: Arm states drawn.
        valid_rest_branch: States valid with the robot on the rest pose's branch.
        valid_nearest_branch: States valid with the robot on the in-limit branch nearest the rest
            angles.
        unreachable: States whose grasp pose no robot branch reaches.
        arm_blocked: States whose arm collides with the body or furniture (invalid for any grasp).
        rest_valid: Whether the rest pose is valid with this grasp; when it is not, no state is
            run and the three counts above that depend on the grasp are 0.
        rest_reason: Why not (``""`` when it is).
    """

    distance_from_elbow_m: float
    roll_about_forearm_deg: float
    samples: int
    valid_rest_branch: int
    valid_nearest_branch: int
    unreachable: int
    arm_blocked: int
    rest_valid: bool
    rest_reason: str

    @property
    def grasp(self) -> GraspSpec:
        """The grasp as the scene stores it (roll in radians)."""
        return GraspSpec(self.distance_from_elbow_m, math.radians(self.roll_about_forearm_deg))

    @property
    def yield_rest_branch(self) -> float:
        """Valid share with the robot on the rest pose's branch."""
        return self.valid_rest_branch / self.samples

    @property
    def yield_nearest_branch(self) -> float:
        """Valid share with the robot on the branch nearest the rest angles."""
        return self.valid_nearest_branch / self.samples

    def score(self, branch: str) -> float:
        """The ranking yield (``branch``: one of `BRANCHES`); -1 when the rest pose is invalid."""
        if not self.rest_valid:
            return -1.0
        return self.yield_rest_branch if branch == "rest" else self.yield_nearest_branch


@dataclass(frozen=True)
class GraspSearchResult:
    """The outcome of `search_grasp`.

    Attributes:
        finalists: The finalists (one per roll) re-measured on the fresh sample, best first (the
            first is the choice, unless the caller rejects it, e.g. for plan success).
        current: The scene's own grasp on that same fresh sample.
        searched: Every candidate measured on the search sample, in the order tried.
        config: The search settings.
    """

    finalists: tuple[GraspYield, ...]
    current: GraspYield
    searched: tuple[GraspYield, ...]
    config: GraspSearchConfig

    @property
    def best(self) -> GraspYield:
        """The first finalist."""
        return self.finalists[0]


def scene_with_grasp(scene: Scene, grasp: GraspSpec) -> Scene:
    """The same scene holding the arm with ``grasp``."""
    if not 0.0 <= grasp.distance_from_elbow_m <= scene.human.forearm_length_m:
        raise ArgumentError(
            "grasp", f"distance {grasp.distance_from_elbow_m} m is off the forearm of the scene"
        )
    return dataclasses.replace(scene, grasp=grasp)


def sample_arm_states(scene: Scene, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` arm configurations (n, 4) [rad] uniform in the scene's range of motion."""
    lo, hi = np.array(scene.human.rom_lower_rad), np.array(scene.human.rom_upper_rad)
    return rng.uniform(lo, hi, size=(n, 4))


def arm_blocked(model: CoupledModel, q_H: np.ndarray) -> np.ndarray:
    """Whether each arm configuration (n, 4) collides with the scene's obstacles (n,) bool; the
    robot and the grasp play no part (the same collision requests, margin included, as
    `CoupledModel.first_collision`)."""
    x = np.zeros(10)
    out = np.zeros(len(q_H), dtype=bool)
    gm, gd = model.geom_model, model.geom_data
    for i, q in enumerate(q_H):
        x[6:] = q
        pin.updateGeometryPlacements(model.model, model.data, gm, gd, model.q_from_x(x))
        out[i] = any(pin.computeCollision(gm, gd, int(k)) for k in model.human_environment_pairs)
    return out


def _valid(
    system: CoupledSystem, collisions: BatchedValidity, rows: list[np.ndarray]
) -> np.ndarray:
    """`ValidityChecker.is_valid` of each state: its limit and residual stages one state at a
    time on ``system``, its collision stage batched (the collision geometry is the same for every
    grasp, so ``collisions`` may come from another grasp's system)."""
    valid = np.zeros(len(rows), dtype=bool)
    tol = system.scene.tolerances
    for i, x in enumerate(rows):
        err = system.constraint.error(x)
        valid[i] = system.validity.within_limits(x) is None and (
            err.pos_m <= tol.contact_pos_m and err.rot_rad <= tol.contact_rot_rad
        )
    if valid.any():
        valid[valid] = ~collisions.collides(np.array(rows)[valid])
    return valid


def collision_checker(scene: Scene) -> BatchedValidity:
    """The batched collision test of ``scene``'s geometry, which is the same for every grasp.

    Remembered per scene (the grasp, description and source aside) for the process's last few
    scenes: fitting the bounding shapes of the robot's meshes takes a few seconds.
    """
    key = repr(dataclasses.replace(scene, grasp=GraspSpec(0.0, 0.0), description="", source=""))
    if key not in _CHECKERS:
        while len(_CHECKERS) >= _CHECKERS_KEPT:
            _CHECKERS.pop(next(iter(_CHECKERS)))
        _CHECKERS[key] = BatchedValidity(CoupledSystem(scene))
    return _CHECKERS[key]


_CHECKERS: dict[str, BatchedValidity] = {}
_CHECKERS_KEPT = 4


def grasp_yield(
    scene: Scene,
    distance_from_elbow_m: float,
    roll_about_forearm_deg: float,
    q_H: np.ndarray,
    blocked: np.ndarray | None = None,
) -> GraspYield:
    """Measure one grasp on the arm states ``q_H`` (n, 4) [rad] (see the module docstring).

    ``blocked`` may pass `arm_blocked` of these states, computed once for many grasps.
    """
    q_H = np.asarray(q_H, dtype=float)
    if q_H.ndim != 2 or q_H.shape[1] != 4 or len(q_H) == 0:
        raise ArgumentError("q_H", f"expected shape (n, 4) with n >= 1, got {q_H.shape}")
    grasp = GraspSpec(distance_from_elbow_m, math.radians(roll_about_forearm_deg))
    system = CoupledSystem(scene_with_grasp(scene, grasp))
    if blocked is None:
        blocked = arm_blocked(system.model, q_H)
    collisions = collision_checker(scene)
    counts = {"rest": 0, "nearest": 0, "unreachable": 0}
    try:
        rest = system.rest_state()
        verdict = system.validity.is_valid(rest)
        rest_valid, rest_reason = verdict.valid, f"{verdict.reason} {verdict.detail}".strip()
    except StateError as exc:
        rest, rest_valid, rest_reason = None, False, str(exc)
    if rest_valid:  # a grasp whose rest pose is invalid is never chosen: its states are not run
        projector = AnalyticProjector(system.model, system.constraint, system.ik)
        same_rows, shared, near_rows = [], [], []  # shared: the nearest branch is the rest one
        for q in q_H[~blocked]:
            T = projector.transform_grasp_human_to_world(q)
            branches = system.ik.branches(T)
            if branches.shape[0] == 0:
                counts["unreachable"] += 1
                continue
            same = system.ik.same_branch(T, rest[:6])
            near = system.ik.nearest(T, rest[:6], branches)
            if same is not None:
                same_rows.append(np.concatenate([same, q]))
                shared.append(near is not None and np.array_equal(near.q, same))
            if near is not None and not (same is not None and shared[-1]):
                near_rows.append(np.concatenate([near.q, q]))
        valid = _valid(system, collisions, same_rows + near_rows)
        counts["rest"] = int(valid[: len(same_rows)].sum())
        counts["nearest"] = int(valid[: len(same_rows)][shared].sum())
        counts["nearest"] += int(valid[len(same_rows) :].sum())
    return GraspYield(
        distance_from_elbow_m,
        roll_about_forearm_deg,
        len(q_H),
        counts["rest"],
        counts["nearest"],
        counts["unreachable"],
        int(blocked.sum()),
        rest_valid,
        rest_reason,
    )


def _wrap_deg(roll: float) -> float:
    """A roll in (-180, 180] [deg], rounded to 1e-3 deg."""
    r = round(((roll + 180.0) % 360.0) - 180.0, 3)
    return 180.0 if r == -180.0 else r + 0.0


def _measure(
    scene: Scene,
    grasps: list[tuple[float, float]],
    q_H: np.ndarray,
    desc: str,
    progress: bool,
) -> list[GraspYield]:
    blocked = arm_blocked(collision_checker(scene).model, q_H)
    bar = tqdm(grasps, desc=desc, unit="grasp", disable=not progress, leave=False)
    return [grasp_yield(scene, d, r, q_H, blocked) for d, r in bar]


def search_grasp(
    scene: Scene,
    rng: np.random.Generator,
    config: GraspSearchConfig | None = None,
    progress: bool = False,
) -> GraspSearchResult:
    """Search the grasp of ``scene`` for the largest yield (see the module docstring).

    The same ``rng`` state gives the same result. Raises `ArgumentError` for a config the scene
    cannot use, `StateError` when no grasp of the grid holds the arm at rest validly.
    """
    if not isinstance(rng, np.random.Generator):
        raise ArgumentError("rng", f"expected a numpy.random.Generator, got {type(rng).__name__}")
    config = GraspSearchConfig() if config is None else config
    config.check(scene)
    q_H = sample_arm_states(scene, config.samples, rng)
    grid = [
        (round(d, 4), _wrap_deg(r)) for d in config.distances_for(scene) for r in config.rolls_deg
    ]
    grid = list(dict.fromkeys(grid))
    searched = _measure(scene, grid, q_H, f"grasp grid {scene.name}", progress)
    best: dict[float, GraspYield] = {}  # the best distance of each roll
    for y in searched:
        r = y.roll_about_forearm_deg
        if y.rest_valid and (
            r not in best or y.score(config.branch) > best[r].score(config.branch)
        ):
            best[r] = y
    if not best:
        raise StateError("no grasp of the grid holds the arm at rest in a valid state", "rest")
    ranked = sorted(best.values(), key=lambda y: -y.score(config.branch))[: config.finalists]
    fresh = sample_arm_states(scene, config.holdout_samples, rng)
    own = (scene.grasp.distance_from_elbow_m, math.degrees(scene.grasp.roll_about_forearm_rad))
    finals = [(y.distance_from_elbow_m, y.roll_about_forearm_deg) for y in ranked] + [own]
    measured = _measure(scene, finals, fresh, f"grasp hold-out {scene.name}", progress)
    finalists = sorted(measured[:-1], key=lambda y: -y.score(config.branch))
    return GraspSearchResult(tuple(finalists), measured[-1], tuple(searched), config)


_HEADER = re.compile(r"^\s*\[(\[)?\s*([^\]]+?)\s*\]")
_KEY_LINE = re.compile(r"^(\s*)([A-Za-z0-9_]+)(\s*=\s*)([^#\n]*?)(\s*(#.*)?)$")


def scene_text_with_grasp(
    text: str,
    distance_from_elbow_m: float,
    roll_about_forearm_deg: float,
    comment: str = "",
    source: str = "<string>",
) -> str:
    """The TOML text of a scene with the ``[grasp]`` keys set, every other line unchanged.

    The two value lines are edited in place (the roll's comment replaced by ``comment`` if given);
    the result is parsed back and must differ from ``text`` in those two values only.
    Raises `SceneError` when the file does not hold them as plain ``key = value`` lines of a
    ``[grasp]`` table.
    """
    values = {
        GRASP_KEYS[0]: float(distance_from_elbow_m),
        GRASP_KEYS[1]: float(roll_about_forearm_deg),
    }
    for name, value in values.items():
        if not math.isfinite(value):
            raise ArgumentError(name, f"must be a finite number, got {value}")
    if "\n" in comment or "\r" in comment:
        raise ArgumentError("comment", "must be one line")
    try:
        before = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}", source=source) from exc
    lines = text.splitlines(keepends=True)
    table, done = "", set()
    for i, line in enumerate(lines):
        header = _HEADER.match(line)
        if header:
            table = ("[]" if header.group(1) else "") + header.group(2).replace(" ", "")
            continue
        key = _KEY_LINE.match(line.rstrip("\r\n"))
        if table == "grasp" and key and key.group(2) in values and key.group(2) not in done:
            note = f"  # {comment}" if comment and key.group(2) == GRASP_KEYS[1] else key.group(5)
            end = line[len(line.rstrip("\r\n")) :]
            lines[i] = (
                f"{key.group(1)}{key.group(2)}{key.group(3)}{values[key.group(2)]!r}{note}{end}"
            )
            done.add(key.group(2))
    out = "".join(lines)
    expected: dict[str, Any] = dict(before)
    grasp = before.get("grasp")
    expected["grasp"] = {**(grasp if isinstance(grasp, dict) else {}), **values}
    try:
        after = tomllib.loads(out)
    except tomllib.TOMLDecodeError:
        after = None
    if done != set(GRASP_KEYS) or after != expected:
        raise SceneError(
            "cannot edit in place: expected the lines 'distance_from_elbow_m = ...' and "
            "'roll_about_forearm_deg = ...' in a [grasp] table",
            key="grasp",
            source=source,
        )
    return out
