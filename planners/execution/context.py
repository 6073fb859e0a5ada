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
from toolkit.execution_spec import require
from toolkit.physics import PhysicsModel, build_physics_model

_GRASP_RESOLUTION_M = 1e-5  # grasp distances are rounded to this in the context cache [m]


@dataclass(frozen=True)
class ExecutionContext:
    """The systems of one scene's executions.

    Attributes:
        system: The scene's own system: what is valid.
        planning: The same scene with the execution's margins, for planning (may be ``system``
            itself when the scene asks for no margins).
        physics: The scene's compiled MuJoCo model (never changed by a run).
        grasp_distance_m: Where the planning models hold the forearm, from the elbow [m].
    """

    system: CoupledSystem
    planning: CoupledSystem
    physics: PhysicsModel
    grasp_distance_m: float
    _variants: dict[int, ExecutionContext] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def of(cls, system: CoupledSystem) -> ExecutionContext:
        """Build the context of ``system`` (its scene needs the execution's four tables).

        Raises:
            SceneError: a table the execution needs is missing.
        """
        require(system.scene, "timing", "physics", "disturbances", "execution")
        physics = build_physics_model(system.scene, system.model.tree)
        return cls._with(system, physics)

    @classmethod
    def _with(cls, system: CoupledSystem, physics: PhysicsModel) -> ExecutionContext:
        return cls(
            system, planning_system(system), physics, system.scene.grasp.distance_from_elbow_m
        )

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
            self._variants[key] = ExecutionContext._with(moved, self.physics)
        return self._variants[key]


def planning_system(system: CoupledSystem) -> CoupledSystem:
    """``system``'s scene with the execution's planning margins (collision and range of
    motion), or ``system`` itself when both margins are the scene's own."""
    scene = system.scene
    tol, spec, human = scene.tolerances, scene.execution, scene.human
    margin = max(tol.collision_margin_m, spec.planning_collision_margin_m)
    rom = spec.planning_rom_margin_rad
    if margin == tol.collision_margin_m and rom == 0.0:
        return system
    lower = tuple(lo + rom for lo in human.rom_lower_rad)
    upper = tuple(hi - rom for hi in human.rom_upper_rad)
    narrowed = dataclasses.replace(human, rom_lower_rad=lower, rom_upper_rad=upper)
    wider = dataclasses.replace(tol, collision_margin_m=margin)
    return CoupledSystem(dataclasses.replace(scene, tolerances=wider, human=narrowed))


_CONTEXTS: weakref.WeakKeyDictionary[CoupledSystem, ExecutionContext] = weakref.WeakKeyDictionary()


def execution_context(system: CoupledSystem | ExecutionContext) -> ExecutionContext:
    """The context of ``system``, built on first use and kept while the system lives."""
    if isinstance(system, ExecutionContext):
        return system
    ctx = _CONTEXTS.get(system)
    if ctx is None:
        ctx = ExecutionContext.of(system)
        _CONTEXTS[system] = ctx
    return ctx
