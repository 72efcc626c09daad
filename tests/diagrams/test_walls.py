"""Scenario walls (diagrams/scenario.py WallSpec, diagrams/wall_checks.py, models/world.py
add_walls): a wall at the pile area's edge loads and is built into the station as a welded box;
a wall off the table, floating, inside the pile area, far from it, through a bag or of a bag's
color is refused naming the field; the camera sees it and perception takes it for no bag."""

import copy

import numpy as np
import pytest
import yaml

from pile_retrieval.diagrams import scenario_geometry as geom
from pile_retrieval.diagrams.scenario import SCENARIO_DIR, ScenarioError
from pile_retrieval.diagrams.scenario_loader import scenario_from_raw
from pile_retrieval.models.world import BAG_LABEL_BASE, WALL_LABEL

SIDE_WALL = {"size": [0.38, 0.02, 0.08], "xyz": [0.59, 0.261, 0.04]}


def _raw(*walls) -> dict:
    raw = yaml.safe_load((SCENARIO_DIR / "single_visible.yaml").read_text())
    raw["walls"] = [copy.deepcopy(w) for w in walls]
    return raw


def test_box_distance_is_zero_inside_and_the_gap_outside():
    R = np.eye(3)
    p = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.3, 0.4, 0.0]])
    d = geom.box_distance(p, [0.0, 0.0, 0.0], R, [0.1, 0.2, 0.05])
    assert d == pytest.approx([0.0, 0.2, np.hypot(0.2, 0.2)])


def test_a_wall_at_the_pile_area_edge_loads_and_stands_in_the_station():
    from pydrake.geometry import Role

    from pile_retrieval.diagrams.station import MakeStation
    from pile_retrieval.truth.bag_state import layouts_of

    raw = _raw(SIDE_WALL)
    raw["station"] = {"render": False}
    raw["planner"] = {"name": "scripted"}
    s = scenario_from_raw(raw, "wall.yaml")
    assert s.walls[0].size == [0.38, 0.02, 0.08] and s.walls[0].rpy_deg == [0.0, 0.0, 0.0]
    h = MakeStation(s)
    inspector = h.scene_graph.model_inspector()
    world = h.plant.GetBodyFrameIdOrThrow(h.plant.world_body().index())
    names = {
        role: {inspector.GetName(g) for g in inspector.GetGeometries(world, role)}
        for role in (Role.kProximity, Role.kPerception)
    }
    assert all(any(n.endswith("wall_0") for n in got) for got in names.values()), names
    assert [layout.name for layout in layouts_of(h)] == [b.name for b in s.bags]  # no wall


@pytest.mark.parametrize(
    "wall, message",
    [
        ({"xyz": [0.59, 0.261, 0.10]}, "walls\\[0\\].xyz': the wall's lowest corner"),
        ({"xyz": [0.59, 0.761, 0.04]}, "walls\\[0\\].xyz': the wall reaches off the table"),
        ({"xyz": [0.6, 0.1, 0.04]}, "walls\\[0\\].xyz': the wall's centre .* lies in the pile"),
        ({"xyz": [0.59, 0.40, 0.04]}, "walls\\[0\\].xyz': the wall is 0.1[45] m from the pile"),
        ({"size": [0.38, 0.20, 0.08]}, "walls\\[0\\].xyz': the wall stands on 1[0-9]%"),
        ({"color": [0.8, 0.1, 0.1]}, "walls\\[0\\].color': .* the robot would take it for a bag"),
        ({"size": [0.38, 0.0, 0.08]}, "walls\\[0\\].size' must lie in"),
        ({"rpy_deg": [0, 0]}, "walls\\[0\\].rpy_deg' must be 3 finite numbers"),
    ],
)
def test_a_wall_that_cannot_stand_there_is_refused_naming_the_field(wall, message):
    with pytest.raises(ScenarioError, match=message):
        scenario_from_raw(_raw({**SIDE_WALL, **wall}), "wall.yaml")


def test_a_wall_through_a_bag_is_refused():
    raw = _raw(SIDE_WALL)
    raw["bags"][3]["xyz"] = [0.72, 0.21, 0.021]  # green, turned 90 degrees: 1 cm into the wall
    with pytest.raises(ScenarioError, match="fields 'walls\\[0\\].xyz' and 'bags\\[3\\].xyz'"):
        scenario_from_raw(raw, "wall.yaml")


def test_the_camera_sees_the_wall_and_perception_takes_it_for_no_bag():
    """The side wall stands clear of the bags: none of it joins a region. The far wall stands
    beside the green bag: the part of its face below that bag's top joins the bag's region (as
    a bag's own side face would), but no region is mostly wall."""
    from pile_retrieval.evaluation.perception import render_frame

    far_wall = {"size": [0.02, 0.52, 0.08], "xyz": [0.791, 0.0, 0.04]}
    for walls in ([SIDE_WALL], [SIDE_WALL, far_wall]):
        frame = render_frame(scenario_from_raw(_raw(*walls), "wall.yaml"), settle_time=0.0)
        label, regions = frame.label[..., 0], frame.seg.region_image
        wall = label == WALL_LABEL
        assert regions is not None and wall.sum() > 500 * len(walls)  # seen from above
        if len(walls) == 1:
            assert not np.any(regions[wall] >= 0)
        for r in range(regions.max() + 1):
            assert np.mean(wall[regions == r]) < 0.5, r
        assert np.any(regions[label >= BAG_LABEL_BASE] >= 0)  # the bags still are regions
