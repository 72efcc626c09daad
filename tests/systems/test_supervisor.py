"""The supervisor's state machine in isolation: FixValue its inputs, step it with a Simulator,
read its outputs."""

import numpy as np
import pytest
from pydrake.all import AbstractValue, RigidTransform, Simulator

from pile_retrieval.systems.grasping import Grasp
from pile_retrieval.systems.pick_interface import PickStatus
from pile_retrieval.systems.plan_types import PlanDecision
from pile_retrieval.systems.push_action import PushStatus, broadside_yaw
from pile_retrieval.systems.push_types import PushDecision
from pile_retrieval.systems.supervisor import (
    EpisodeMode,
    Supervisor,
    SupervisorParams,
    TargetCheck,
    pick_request,
)

PLACE, DROP = [0.30, -0.45, 0.05], [0.30, 0.45, 0.05]


def grasp_at(x, y) -> Grasp:
    return Grasp(
        X_WG=RigidTransform([x, y, 0.05]),
        width=0.1,
        x=x,
        y=y,
        theta=0.0,
        object_width=0.085,
        response=1.0,
        obstacle_response=1.0,
    )


def decision(what="red", is_target=True, ok=True) -> PlanDecision:
    return PlanDecision(
        planner="test",
        bag_name=what,
        is_target=is_target,
        grasp=grasp_at(0.6, 0.0) if ok else None,
        reason="test",
        p_WO=np.array([0.6, 0.0, 0.02]),
    )


def push_decision(x=0.6) -> PlanDecision:
    return PlanDecision(
        planner="test",
        bag_name="blue",
        reason="test push",
        push=PushDecision(
            policy="target_branch",
            region_index=1,
            bag_name="blue",
            p_W_start=np.array([x, 0.0, 0.02]),
            direction=np.array([0.0, 1.0]),
            distance=0.05,
            standoff=0.01,
        ),
    )


def make(max_actions=15, d=None, target=TargetCheck()):
    sup = Supervisor(
        PLACE, DROP, SupervisorParams(settle_s=0.2, between_s=0.1, max_actions=max_actions)
    )
    ctx = sup.CreateDefaultContext()
    sup.GetInputPort("decision").FixValue(ctx, AbstractValue.Make(d or decision()))
    sup.GetInputPort("status").FixValue(ctx, AbstractValue.Make(PickStatus()))
    sup.GetInputPort("push_status").FixValue(ctx, AbstractValue.Make(PushStatus()))
    sup.GetInputPort("target_check").FixValue(ctx, AbstractValue.Make(target))
    sim = Simulator(sup, ctx)
    sim.Initialize()
    return sup, ctx, sim


def state(sup, ctx):
    return sup.GetOutputPort("state").Eval(ctx)


def test_ports_are_named():
    sup = Supervisor(PLACE, DROP)
    assert [sup.get_input_port(i).get_name() for i in range(sup.num_input_ports())] == [
        "decision",
        "status",
        "target_check",
        "push_status",
    ]
    assert [sup.get_output_port(i).get_name() for i in range(sup.num_output_ports())] == [
        "request",
        "push_request",
        "exclusions",
        "state",
        "awaiting_decision",
    ]


def test_request_sends_the_target_to_the_place_and_others_to_the_bin():
    p = SupervisorParams()
    r = pick_request(decision("red", True), PLACE, DROP, p)
    assert np.allclose(r.place, PLACE) and r.release_height == p.place_release_height
    np.testing.assert_allclose(r.X_WG.multiply(r.p_GO), [0.6, 0.0, 0.02], atol=1e-12)
    r = pick_request(decision("blue", False), PLACE, DROP, p)
    assert np.allclose(r.place, DROP) and r.release_height == p.drop_release_height
    assert r.what == "blue" and r.width == 0.1
    assert not np.any(r.up_G)  # set down as held


def test_an_object_target_set_down_upright_carries_its_axis_into_the_request():
    d = decision("red", True)
    d.place_height, d.up_W = 0.05, np.array([0.6, 0.0, 0.8])
    r = pick_request(d, PLACE, DROP, SupervisorParams())
    np.testing.assert_allclose(r.X_WG.rotation().multiply(r.up_G), d.up_W, atol=1e-12)
    assert r.place[2] == 0.05


