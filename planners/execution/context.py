"""The systems one execution works with, owned in one place.

An execution needs three views of one scene: the scene's own `CoupledSystem` (what counts as
valid), a planning system that keeps the execution's margins (wider collision margin, a range of
motion narrowed by ``execution.planning_rom_margin_rad``: the robot tracks its plan within
millimetres, and a tremor at a boundary would cross it), and the scene's MuJoCo model. A cuff
that slips is a new grasp: `ExecutionContext.with_grasp_distance` gives the context of the same
scene with the grasp moved along the forearm (the physics, the simulated truth, stays).

Contexts are built once per system and kept in a declared cache keyed by the system
(`execution_context`); nothing is stored on the system itself, and a run never changes the
compiled model (each `toolkit.physics.Simulation` steps its own copy).
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass, field

from toolkit import CoupledSystem
from toolkit.batched_validity import share_batched_validity
from toolkit.physics import PhysicsModel, build_physics_model

_GRASP_RESOLUTION_M = 1e-5  # grasp distances are rounded to this in the context cache [m]


@dataclass(frozen=True)
class ExecutionContext:
    """The systems of one scene's executions.

    Attributes:
        system: The scene's own system: what is valid.
        planning: The same scene with the execution's margins, for planning (may be ``system``
            itself when the scene asks for no margins).
        fallbacks: Where a start or goal lies inside those margins: the scene with the
            collision margin only, with the range-of-motion margin only, then the scene's own
            system (each margin kept wherever the query allows it).
        physics: The scene's compiled MuJoCo model (never changed by a run).
        grasp_distance_m: Where the planning models hold the forearm, from the elbow [m].
    """

    system: CoupledSystem
    planning: CoupledSystem
    fallbacks: tuple[CoupledSystem, ...]
    physics: PhysicsModel
    grasp_distance_m: float
    _variants: dict[int, ExecutionContext] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def of(cls, system: CoupledSystem, physics: PhysicsModel | None = None) -> ExecutionContext:
        """Build the context of ``system`` (its scene needs the execution's four tables) on
        ``physics`` (default: the scene's own model, `toolkit.physics.build_physics_model`;
        bed bathing's has the wiper in it).

        Raises:
            SceneError: a table the execution needs is missing.
        """
        system.scene.require("timing", "physics", "disturbances", "execution")
        if physics is None:
            physics = build_physics_model(system.scene, system.model.tree)
        return cls._with(system, physics)

    @classmethod
    def _with(cls, system: CoupledSystem, physics: PhysicsModel) -> ExecutionContext:
        planning = planning_system(system)
        fallbacks = tuple(
            dict.fromkeys(
                (
                    planning_system(system, rom=False),
                    planning_system(system, collision=False),
                    system,
                )
            )
        )
        fallbacks = tuple(f for f in fallbacks if f is not planning)
        return cls(system, planning, fallbacks, physics, system.scene.grasp.distance_from_elbow_m)

    @property
    def planning_systems(self) -> tuple[CoupledSystem, ...]:
        """``planning``, then the ``fallbacks``: the systems a plan is tried on, in order."""
        return (self.planning, *self.fallbacks)

    def with_grasp_distance(self, distance_m: float) -> ExecutionContext:
        """This context with the planning models' grasp at ``distance_m`` from the elbow [m]
        (the cuff slipped); the physics model is this one's."""
        key = round(distance_m / _GRASP_RESOLUTION_M)
        if key == round(self.grasp_distance_m / _GRASP_RESOLUTION_M):
            return self
        if key not in self._variants:
            scene = self.system.scene
            grasp = dataclasses.replace(
                scene.grasp, distance_from_elbow_m=key * _GRASP_RESOLUTION_M
            )
            moved = CoupledSystem(dataclasses.replace(scene, grasp=grasp))
            ctx = ExecutionContext._with(moved, self.physics)
            for mine, theirs in zip(
                (self.system, *self.planning_systems),
                (ctx.system, *ctx.planning_systems),
                strict=True,
            ):
                _share_collision_geometry(mine, theirs)
            self._variants[key] = ctx
        return self._variants[key]


def planning_system(
    system: CoupledSystem, collision: bool = True, rom: bool = True
) -> CoupledSystem:
    """``system``'s scene with the execution's planning margins (``collision`` and range of
    motion, ``rom``), or ``system`` itself when both are the scene's own."""
    scene = system.scene
    tol, spec, human = scene.tolerances, scene.execution, scene.human
    margin = max(tol.collision_margin_m, spec.planning_collision_margin_m if collision else 0)
    gimbal = max(tol.gimbal_margin_rad, spec.planning_gimbal_margin_rad if rom else 0.0)
    rom = spec.planning_rom_margin_rad if rom else 0.0
    if margin == tol.collision_margin_m and rom == 0.0 and gimbal == tol.gimbal_margin_rad:
        return system
    lower = tuple(lo + rom for lo in human.rom_lower_rad)
    upper = tuple(hi - rom for hi in human.rom_upper_rad)
    narrowed = dataclasses.replace(human, rom_lower_rad=lower, rom_upper_rad=upper)
    wider = dataclasses.replace(tol, collision_margin_m=margin, gimbal_margin_rad=gimbal)
    return CoupledSystem(dataclasses.replace(scene, tolerances=wider, human=narrowed))


def _share_collision_geometry(source: CoupledSystem, target: CoupledSystem) -> None:
    """Give ``target`` the collision set and the batched validity test of ``source``: the same
    scene but for where the cuff holds the forearm, which moves a frame, not a collision body
    (extracting a collision set costs most of a second, a batched test tens of
    milliseconds)."""
    target.model.__dict__["collision_set"] = source.model.collision_set
    share_batched_validity(source, target)  # its bounds, tables and witnesses too


@dataclass(frozen=True)
class _Parts:
    """What `execution_context` keeps of a system's context: every part but the system itself
    (None where a part is the system), so that the cache, keyed weakly by the system, does not
    keep it alive; the moved-grasp variants are shared by every context rebuilt from it."""

    planning: CoupledSystem | None
    fallbacks: tuple[CoupledSystem | None, ...]
    physics: PhysicsModel
    variants: dict[int, ExecutionContext]

    @classmethod
    def of(cls, ctx: ExecutionContext) -> _Parts:
        def part(s: CoupledSystem) -> CoupledSystem | None:
            return None if s is ctx.system else s

        fallbacks = tuple(part(f) for f in ctx.fallbacks)
        return cls(part(ctx.planning), fallbacks, ctx.physics, ctx._variants)

    def context(self, system: CoupledSystem) -> ExecutionContext:
        def whole(s: CoupledSystem | None) -> CoupledSystem:
            return system if s is None else s

        return ExecutionContext(
            system,
            whole(self.planning),
            tuple(whole(f) for f in self.fallbacks),
            self.physics,
            system.scene.grasp.distance_from_elbow_m,
            self.variants,
        )


_CONTEXTS: weakref.WeakKeyDictionary[CoupledSystem, _Parts] = weakref.WeakKeyDictionary()


def execution_context(system: CoupledSystem | ExecutionContext) -> ExecutionContext:
    """The context of ``system``, built on first use and kept while the system lives (the
    cache holds the system weakly: a system no longer used elsewhere is freed, its context
    with it)."""
    if isinstance(system, ExecutionContext):
        return system
    parts = _CONTEXTS.get(system)
    if parts is None:
        ctx = ExecutionContext.of(system)
        _CONTEXTS[system] = _Parts.of(ctx)
        return ctx
    return parts.context(system)
