"""The segmenter of a Scenario (diagrams/perception_config.py): its config, camera and target
color; the palette rule the scenario load check shares with it
(systems.color_matching.target_palette_index); and the perception fields a scenario sets
elsewhere, refused where a file sets them."""

import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed

from pile_retrieval.diagrams.perception_config import config_from_scenario, segmenter_setup
from pile_retrieval.diagrams.scenario import ScenarioError
from pile_retrieval.diagrams.scenario_loader import load_scenario_text
from pile_retrieval.systems.color_matching import color_distance, target_palette_index
from pile_retrieval.systems.segmenter_config import SegmenterConfig

RED = [0.8, 0.1, 0.1]


def with_palette(entries: str) -> str:
    return f"""
name: t
target: red
perception: {{colors: [{entries}]}}
bags:
  - {{name: red, color: {RED}, xyz: [0.6, 0.0, 0.025]}}
  - {{name: blue, color: [0.1, 0.1, 0.8], xyz: [0.6, 0.15, 0.025]}}
"""


def test_config_loads_from_yaml_and_from_a_scenario():
    cfg = yaml_load_typed(
        schema=SegmenterConfig,
        data=("colors: [{name: red, rgb: [0.8, 0.1, 0.1]}]\non_top_min_dz: 0.02\n"),
    )
    assert cfg.colors[0].name == "red" and cfg.on_top_min_dz == 0.02
    assert cfg.adj_region_dist_th == 0.015 and cfg.region_inside_dist_th == 0.02  # Table I
    s = load_scenario_text("""
name: t
target: red
bags:
  - {name: red, color: [0.8, 0.1, 0.1], xyz: [0.6, 0.0, 0.025]}
  - {name: blue_a, color: [0.1, 0.2, 0.8], xyz: [0.6, 0.15, 0.025]}
  - {name: blue_b, color: [0.1, 0.2, 0.8], xyz: [0.6, -0.15, 0.025]}
""")
    cfg = config_from_scenario(s, on_top_min_dz=0.02)
    # The palette only: no count of the bags of each color.
    assert [c.name for c in cfg.colors] == ["red", "blue_a"]
    assert not hasattr(cfg.colors[0], "count")
    assert cfg.on_top_min_dz == 0.02
    assert segmenter_setup(s).target_color == "red"
    with pytest.raises(ValueError, match="no field 'bogus'"):
        config_from_scenario(s, bogus=1)
    # Bags no larger than the defaults leave bag_max_size and bag_max_thickness alone; a
    # larger one raises them to fit it (its longer side in the table plane is its length).
    assert cfg.bag_max_size == [0.20, 0.11] and cfg.bag_max_thickness == 0.05
    s.bags[1].size = [0.085, 0.26, 0.06]
    cfg = config_from_scenario(s)
    assert cfg.bag_max_size == [0.26, 0.11] and cfg.bag_max_thickness == 0.06
    s.bags[2].size = [0.30, 0.13, 0.03]
    s.perception.bag_max_thickness = 0.0  # the size test off stays off
    cfg = config_from_scenario(s)
    assert cfg.bag_max_size == [0.30, 0.13] and cfg.bag_max_thickness == 0.0
    # The on-top shape prior's bag: the pile's largest (length, width), unless given.
    assert cfg.footprint_bag_size == [0.30, 0.13] and SegmenterConfig().footprint_bag_size == []
    s.perception.footprint_bag_size = [0.18, 0.1]
    assert config_from_scenario(s).footprint_bag_size == [0.18, 0.1]


def test_the_target_entry_is_the_nearest_in_rgb_where_color_distance_would_pick_another():
    # A darker shade of the target's red is nearest in color_distance (shading-tolerant), a
    # warmer red nearest in plain RGB: the segmenter takes the RGB one for the target.
    palette = [[0.5, 0.0625, 0.0625], [0.8, 0.3, 0.1]]
    assert int(np.argmin(color_distance(RED, palette, 0.25))) == 0
    assert target_palette_index(palette, RED) == 1
    assert target_palette_index([[0.1, 0.1, 0.8], RED, RED], RED) == 1  # the first of equals
    # Both are within color_max_dist of the target: the scenario loads, and its config takes the
    # warm entry as the target's color.
    s = load_scenario_text(
        with_palette("{name: dark, rgb: [0.5, 0.0625, 0.0625]}, {name: warm, rgb: [0.8, 0.3, 0.1]}")
    )
    assert segmenter_setup(s).target_color == "warm"