def test_settles_plans_picks_and_succeeds():
    sup, ctx, sim = make()
    sim.AdvanceTo(0.15)
    assert state(sup, ctx).mode == EpisodeMode.SETTLE
    assert sup.GetOutputPort("request").Eval(ctx).id < 0  # no request yet
    assert not sup.GetOutputPort("awaiting_decision").Eval(ctx)
    sim.AdvanceTo(0.22)
    assert state(sup, ctx).mode == EpisodeMode.PLAN
    assert sup.GetOutputPort("awaiting_decision").Eval(ctx)
    sim.AdvanceTo(0.4)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.PICK and len(s.decisions) == 1
    req = sup.GetOutputPort("request").Eval(ctx)
    assert req.id == 1 and req.what == "red"
    # The pick finishes and the target rests at its place: DONE.
    sup.GetInputPort("status").FixValue(
        ctx, AbstractValue.Make(PickStatus(request_id=1, outcome="done", t_start=0.3, t_end=0.5))
    )
    sup.GetInputPort("target_check").FixValue(
        ctx, AbstractValue.Make(TargetCheck(at_place=True, at_rest=True))
    )
    sim.AdvanceTo(1.0)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.DONE and s.n_actions == 1 and "rests" in s.reason
    assert s.actions[0].status.outcome == "done" and s.actions[0].decision == 1


def test_a_target_at_its_place_but_moving_is_not_done():
    sup, ctx, sim = make(target=TargetCheck(at_place=True, at_rest=False))
    sim.AdvanceTo(2.0)
    s = state(sup, ctx)
    assert s.mode in (EpisodeMode.SETTLE, EpisodeMode.PLAN) and not s.finished
    assert s.decisions == []  # it waits for the target to rest, it does not plan
    sup.GetInputPort("target_check").FixValue(
        ctx, AbstractValue.Make(TargetCheck(at_place=True, at_rest=True))
    )
    sim.AdvanceTo(2.5)
    assert state(sup, ctx).mode == EpisodeMode.DONE


def _finish(sup, ctx, outcome):
    """Reports the current request as finished with `outcome`."""
    req = sup.GetOutputPort("request").Eval(ctx)
    sup.GetInputPort("status").FixValue(
        ctx, AbstractValue.Make(PickStatus(request_id=req.id, outcome=outcome, detail="test"))
    )


def test_a_failed_grasp_is_excluded_and_planned_again_never_the_end():
    sup, ctx, sim = make(max_actions=5)
    sim.AdvanceTo(0.4)
    for k in range(1, 5):
        assert state(sup, ctx).mode == EpisodeMode.PICK
        _finish(sup, ctx, "missed")
        sim.AdvanceTo(ctx.get_time() + 0.3)
        ex = sup.GetOutputPort("exclusions").Eval(ctx)
        assert len(ex.grasps) == k and ex.grasps[-1].reason == "missed"
        assert (ex.grasps[-1].x, ex.grasps[-1].y) == pytest.approx((0.6, 0.0))
        # The same object failed object_failures times: it is excluded as a whole.
        assert len(ex.objects) == max(0, k - SupervisorParams().object_failures + 1)
    s = state(sup, ctx)
    assert s.n_actions == 4 and not s.finished and len(s.decisions) == 5
    # A success clears the failed ones: the pile changed.
    _finish(sup, ctx, "done")
    sim.AdvanceTo(ctx.get_time() + 0.3)
    ex = sup.GetOutputPort("exclusions").Eval(ctx)
    assert ex.grasps == [] and ex.objects == []


