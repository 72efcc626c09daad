"""The random planner, the floor that a new planner must clear: a region drawn uniformly among
the free graspable ones (nothing on top, VALIDGRASPOBST passes: Observation.free_graspable),
the target among them, so that it retrieves the target when it happens to draw it; with none,
what the baseline does then (Observation.fallback: another graspable region, a yielding
grasp, a push, the least obstructed grasp, else it gives up).

A planner holds no state, so the draw is seeded by the planner config's seed (the scenario's,
offset by the trial) and by what changes from one decision to the next: the number of regions,
their total area and the number of exclusions (draw_key). The same episode draws the same
again; another seed draws otherwise.
"""

import numpy as np

from pile_retrieval.systems.plan_types import PlanDecision
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.user_planner import Observation, UserPlanner


def draw_key(seed: int, scene: Scene) -> list[int]:
    """The seed of one decision's draw (numpy's default_rng takes the list): the planner's
    seed, the number of regions, their total area (points) and the number of exclusions."""
    ex = scene.exclusions
    excluded = len(ex.grasps) + len(ex.objects) + len(ex.pushes) + len(ex.pushed)
    return [int(seed), len(scene), int(round(sum(scene.area))), excluded]


def draw(candidates: list, key: list[int]) -> int:
    """One of `candidates`, each as likely, drawn from default_rng(key)."""
    return candidates[int(np.random.default_rng(key).integers(len(candidates)))]


class RandomPlanner(UserPlanner):
    """Uniform over the free graspable regions, seeded (the module docstring)."""

    label = "random"

    def plan(self, observation: Observation) -> PlanDecision:
        free = observation.free_graspable()
        if not free:
            return observation.fallback("random: no region with nothing on top is graspable")
        key = draw_key(observation.config.seed or 0, observation.scene)
        i = draw(sorted(free), key)
        return observation.pick(
            i, free[i], f"random: drawn among the free graspable regions {sorted(free)} ({key})"
        )
