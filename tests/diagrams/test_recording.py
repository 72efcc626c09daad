"""diagrams/recording.py without a simulation: episode.json's fields for a hand-built sequence of
decisions and actions (what the supervisor's final state and the recorder's captures hold), and
the step figures written from the captures."""

import dataclasses

import numpy as np
import pytest
from helpers import grasp_over
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from pile_retrieval.diagrams.recording import (
    Capture,
    EpisodeRecorder,
    episode_result,
    pose_record,
    write_figures,
)
from pile_retrieval.diagrams.scenario_loader import load_scenario_text
from pile_retrieval.systems.camera import intrinsics
from pile_retrieval.systems.pick_interface import PickStatus
from pile_retrieval.systems.plan_types import NboDetails, PlanDecision
from pile_retrieval.systems.segmentation_types import Region, Segmentation
from pile_retrieval.systems.supervisor import (
    ActionEntry,
    DecisionEntry,
    EpisodeMode,
    SupervisorParams,
    SupervisorState,
    pick_request,
)
from pile_retrieval.systems.target_estimate import TargetEstimate
from pile_retrieval.truth.bag_state import flat_bag

TWO_BAGS = """
name: two_bags
seed: 3
target: red
planner: {name: nbo}
bags:
  - {name: red, color: [0.8, 0.1, 0.1],
     size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.60, 0.0, 0.021], rpy_deg: [0, 0, 0]}
  - {name: blue, color: [0.1, 0.1, 0.8],
     size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.60, 0.0, 0.061], rpy_deg: [0, 0, 0]}
"""
SIZE = (0.14, 0.085, 0.04)
LABELS = {"red": 100, "blue": 101}
W, H = 64, 48


def decision(bag, is_target, x, region) -> PlanDecision:
    g = dataclasses.replace(
        grasp_over(x),
        z_top=0.06,
        corners_W=np.array(
            [[x - 0.02, -0.06], [x + 0.02, -0.06], [x + 0.02, 0.06], [x - 0.02, 0.06]]
        ),
    )
    return PlanDecision(
        planner="nbo",
        region_index=region,
        bag_name=bag,
        is_target=is_target,
        grasp=g,
        reason=f"take {bag}",
        p_WO=np.array([x, 0.0, 0.04]),
    )


def capture(t, d, bags, region_bag) -> Capture:
    """What the camera (straight down, 64 x 48 px) saw: one region, the label image naming
    region_bag under it."""
    mask = np.zeros((H, W), bool)
    mask[14:34, 20:44] = True
    seg = Segmentation(
        regions=[Region(0, mask, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), region_bag)],
        target_index=None,
        on_top={0: []},
        region_image=np.where(mask, 0, -1).astype(np.int32),
        elapsed_ms=12.34,
    )
    rgb = np.full((H, W, 3), 120, np.uint8)
    rgb[mask] = (25, 25, 204)
    X_WC = RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.6, 0.0, 0.95])
    return Capture(
        t=t,
        decision=d,
        decide_ms=45.678,
        bags=bags,
        on_top={("blue", "red")},
        rgb=rgb,
        X_WC=X_WC.GetAsMatrix4(),
        label=np.where(mask, LABELS[region_bag], 0).astype(np.int16),
        segmentation=seg,
    )


@pytest.fixture
def episode():
    """(scenario, final state, recorder, final bags): blue lies on red; blue's first grasp is
    unreachable, the second takes it to the drop bin (decided without a capture), then red
    goes to its place."""
    s = load_scenario_text(TWO_BAGS)
    p = SupervisorParams()
    start = {
        "red": flat_bag("red", 0.6, 0.0, 0.0, 0.04, SIZE),
        "blue": flat_bag("blue", 0.6, 0.0, 0.0, 0.08, SIZE),
    }
    d1, d2 = decision("blue", False, 0.61, 0), decision("blue", False, 0.59, 0)
    d3 = decision("red", True, 0.60, 0)
    statuses = [
        PickStatus(1, "IDLE", "unreachable", 1.0, 1.0, {}, float("nan"), "pre-grasp"),
        PickStatus(2, "IDLE", "done", 1.1, 9.5, {"APPROACH": 2.25, "CLOSE": 0.5}, 0.08123, ""),
        PickStatus(3, "IDLE", "done", 10.0, 18.25, {}, 0.07, ""),
    ]
    state = SupervisorState(mode=EpisodeMode.DONE, reason="the target rests at its place")
    for k, (t, d, st) in enumerate(zip((1.0, 1.1, 10.0), (d1, d2, d3), statuses), start=1):
        req = pick_request(d, s.place, s.drop, p)
        req.id = k
        state.decisions.append(DecisionEntry(t, d))
        state.actions.append(ActionEntry(k, req, st))
    rec = EpisodeRecorder(0.05)
    rec.captures = [capture(1.0, d1, start, "blue"), capture(10.0, d3, start, "red")]
    final = {
        "red": flat_bag("red", s.place[0], s.place[1], 0.0, 0.04, SIZE),
        "blue": flat_bag("blue", s.drop[0] + 0.02, s.drop[1], 0.0, 0.04, SIZE),
    }
    return s, state, rec, final


