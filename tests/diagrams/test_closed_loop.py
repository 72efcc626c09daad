"""The closed perceive -> estimate -> plan -> pick-and-place loop (diagrams/episode.py) and its
step figures (systems/step_figures.py)."""

import numpy as np
import pytest
from pydrake.all import AbstractValue, RigidTransform, RollPitchYaw
from pydrake.systems.sensors import ImageLabel16I, ImageRgba8U

from diagrams.episode import PLANNERS, DecisionReporter, bags_of_regions
from systems.pick_and_place import Decision, PickRequest
from systems.step_figures import project


def test_bags_of_regions_majority_label():
    region = np.full((4, 6), -1, np.int32)
    region[:, :3] = 0          # region 0: 9 px of bag 101, 3 px of bag 100
    region[:, 3:5] = 1         # region 1: table only (label 0)
    label = np.zeros((4, 6, 1), np.int16)
    label[:, :3] = 101
    label[0, :3] = 100
    out = bags_of_regions(region, 2, label, {"red": 100, "blue": 101})
    assert out[0] == ("blue", 0.75)
    assert out[1] == (None, 0.0)


def test_project_centre_and_offset():
    # Camera 1 m above the origin looking down (+z_C = -z_W).
    X_WC = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 1]).GetAsMatrix4()
    uv = project(np.array([[0, 0, 0], [0.1, 0, 0]]), X_WC, (500, 500, 320, 240))
    assert np.allclose(uv[0], [320, 240])
    assert np.allclose(uv[1], [370, 240])  # x_C = x_W for this camera


def test_reporter_names_the_scripted_bag_from_the_label_image():
    rep = DecisionReporter({"red": 100, "blue": 101}, (100.0, 100.0, 3.5, 2.5),
                           perception=False)
    ctx = rep.CreateDefaultContext()
    d = Decision(kind="pick", what="blue", request=PickRequest(), reason="test")
    rep.GetInputPort("planner_decision").FixValue(ctx, AbstractValue.Make(d))
    rep.GetInputPort("color_image").FixValue(ctx, ImageRgba8U(8, 6))
    label = ImageLabel16I(8, 6)
    label.mutable_data[2:4, 2:5, 0] = 101
    rep.GetInputPort("label_image").FixValue(ctx, label)
    rep.GetInputPort("X_WC").FixValue(ctx, AbstractValue.Make(RigidTransform()))
    out = rep.GetOutputPort("decision").Eval(ctx)
    assert out.kind == "pick" and out.what == "blue" and out.info["bag_by_label"] == "blue"
    assert out.snapshot.selected_mask.sum() == 6 and out.snapshot.rgb.shape == (6, 8, 3)


def test_perception_planners_are_registered():
    assert {"nbo", "baseline", "oracle", "scripted"} <= set(PLANNERS)


@pytest.mark.slow
def test_single_visible_nbo_succeeds_in_one_action(tmp_path):
    from diagrams.episode import run_episode
    from diagrams.scenario import SCENARIO_DIR, load_scenario
    s = load_scenario(SCENARIO_DIR / "single_visible.yaml")
    r = run_episode(s, "nbo", out_dir=tmp_path, record=False, progress=False, verbose=False,
                    max_actions=1)
    assert r["success"], r["reason"]
    assert r["actions"] == 1 and r["removed"] == []
    d = r["decisions"][0]
    assert d["kind"] == "pick" and d["is_target"] and d["bag_by_label"] == "red"
    assert d["region"] is not None and d["grasp"] is not None
    assert r["records"][0]["outcome"] == "done"
    assert (tmp_path / "decision_1.png").stat().st_size > 10_000


def test_crop_to_table_area():
    from types import SimpleNamespace
    from systems.step_figures import crop_box
    X_WC = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 1]).GetAsMatrix4()
    snap = SimpleNamespace(rgb=np.zeros((480, 640, 3), np.uint8), X_WC=X_WC,
                           intrinsics=(500, 500, 320, 240), region_image=None, selected_mask=None)
    # x in [-0.1, 0.1] -> u in [270, 370]; y_C = -y_W: y in [-0.2, 0.2] -> v in [140, 340].
    assert crop_box(snap, area_W=((-0.1, 0.1), (-0.2, 0.2))) == (140, 340, 270, 370)
