"""The agent planner (systems/agent_planner.py): its slots hold the regions' VALIDGRASPOBST
grasps, its mask says which, its decision is the slot the "action" input names (an empty or
missing slot gives up), and a slot holds the very grasp NBO takes of that region."""

import numpy as np
import pytest
from helpers import region

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.agent_planner import (
    AgentCandidates,
    AgentPlanner,
    agent_decision,
    slot_grasps,
)
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.plan_types import Exclusion, Exclusions, PlannerConfig
from pile_retrieval.systems.planner import NextBestOption
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid

# T (the target) under A across its middle; B and C alone on the table on either side.
T, A, B, C = 0, 1, 2, 3


def box(x, y, lx, ly, z):
    """Points of a flat box top centred at (x, y), lx by ly, at height z (W, m)."""
    return rectangle_points(x, y, lx, ly, 0.0, z)


def pile(covered: bool = True) -> Segmentation:
    t = box(0.62, 0.0, 0.14, 0.085, 0.04)
    if covered:
        t = t[np.abs(t[:, 0] - 0.62) > 0.0425]
    regions = [
        region(T, t, "T"),
        region(A, box(0.62, 0.0, 0.085, 0.14, 0.08) if covered else np.zeros((0, 3)), "A"),
        region(B, box(0.62, 0.17, 0.14, 0.085, 0.04), "B"),
        region(C, box(0.62, -0.17, 0.14, 0.085, 0.05), "C"),
    ]
    on_top = {T: [A] if covered else [], A: [], B: [], C: []}
    return Segmentation(regions=regions, target_index=T, on_top=on_top)


ESTIMATE = TargetEstimate(points=box(0.62, 0.0, 0.14, 0.085, 0.04), method="icp")


@pytest.fixture(scope="module")
def agent():
    return AgentPlanner(PlannerConfig(), GRIPPER, TableGrid())


def context(system, seg, action, exclusions=None):
    ctx = system.CreateDefaultContext()
    system.GetInputPort("segmentation").FixValue(ctx, seg)
    system.GetInputPort("target_estimate").FixValue(ctx, ESTIMATE)
    if exclusions is not None:
        system.GetInputPort("exclusions").FixValue(ctx, exclusions)
    system.GetInputPort("action").FixValue(ctx, [float(action)])
    return ctx


def test_the_mask_marks_the_graspable_regions_slots(agent):
    ctx = context(agent, pile(), 0)
    mask = agent.GetOutputPort("action_mask").Eval(ctx)
    assert mask.shape == (agent.slots,)
    # A lies on T, so T has no valid grasp; A, B and C have; no regions past C.
    assert list(np.flatnonzero(mask)) == [A, B, C]


def test_the_decision_picks_the_named_slot(agent):
    for k in (A, B, C):
        d = agent.GetOutputPort("decision").Eval(context(agent, pile(), k))
        assert d.ok and d.region_index == k and d.bag_name == "ABC"[k - 1]
        assert not d.is_target and d.planner == "agent"
    d = agent.GetOutputPort("decision").Eval(context(agent, pile(covered=False), T))
    assert d.ok and d.region_index == T and d.is_target
    assert d.p_WO is not None and d.ends_W is not None  # the supervisor places it by them


@pytest.mark.parametrize("action", [T, 7, -1, 1000])
def test_an_action_without_a_grasp_gives_up(agent, action):
    d = agent.GetOutputPort("decision").Eval(context(agent, pile(), action))
    assert not d.ok and not d.acts and "names no grasp" in d.reason


def test_an_excluded_grasp_is_not_listed_again(agent):
    first = agent.GetOutputPort("candidates").Eval(context(agent, pile(), B)).decisions[B].grasp
    ex = Exclusions(grasps=[Exclusion(first.x, first.y, first.theta, "missed")])
    again = agent.GetOutputPort("candidates").Eval(context(agent, pile(), B, ex)).decisions[B]
    assert again is None or not ex.near_grasp(again.grasp.x, again.grasp.y, again.grasp.theta)


def test_a_slot_holds_the_grasp_nbo_takes():
    config = PlannerConfig()
    nbo = NextBestOption(config, GRIPPER, TableGrid())
    agent = AgentPlanner(config, GRIPPER, TableGrid())
    for seg in (pile(), pile(covered=False)):
        ctx = nbo.CreateDefaultContext()
        nbo.GetInputPort("segmentation").FixValue(ctx, seg)
        nbo.GetInputPort("target_estimate").FixValue(ctx, ESTIMATE)
        d = nbo.GetOutputPort("decision").Eval(ctx)
        assert d.ok
        mine = agent.GetOutputPort("decision").Eval(context(agent, seg, d.region_index))
        assert mine.region_index == d.region_index
        np.testing.assert_allclose(
            mine.grasp.X_WG.GetAsMatrix4(), d.grasp.X_WG.GetAsMatrix4(), atol=1e-12
        )
        np.testing.assert_allclose(mine.p_WO, d.p_WO, atol=1e-12)


def test_slot_grasps_pads_past_the_last_region():
    from pile_retrieval.systems.planner import planner_bank
    from pile_retrieval.systems.scene import Scene

    bank = planner_bank(PlannerConfig(), GRIPPER, TableGrid())
    seg = pile(covered=False)
    grasps = slot_grasps(Scene.from_segmentation(seg, bank), T, None, 6)
    # A has no points uncovered; slots 4 and 5 have no region.
    assert [g is not None for g in grasps] == [True, False, True, True, False, False]
    empty = AgentCandidates([None] * 3)
    assert agent_decision(empty, float("nan"), "agent").reason.startswith("agent: action -1")