def test_episode_json_of_a_hand_built_sequence(episode):
    s, state, rec, final = episode
    r = episode_result(
        s, state, rec, final, LABELS, 19.0004, "the target rests at its place", trial=2
    )
    assert {
        k: r[k]
        for k in (
            "scenario",
            "planner",
            "seed",
            "trial",
            "success",
            "actions",
            "removed",
            "target",
            "sim_time_s",
            "wall_time_s",
            "reason",
            "remove_order",
            "target_carried_off",
            "target_carried_off_seen",
            "removed_in_drop_bin",
            "figures",
        )
    } == {
        "scenario": "two_bags",
        "planner": "nbo",
        "seed": 3,
        "trial": 2,
        "success": True,
        "actions": 2,
        "removed": ["blue"],
        "target": "red",
        "sim_time_s": 19.0,
        "wall_time_s": None,
        "reason": "the target rests at its place",
        "remove_order": None,
        "target_carried_off": False,
        "target_carried_off_seen": False,
        "removed_in_drop_bin": {"blue": True},
        "figures": [],
    }
    assert r["final_positions"] == {
        "red": [round(s.place[0], 4), round(s.place[1], 4), 0.02],
        "blue": [round(s.drop[0] + 0.02, 4), round(s.drop[1], 4), 0.02],
    }
    assert r["config"]["name"] == "two_bags" and r["config"]["target"] == "red"

    d1, d2, d3 = r["decisions"]
    assert [
        (d["decision"], d["t"], d["kind"], d["what"], d["is_target"]) for d in r["decisions"]
    ] == [
        (1, 1.0, "pick", "blue", False),
        (2, 1.1, "pick", "blue", False),
        (3, 10.0, "pick", "red", True),
    ]
    # A captured decision: the label image names the chosen region's bag; the timings, the
    # segmentation and the truth's covering are recorded.
    assert (d1["bag_by_label"], d1["bag_by_label_fraction"]) == ("blue", 1.0)
    assert d1["timing_ms"] == {"decide_ms": 45.7, "segmentation_ms": 12.3}
    assert (d1["info"]["n_regions"], d1["info"]["target_region"], d1["info"]["on_top"]) == (
        1,
        None,
        {"0": []},
    )
    assert d1["info"]["truth_covering"] == ["blue"]
    assert d1["grasp"]["x"] == 0.61 and d1["reason"] == "take blue" and d1["region"] == 0
    # Without a capture: no label, no timing.
    assert (d2["bag_by_label"], d2["bag_by_label_fraction"], d2["timing_ms"]) == (
        None,
        0.0,
        {"decide_ms": None},
    )
    assert (d3["bag_by_label"], d3["is_target"]) == ("red", True)

    a1, a2, a3 = r["records"]
    # The unreachable grasp is no action; the two that moved the arm are actions 1 and 2.
    assert [(a["action"], a["decision"], a["outcome"]) for a in r["records"]] == [
        (None, 1, "unreachable"),
        (1, 2, "done"),
        (2, 3, "done"),
    ]
    assert a1["detail"] == "pre-grasp" and a1["closed_width"] is None
    assert a2 == {
        "kind": "pick",
        "yielding": 0.0,
        "action": 1,
        "decision": 2,
        "what": "blue",
        "bag_by_label": None,
        "is_target": False,
        "reason": "take blue",
        "grasp": pose_record(RigidTransform([0.59, 0.0, 0.05])),
        "width": 0.1,
        "place": [round(float(v), 4) for v in s.drop],
        "outcome": "done",
        "detail": "",
        "closed_width": 0.0812,
        "t_start": 1.1,
        "t_end": 9.5,
        "phases": {"APPROACH": 2.25, "CLOSE": 0.5},
    }
    assert a2["grasp"] == {"xyz": [0.59, 0.0, 0.05], "rpy": [0.0, 0.0, 0.0]}
    assert a3["place"] == [round(float(v), 4) for v in s.place] and a3["is_target"]