def test_unreachable_is_planned_again_at_once_without_counting_an_action():
    sup, ctx, sim = make()
    sim.AdvanceTo(0.4)
    _finish(sup, ctx, "unreachable")
    sim.AdvanceTo(0.51)  # one update books it, the next plans again: no settling
    s = state(sup, ctx)
    assert s.n_actions == 0 and len(s.decisions) == 2 and s.mode == EpisodeMode.PICK
    ex = sup.GetOutputPort("exclusions").Eval(ctx)
    assert [g.reason for g in ex.grasps] == ["unreachable"]
    # Nothing the planner proposes can be reached: after max_unreachable tries, FAILED.
    for _ in range(SupervisorParams().max_unreachable):
        if state(sup, ctx).finished:
            break
        _finish(sup, ctx, "unreachable")
        sim.AdvanceTo(ctx.get_time() + 0.1)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.FAILED and "unreachable" in s.reason and s.n_actions == 0


def test_the_target_seen_in_the_drop_bin_ends_the_episode():
    d = decision("blue", is_target=False)
    d.target_W = np.array([DROP[0] + 0.05, DROP[1] - 0.03, 0.02])
    sup, ctx, sim = make(d=d)
    sim.AdvanceTo(0.3)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.FAILED and s.target_carried_off and "drop bin" in s.reason


def test_no_grasp_ends_the_episode_with_the_planners_reason():
    sup, ctx, sim = make(d=decision(ok=False))
    sim.AdvanceTo(0.5)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.FAILED and s.reason == "planner: test"


def test_action_budget():
    sup, ctx, sim = make(max_actions=1)
    sim.AdvanceTo(0.4)
    sup.GetInputPort("status").FixValue(
        ctx, AbstractValue.Make(PickStatus(request_id=1, outcome="done"))
    )
    sim.AdvanceTo(1.0)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.FAILED and "max_actions" in s.reason and s.n_actions == 1


def test_a_success_lifts_the_failures_but_keeps_the_unreachable_grasps():
    sup, ctx, sim = make()
    sim.AdvanceTo(0.4)
    _finish(sup, ctx, "unreachable")  # the grasp at (0.6, 0)
    d = decision()
    d.grasp = grasp_at(0.55, 0.05)  # the next ones, on the same object (p_WO)
    sup.GetInputPort("decision").FixValue(ctx, AbstractValue.Make(d))
    sim.AdvanceTo(0.51)
    for _ in range(SupervisorParams().object_failures):
        assert state(sup, ctx).mode == EpisodeMode.PICK
        _finish(sup, ctx, "slipped")
        sim.AdvanceTo(ctx.get_time() + 0.3)
    ex = sup.GetOutputPort("exclusions").Eval(ctx)
    assert [g.reason for g in ex.grasps] == ["unreachable"] + ["slipped"] * 2
    assert ex.objects == [pytest.approx([0.6, 0.0])]
    assert state(sup, ctx).mode == EpisodeMode.PICK
    _finish(sup, ctx, "done")
    sim.AdvanceTo(ctx.get_time() + 0.06)  # books the success, nothing after it yet
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.SETTLE and s.failed_at == [] and s.unreachable_in_a_row == 0
    ex = sup.GetOutputPort("exclusions").Eval(ctx)
    assert ex.objects == []
    assert [(g.x, g.y, g.reason) for g in ex.grasps] == [
        (pytest.approx(0.6), pytest.approx(0.0), "unreachable")
    ]
    # The next decision still sees it (the planner reads the same output).
    sim.AdvanceTo(ctx.get_time() + 0.3)
    assert state(sup, ctx).mode == EpisodeMode.PICK
    assert [g.reason for g in sup.GetOutputPort("exclusions").Eval(ctx).grasps] == ["unreachable"]


def _finish_push(sup, ctx, outcome):
    """Reports the current push request as finished with `outcome`."""
    req = sup.GetOutputPort("push_request").Eval(ctx)
    sup.GetInputPort("push_status").FixValue(
        ctx, AbstractValue.Make(PushStatus(request_id=req.id, outcome=outcome, detail="test"))
    )


