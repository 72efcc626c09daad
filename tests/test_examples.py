"""examples/greedy_planner.py, loaded by its file name as a scenario names it, and driven through
its "decision" port on synthetic segmentations: the target when it is graspable, else the
free graspable region nearest the target's estimate (the estimate, not the visible part,
decides), the highest free region while the target is not seen."""

import numpy as np
import pytest
from helpers import planner_decision, region

from pile_retrieval.diagrams.plugins import load_plugin
from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.plan_types import PlannerConfig
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.user_planner import UserPlanner

GREEDY = "examples/greedy_planner.py:GreedyPlanner"


def box(x, y, lx, ly, z):
    """Points of a flat box top centred at (x, y), lx by ly, at height z (W, m)."""
    return rectangle_points(x, y, lx, ly, 0.0, z)


# T (the target) under A at the middle; B and C alone on the table on either side of it.
T, A, B, C = 0, 1, 2, 3


def pile(covered: bool = True, seen: bool = True) -> Segmentation:
    t = box(0.62, 0.0, 0.14, 0.085, 0.04)
    if covered:  # A lies across T's middle
        t = t[np.abs(t[:, 0] - 0.62) > 0.0425]
    regions = [
        region(T, t, "T"),
        region(A, box(0.62, 0.0, 0.085, 0.14, 0.08) if covered else np.zeros((0, 3)), "A"),
        region(B, box(0.62, 0.17, 0.14, 0.085, 0.04), "B"),
        region(C, box(0.62, -0.17, 0.14, 0.085, 0.05), "C"),
    ]
    on_top = {T: [A] if covered else [], A: [], B: [], C: []}
    if not seen:
        return Segmentation(regions=regions[1:], target_index=None, on_top={0: [], 1: [], 2: []})
    return Segmentation(regions=regions, target_index=T, on_top=on_top)


def estimate_at(y: float) -> TargetEstimate:
    """T_e: a bag's top centred at (0.62, y), W, m."""
    return TargetEstimate(points=box(0.62, y, 0.14, 0.085, 0.04), method="icp")


@pytest.fixture(scope="module")
def greedy(request):
    cls = load_plugin("planner", GREEDY, request.config.rootpath)
    assert issubclass(cls, UserPlanner)
    return cls(PlannerConfig(), GRIPPER, TableGrid())


decide = planner_decision


def test_it_takes_the_free_graspable_region_nearest_the_target_estimate(greedy):
    # The estimate says where the target is: on A, or reaching out towards B or C.
    for y, nearest in ((0.0, A), (0.12, B), (-0.12, C)):
        d = decide(greedy, pile(), estimate_at(y))
        assert d.ok and d.region_index == nearest and not d.is_target, (y, d.reason)
        assert d.planner == "greedy" and "nearest" in d.reason and d.elapsed_ms > 0


def test_it_takes_the_target_when_the_target_is_graspable(greedy):
    d = decide(greedy, pile(covered=False), estimate_at(0.12))
    assert d.ok and d.region_index == T and d.is_target


def test_without_the_target_in_view_it_takes_the_highest_free_region(greedy):
    d = decide(greedy, pile(seen=False))
    assert d.ok and d.bag_name == "A"  # 8 cm high; C 5 cm, B 4 cm
    d = decide(greedy, pile(covered=False, seen=False))
    assert d.ok and d.bag_name == "C"