def test_the_load_check_judges_the_entry_the_segmenter_takes():
    # The RGB-nearest entry (orange) is farther than color_max_dist in color_distance, though
    # the dark shade is within it: the segmenter would label the target's pixels "dark" and
    # look for "orange", so the load check refuses the palette, naming orange.
    palette = [[0.4, 0.05, 0.05], [0.8, 0.4, 0.1]]
    d = color_distance(RED, palette, 0.25)[0]
    assert d[0] < 0.30 < d[1] and target_palette_index(palette, RED) == 1
    with pytest.raises(ScenarioError, match="perception.colors.*'orange'"):
        load_scenario_text(
            with_palette(
                "{name: dark, rgb: [0.4, 0.05, 0.05]}, {name: orange, rgb: [0.8, 0.4, 0.1]}"
            ),
            "bad.yaml",
        )


def test_the_segmenter_reads_the_scenarios_camera():
    s = load_scenario_text(
        with_palette("{name: red, rgb: [0.8, 0.1, 0.1]}")
        + "camera: {width: 320, height: 240, fov_y_deg: 50, depth_range: [0.2, 2.5]}\n"
    )
    setup = segmenter_setup(s)
    info = setup.camera.info
    assert (info.width(), info.height()) == (320, 240) and setup.camera.depth_range == (0.2, 2.5)
    assert info.fov_y() == pytest.approx(math.radians(50.0))
    segmenter = setup.system()
    assert segmenter.camera is setup.camera and segmenter.target_color == "red"
    assert segmenter.GetInputPort("color_image").Allocate().get_value().width() == 320


@pytest.mark.parametrize(
    "edit, field, where",
    [
        ("perception: {width: 320}", "perception.width", "camera.width"),
        ("perception: {height: 240}", "perception.height", "camera.height"),
        ("perception: {fov_y_deg: 50}", "perception.fov_y_deg", "camera.fov_y_deg"),
        ("perception: {depth_range: [0.1, 3.0]}", "perception.depth_range", "camera.depth_range"),
        ("perception: {target_color: red}", "perception.target_color", "target"),
        (
            "registration: {adj_region_dist_th: 0.02}",
            "registration.adj_region_dist_th",
            "perception.adj_region_dist_th",
        ),
    ],
)
def test_a_field_set_elsewhere_is_refused_naming_where_it_is_set(edit, field, where):
    base = (
        "name: t\ntarget: red\nbags: [{name: red, color: [0.8, 0.1, 0.1], xyz: [0.6, 0, 0.025]}]\n"
    )
    section, _, rest = edit.partition(": {")
    key, _, value = rest[:-1].partition(": ")
    expected = f"old.yaml: field '{field}' is set as '{where}'; set it there"
    # In the file, and as a --set override.
    for text, overrides in ((base + edit + "\n", []), (base, [f"{section}.{key}={value}"])):
        with pytest.raises(ScenarioError) as err:
            load_scenario_text(text, "old.yaml", overrides)
        assert str(err.value) == expected


def test_an_object_target_is_found_by_its_meshs_shape_and_a_bag_target_by_color_alone():
    from pile_retrieval.diagrams.scenario import SCENARIO_DIR
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    s = load_scenario(SCENARIO_DIR / "mug_grey_pour.yaml")
    cfg = config_from_scenario(s)
    assert cfg.target_shape.enabled and cfg.target_shape.mesh == s.object_spec("mug").mesh
    # Not looked for in the drop bin (0.28 m inside, 1 cm walls) around the drop point.
    ((x0, y0, x1, y1),) = cfg.target_shape.exclude_xy
    assert (x0 + x1) / 2 == pytest.approx(s.drop[0]) and x1 - x0 == pytest.approx(0.30)
    assert (y0 + y1) / 2 == pytest.approx(s.drop[1]) and y1 - y0 == pytest.approx(0.30)
    assert config_from_scenario(load_scenario_text(with_palette(""))).target_shape.mesh == ""
    with pytest.raises(ScenarioError, match="target_shape.exclude_xy"):
        load_scenario(
            SCENARIO_DIR / "mug_grey_pour.yaml",
            ["perception.target_shape.exclude_xy=[[1, 0, 0, 1]]"],
        )
    with pytest.raises(ScenarioError, match="target_shape.min_fitness"):
        load_scenario(
            SCENARIO_DIR / "mug_grey_pour.yaml", ["perception.target_shape.min_fitness=2"]
        )
