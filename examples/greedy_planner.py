"""A greedy planner, written against the public base class only: the target when it is free
and graspable, else the free graspable region nearest the target (the centre of its estimated
whole shape, T_e, in the table plane), else what the baseline does when nothing free can be
grasped. While the target is not seen, the free graspable region standing highest.

Name it in a scenario as `planner: {name: path/to/greedy_planner.py:GreedyPlanner}` (relative
to the scenario file), or on a command line (relative to the working directory):
`--planners nbo,examples/greedy_planner.py:GreedyPlanner`.
"""

import numpy as np

from pile_retrieval.systems.plan_types import PlanDecision
from pile_retrieval.systems.user_planner import Observation, UserPlanner


class GreedyPlanner(UserPlanner):
    label = "greedy"

    def plan(self, observation: Observation) -> PlanDecision:
        free = observation.free_graspable()  # {region: its grasp}, nothing on top of it
        target = observation.target  # its region index, None when it is not seen
        if target in free:
            return observation.pick(target, free[target], "greedy: the target is graspable")
        if not free:
            return observation.fallback("greedy: no free region is graspable")
        if target is None:
            i = max(free, key=lambda k: observation.scene.top_height(k))
            return observation.pick(i, free[i], "greedy: target not seen, the highest region")
        estimate = observation.target_estimate
        seen = estimate is not None and len(estimate.points) > 0
        points = estimate.points if seen else observation.segmentation.regions[target].points
        aim = np.asarray(points, float)[:, :2].mean(axis=0)  # W, m

        def distance(i: int) -> float:
            return float(np.linalg.norm(observation.centroid(i)[:2] - aim))

        i = min(free, key=distance)
        reason = f"greedy: the free graspable region nearest the target ({distance(i):.3f} m)"
        return observation.pick(i, free[i], reason)
