"""On-policy data: waypoints of successful analytical plans and projected seeds near them.

The planner visits near-manifold states that random sampling rarely produces; a checker that
rejects them (a false negative) disconnects the trees. Harvesting those states and retraining
with a recall-oriented objective targets exactly that failure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from learn.dataset import Dataset, label_states
from planners import plan, sample_goal
from toolkit import CoupledSystem


@dataclass(frozen=True)
class OnPolicyConfig:
    """Harvest settings.

    Attributes:
        plans: Analytical plans to harvest from.
        waypoint_stride: Keep every n-th waypoint of each path.
        seeds_per_waypoint: Projected seeds drawn around each kept waypoint.
        seed_sigma_rad: Standard deviation of the arm-angle perturbation of a seed [rad].
        time_limit_s: Planning time limit per plan [s].
    """

    plans: int = 50
    waypoint_stride: int = 3
    seeds_per_waypoint: int = 2
    seed_sigma_rad: float = 0.1
    time_limit_s: float = 5.0


def harvest(
    system: CoupledSystem,
    config: OnPolicyConfig,
    rng: np.random.Generator,
    goal_seed: int = 50_000,
    progress: bool = True,
) -> Dataset:
    """Plan ``config.plans`` queries analytically and label their waypoints and nearby seeds.

    Goals use seeds ``goal_seed + i`` (apart from the evaluation goals of ``eval``, which start
    at 1000). Sources: ``on_policy_waypoint`` and ``on_policy_seed``.
    """
    projector = system.projector("analytic")
    rows: list[tuple[np.ndarray, str]] = []
    start = system.rest_state()
    for i in tqdm(range(config.plans), desc="on-policy plans", disable=not progress):
        goal = sample_goal(system, np.random.default_rng(goal_seed + i))
        r = plan(system, start, goal, seed=goal_seed + i, time_limit_s=config.time_limit_s)
        if not r.success:
            continue
        for x in r.path[:: config.waypoint_stride]:
            rows.append((x, "on_policy_waypoint"))
            for _ in range(config.seeds_per_waypoint):
                seed = x.copy()
                seed[6:] += rng.normal(0.0, config.seed_sigma_rad, 4)
                p = projector.project(seed)
                if p.success:
                    rows.append((p.x, "on_policy_seed"))
    xs = np.array([x for x, _ in rows]).reshape(-1, 10)
    return Dataset(
        x=xs,
        **label_states(system, xs),
        source=np.array([s for _, s in rows]),
        projector=np.array(["analytic"] * len(rows)),
        scene=system.scene.name,
        seed=int(goal_seed),
        x_lower=system.model.x_lower.copy(),
        x_upper=system.model.x_upper.copy(),
        stats={"plans": config.plans},
    )
