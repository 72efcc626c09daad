"""The camera's own SceneGraph (diagrams/render_scene.py): the station renders from a copy of its
perception geometry, posed from the plant's bodies, and the images are those a renderer in the
plant's SceneGraph gives; FEM bags keep the renderer in the plant's SceneGraph."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from pile_retrieval.diagrams import render_scene
from pile_retrieval.diagrams.scenario import SCENARIO_DIR
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.diagrams.station import MakeStation

IMAGES = ("color_image", "depth_image", "label_image")


def _scenario(name: str, **changes):
    s = dataclasses.replace(load_scenario(SCENARIO_DIR / f"{name}.yaml"), **changes)
    s.station = dataclasses.replace(s.station, render=True)
    return s


def _images_after(h, t: float) -> dict:
    """The camera's images after t s of the pile settling with the arm at its start pose."""
    sim = Simulator(h.diagram)
    ctx = sim.get_mutable_context()
    c = h.scenario.station
    h.diagram.GetInputPort("iiwa.position").FixValue(ctx, np.asarray(c.initial_iiwa_q))
    h.diagram.GetInputPort("gripper.position").FixValue(ctx, [c.initial_opening])
    sim.Initialize()
    sim.AdvanceTo(t)
    return {
        n: np.array(h.diagram.GetOutputPort(f"camera.{n}").Eval(ctx).data, copy=True)
        for n in IMAGES
    }


@pytest.mark.slow
@pytest.mark.parametrize("name", ["four_square", "mug_pour"])  # bags; bags and a mesh object
def test_the_camera_renders_what_a_renderer_in_the_plants_scene_graph_renders(name, monkeypatch):
    s = _scenario(name)
    h = MakeStation(s)
    systems = {x.get_name(): x for x in h.diagram.GetSystems()}
    assert "render_scene_graph" in systems and "render_frame_poses" in systems
    assert not h.scene_graph.HasRenderer("renderer")  # the plant's steps move no actor
    assert systems["render_scene_graph"].HasRenderer("renderer")
    ours = _images_after(h, 0.3)  # the bags have moved from their spawn poses
    monkeypatch.setattr(render_scene, "copyable", lambda scene_graph: False)
    plain = MakeStation(s)
    assert plain.scene_graph.HasRenderer("renderer")
    theirs = _images_after(plain, 0.3)
    np.testing.assert_array_equal(ours["label_image"], theirs["label_image"])
    # Rounding in the poses' products may move an edge pixel's shade or depth a hair.
    color = np.abs(ours["color_image"].astype(int) - theirs["color_image"].astype(int))
    assert (color.max(axis=2) > 0).mean() < 1e-3 and color.max() <= 8
    both = np.isfinite(ours["depth_image"]) & np.isfinite(theirs["depth_image"])
    assert (np.isfinite(ours["depth_image"]) == both).all()
    np.testing.assert_allclose(ours["depth_image"][both], theirs["depth_image"][both], atol=1e-5)
    assert set(h.bag_labels.values()) & set(np.unique(ours["label_image"]))  # not blank


def test_fem_bags_render_from_the_plants_scene_graph():
    s = _scenario("single_visible", bag_model="fem")
    s = dataclasses.replace(s, bags=s.bags[:1])
    h = MakeStation(s)
    assert not render_scene.copyable(h.scene_graph)  # deformable perception geometry
    assert "render_scene_graph" not in {x.get_name() for x in h.diagram.GetSystems()}
    assert h.scene_graph.HasRenderer("renderer")
    ctx = h.diagram.CreateDefaultContext()
    h.diagram.GetInputPort("iiwa.position").FixValue(ctx, np.asarray(s.station.initial_iiwa_q))
    h.diagram.GetInputPort("gripper.position").FixValue(ctx, [s.station.initial_opening])
    label = np.asarray(h.diagram.GetOutputPort("camera.label_image").Eval(ctx).data)
    assert h.bag_labels[s.bags[0].name] in set(np.unique(label))
