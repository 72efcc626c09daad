"""The closed perceive -> estimate -> plan -> pick-and-place loop in simulation, the recorder in
isolation, and the step figures."""

import numpy as np
import pytest
from helpers import grasp_over
from pydrake.all import AbstractValue, RigidTransform, RollPitchYaw
from pydrake.systems.sensors import ImageLabel16I, ImageRgba8U

from pile_retrieval.diagrams.episode_run import run_episode
from pile_retrieval.diagrams.recording import EpisodeRecorder, decision_record
from pile_retrieval.diagrams.scenario import SCENARIO_DIR
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.diagrams.step_figures import crop_box
from pile_retrieval.systems.camera import project
from pile_retrieval.systems.plan_types import PlanDecision
from pile_retrieval.systems.segmentation_types import Region, Segmentation
from pile_retrieval.truth.bag_state import BagState


def test_recorder_captures_what_the_decision_saw_only_when_a_decision_is_due():
    rec = EpisodeRecorder(period=0.05)
    ctx = rec.CreateDefaultContext()
    grasp = grasp_over(0.6)
    d = PlanDecision(planner="nbo", region_index=0, bag_name="blue", grasp=grasp, reason="r")
    X = RigidTransform([0.6, 0, 0.02])
    bags = {
        "blue": BagState(
            "blue", np.array([0.14, 0.085, 0.04]), X, [(X.GetAsMatrix4(), (0.14, 0.085, 0.04))]
        )
    }
    mask = np.zeros((6, 8), bool)
    mask[2:4, 2:5] = True
    seg = Segmentation(
        regions=[Region(0, mask, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), "blue")],
        region_image=np.where(mask, 0, -1),
    )
    label = ImageLabel16I(8, 6)
    label.mutable_data[2:4, 2:5, 0] = 101
    for port, value in (
        ("awaiting_decision", False),
        ("decision", d),
        ("bags", bags),
        ("on_top", set()),
        ("X_WC", RigidTransform()),
        ("segmentation", seg),
    ):
        rec.GetInputPort(port).FixValue(ctx, AbstractValue.Make(value))
    rec.GetInputPort("color_image").FixValue(ctx, ImageRgba8U(8, 6))
    rec.GetInputPort("label_image").FixValue(ctx, label)
    rec.ForcedPublish(ctx)
    assert rec.captures == []
    rec.GetInputPort("awaiting_decision").FixValue(ctx, AbstractValue.Make(True))
    rec.ForcedPublish(ctx)
    (cap,) = rec.captures
    assert cap.decision.what == "blue" and cap.rgb.shape == (6, 8, 3)
    assert cap.segmentation.regions[0].color_name == "blue" and cap.target_estimate is None
    r = decision_record(1, 0.0, d, cap, {"red": 100, "blue": 101}, "red")
    assert r["bag_by_label"] == "blue" and r["bag_by_label_fraction"] == 1.0
    assert r["kind"] == "pick" and r["timing_ms"]["decide_ms"] >= 0


@pytest.mark.slow
def test_single_visible_nbo_succeeds_in_one_action(tmp_path):
    s = load_scenario(SCENARIO_DIR / "single_visible.yaml", ["supervisor.max_actions=1"])
    r = run_episode(s, out_dir=tmp_path, record=False, progress=False, verbose=False)
    assert r["success"], r["reason"]
    assert r["actions"] == 1 and r["removed"] == []
    d = r["decisions"][0]
    assert d["kind"] == "pick" and d["is_target"] and d["bag_by_label"] == "red"
    assert d["region"] is not None and d["grasp"] is not None
    assert r["records"][0]["outcome"] == "done"
    assert (tmp_path / "decision_1.png").stat().st_size > 10_000


@pytest.mark.slow
def test_nbo_and_the_baseline_choose_differently_on_a_pile(tmp_path):
    # hierarchical_line: two branches lie on red. NBO uncovers the grasp red needs (branch A,
    # a1 or a2); the baseline takes the largest free top region (branch B's b3).
    first = {}
    for planner in ("nbo", "baseline"):
        s = load_scenario(
            SCENARIO_DIR / "hierarchical_line.yaml",
            [f"planner.name={planner}", "supervisor.max_actions=1"],
        )
        r = run_episode(
            s,
            out_dir=tmp_path / planner,
            record=False,
            figures=False,
            progress=False,
            verbose=False,
        )
        assert r["records"][0]["outcome"] == "done", r["records"]
        first[planner] = r["decisions"][0]["bag_by_label"]
    assert first["nbo"] in ("a1", "a2") and first["baseline"] == "b3", first


def test_project_centre_and_offset():
    # Camera 1 m above the origin looking down (+z_C = -z_W).
    X_WC = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 1]).GetAsMatrix4()
    uv = project(np.array([[0, 0, 0], [0.1, 0, 0]]), X_WC, 500, 500, 320, 240)
    assert np.allclose(uv[0], [320, 240])
    assert np.allclose(uv[1], [370, 240])  # x_C = x_W for this camera


def test_crop_to_table_area():
    from types import SimpleNamespace

    X_WC = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 1]).GetAsMatrix4()
    snap = SimpleNamespace(
        rgb=np.zeros((480, 640, 3), np.uint8),
        X_WC=X_WC,
        intrinsics=(500, 500, 320, 240),
        region_image=None,
        selected_mask=None,
    )
    # x in [-0.1, 0.1] -> u in [270, 370]; y_C = -y_W: y in [-0.2, 0.2] -> v in [140, 340].
    assert crop_box(snap, area_W=((-0.1, 0.1), (-0.2, 0.2))) == (140, 340, 270, 370)


# Six bags of one size laid flush, three by two, the target in the middle of one row: no
# region has a valid grasp, nor a yielding one (the tips would stop above the bags'
# mid-height).
FLUSH_BLOCK = "name: flush_block\ntarget: T\nplanner: {name: nbo}\nbags:\n" + "".join(
    f"  - {{name: {n}, color: {c}, size: [0.08, 0.14, 0.035], mass: 0.12,"
    f" xyz: [{0.54 + 0.08 * i:.2f}, {-0.07 + 0.14 * j:.2f}, 0.018], rpy_deg: [0, 0, 0]}}\n"
    for n, c, i, j in [
        ("b00", [0.1, 0.2, 0.85], 0, 0),
        ("b01", [0.1, 0.7, 0.2], 0, 1),
        ("T", [0.85, 0.1, 0.1], 1, 0),
        ("b11", [0.1, 0.75, 0.8], 1, 1),
        ("b20", [0.9, 0.8, 0.1], 2, 0),
        ("b21", [0.6, 0.2, 0.7], 2, 1),
    ]
)


@pytest.mark.slow
def test_nbo_opens_a_flush_block_with_a_push_and_retrieves_the_target(tmp_path):
    from pile_retrieval.diagrams.scenario_loader import load_scenario_text

    s = load_scenario_text(FLUSH_BLOCK, "flush_block.yaml")
    r = run_episode(s, out_dir=tmp_path, record=False, figures=False, progress=False, verbose=False)
    assert r["success"], r["reason"]
    assert r["decisions"][0]["kind"] == "push" and r["pushes"] >= 1
    push = next(rec for rec in r["records"] if rec["kind"] == "push")
    assert push["outcome"] == "done", push["detail"]
    p = push["push"]
    # The pushed bag moved by the planned distance, within 2 cm, and the next image saw it.
    assert abs(np.hypot(*p["true_displacement"]) - p["distance"]) < 0.02, p
    assert p["measured_displacement"] is not None
    assert np.hypot(*np.subtract(p["measured_displacement"], p["predicted_displacement"])) < 0.02