def test_a_step_figure_is_written_for_every_captured_decision(episode, tmp_path):
    s, state, rec, final = episode
    r = episode_result(s, state, rec, final, LABELS, 19.0, "done")
    names = write_figures(r, rec, intrinsics(W, H, 45.0), LABELS, tmp_path)
    assert names == ["decision_1.png", "decision_3.png"]  # decision 2 has no capture
    for n in names:
        assert (tmp_path / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == names


def test_a_push_is_recorded_with_its_predicted_seen_and_true_displacement():
    from pile_retrieval.systems.geometry2d import rectangle_points
    from pile_retrieval.systems.push_action import PushStatus
    from pile_retrieval.systems.push_types import PushDecision
    from pile_retrieval.systems.supervisor import push_request

    s = load_scenario_text(TWO_BAGS)
    push = PushDecision(
        policy="target_branch",
        reason="best",
        region_index=0,
        bag_name="blue",
        centroid_W=np.array([0.60, 0.0]),
        p_W_start=np.array([0.60, -0.06, 0.06]),
        direction=np.array([0.0, 1.0]),
        distance=0.05,
        standoff=0.01,
        displacement=np.array([0.0, 0.048]),
        moved=[0],
        graspable=[1],
    )
    d1 = PlanDecision(planner="nbo", region_index=0, bag_name="blue", reason="push", push=push)
    d2 = decision("red", True, 0.60, 0)
    state = SupervisorState(mode=EpisodeMode.DONE, reason="the target rests at its place")
    state.decisions = [DecisionEntry(1.0, d1), DecisionEntry(8.0, d2)]
    st = PushStatus(1, "IDLE", "done", 1.0, 7.5, {"PUSH": 1.2}, 0.0592, 0.004, "")
    state.actions = [ActionEntry(1, push_request(d1, 1), st)]
    start = {
        "red": flat_bag("red", 0.6, 0.0, 0.0, 0.04, SIZE),
        "blue": flat_bag("blue", 0.6, 0.0, 0.0, 0.08, SIZE),
    }
    moved = {**start, "blue": flat_bag("blue", 0.6, 0.045, 0.0, 0.08, SIZE)}
    before, after = capture(1.0, d1, start, "blue"), capture(8.0, d2, moved, "blue")
    pts = rectangle_points(0.60, 0.044, 0.085, 0.14, 0.0, 0.08)  # blue, seen 4.4 cm on
    after.segmentation.regions[0].points = pts
    rec = EpisodeRecorder(0.05)
    rec.captures = [before, after]
    r = episode_result(s, state, rec, moved, LABELS, 12.0, "done")
    assert r["pushes"] == 1 and r["actions"] == 1 and r["yielding_grasps"] == 0
    assert (
        r["decisions"][0]["kind"] == "push" and r["decisions"][0]["info"]["push"]["bag"] == "blue"
    )
    (a,) = r["records"]
    assert (a["kind"], a["action"], a["outcome"], a["is_target"]) == ("push", 1, "done", False)
    p = a["push"]
    assert p["start"] == [0.6, -0.06, 0.06] and p["direction"] == [0.0, 1.0]
    assert p["distance"] == 0.05 and p["travel"] == 0.0592
    assert p["predicted_displacement"] == [0.0, 0.048]
    assert p["measured_displacement"] == pytest.approx([0.0, 0.044], abs=0.004)
    assert p["true_displacement"] == pytest.approx([0.0, 0.045], abs=1e-4)


class _CountingEstimate(LeafSystem):
    """A "target_estimate" source that counts how often it is computed."""

    def __init__(self):
        super().__init__()
        self.calls = 0
        self.DeclareAbstractOutputPort(
            name="target_estimate",
            alloc=lambda: AbstractValue.Make(TargetEstimate()),
            calc=self._calc,
        )

    def _calc(self, context, output):
        self.calls += 1
        output.set_value(TargetEstimate(method="icp"))


@pytest.mark.parametrize(
    "figures, estimate_method, is_target, computed",
    [
        (False, None, False, 0),  # a sweep: the decision did not use T_e, nobody wants it
        (False, "icp", False, 1),  # the planner used it (in an episode, a cache hit)
        (True, None, False, 1),  # the step figure of a non-target pick draws it
        (True, None, True, 0),  # a figure of the target's own pick does not
    ],
)
def test_the_recorder_computes_the_target_estimate_only_when_it_is_wanted(
    figures, estimate_method, is_target, computed
):
    builder = DiagramBuilder()
    rec = builder.AddSystem(EpisodeRecorder(0.05, figures))
    source = builder.AddSystem(_CountingEstimate())
    builder.Connect(source.get_output_port(), rec.GetInputPort("target_estimate"))
    builder.ExportInput(rec.GetInputPort("decision"), "decision")
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    rc = rec.GetMyContextFromRoot(ctx)
    d = decision("blue", is_target, 0.6, 0)
    d.nbo = NboDetails(estimate_method=estimate_method)
    diagram.get_input_port(0).FixValue(ctx, d)
    rec.GetInputPort("awaiting_decision").FixValue(rc, True)
    rec.GetInputPort("bags").FixValue(rc, {})
    rec.GetInputPort("on_top").FixValue(rc, set())
    seg = capture(1.0, d, {}, "red").segmentation
    seg.target_index = 0  # the target is seen
    rec.GetInputPort("segmentation").FixValue(rc, seg)
    diagram.ForcedPublish(ctx)
    assert source.calls == computed
    (cap,) = rec.captures
    assert (cap.target_estimate is not None) == bool(computed)