def test_a_push_decision_becomes_a_push_request_and_counts_as_an_action():
    sup, ctx, sim = make(d=push_decision())
    sim.AdvanceTo(0.3)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.PUSH
    req = sup.GetOutputPort("push_request").Eval(ctx)
    assert req.id == 1 and sup.GetOutputPort("request").Eval(ctx).id < 0  # no pick asked
    assert req.p_W_start == pytest.approx([0.6, 0.0, 0.02]) and req.distance == 0.05
    assert req.standoff == 0.01 and req.yaw == pytest.approx(broadside_yaw([0.0, 1.0]))
    _finish_push(sup, ctx, "done")
    sim.AdvanceTo(ctx.get_time() + 0.3)
    s = state(sup, ctx)
    assert s.n_actions == 1 and s.n_pushes == 1 and s.actions[0].is_push
    assert s.mode == EpisodeMode.PUSH and sup.GetOutputPort("push_request").Eval(ctx).id == 2
    assert sup.GetOutputPort("exclusions").Eval(ctx).pushes == []  # done: nothing excluded


def test_a_done_push_is_not_repeated_until_a_pick_succeeds():
    # The push was to take the region's centroid from (0.6, 0.0) to (0.6, 0.05).
    d = push_decision()
    assert d.push is not None
    d.push.centroid_W, d.push.displacement = np.array([0.6, 0.0]), np.array([0.0, 0.05])
    sup, ctx, sim = make(d=d)
    sim.AdvanceTo(0.3)
    _finish_push(sup, ctx, "done")
    sim.AdvanceTo(ctx.get_time() + 0.06)
    ex = sup.GetOutputPort("exclusions").Eval(ctx)
    assert ex.pushed == [pytest.approx([0.6, 0.05, np.pi / 2, 0.05])]
    # The same region, the same way, as far or less: a repeat; farther, or another way: not.
    assert ex.near_pushed(0.605, 0.05, np.pi / 2, 0.05) and ex.near_pushed(0.6, 0.05, 1.6, 0.03)
    assert not ex.near_pushed(0.6, 0.05, np.pi / 2, 0.08)
    assert not ex.near_pushed(0.6, 0.05, -np.pi / 2, 0.05)
    assert not ex.near_pushed(0.7, 0.05, np.pi / 2, 0.05)
    # A successful pick forgets it.
    sup.GetInputPort("decision").FixValue(ctx, AbstractValue.Make(decision()))
    sim.AdvanceTo(ctx.get_time() + 0.3)
    assert state(sup, ctx).mode == EpisodeMode.PICK
    _finish(sup, ctx, "done")
    sim.AdvanceTo(ctx.get_time() + 0.06)
    assert sup.GetOutputPort("exclusions").Eval(ctx).pushed == []


def test_a_blocked_push_is_excluded_and_an_unreachable_one_asked_again_at_once():
    sup, ctx, sim = make(d=push_decision())
    sim.AdvanceTo(0.3)
    _finish_push(sup, ctx, "blocked")
    sim.AdvanceTo(ctx.get_time() + 0.06)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.SETTLE and s.n_actions == 1
    ex = sup.GetOutputPort("exclusions").Eval(ctx)
    assert ex.pushes == [pytest.approx([0.6, 0.0, np.pi / 2])]
    assert ex.near_push(0.61, 0.0, np.pi / 2) and not ex.near_push(0.6, 0.0, -np.pi / 2)
    sim.AdvanceTo(ctx.get_time() + 0.2)
    _finish_push(sup, ctx, "unreachable")
    sim.AdvanceTo(ctx.get_time() + 0.11)  # booked, then asked again without settling
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.PUSH and s.n_actions == 1 and len(s.decisions) == 3
    # Both stay excluded (the blocked and the unreachable one) until an action succeeds.
    assert len(sup.GetOutputPort("exclusions").Eval(ctx).pushes) == 2


def test_without_a_push_action_a_push_decision_ends_the_episode():
    sup = Supervisor(PLACE, DROP, SupervisorParams(settle_s=0.2))
    ctx = sup.CreateDefaultContext()
    sup.GetInputPort("decision").FixValue(ctx, AbstractValue.Make(push_decision()))
    sup.GetInputPort("status").FixValue(ctx, AbstractValue.Make(PickStatus()))
    sup.GetInputPort("target_check").FixValue(ctx, AbstractValue.Make(TargetCheck()))
    sim = Simulator(sup, ctx)
    sim.AdvanceTo(0.3)
    s = state(sup, ctx)
    assert s.mode == EpisodeMode.FAILED and s.reason == "planner: test push"
