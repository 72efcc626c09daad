"""The world's per-trial randomization (diagrams/randomization.py): the draw is seeded, within its
ranges and independent per field; nothing given draws nothing and builds today's station; the
station carries a drawn friction, mass and hinge damping; brighter lights render a brighter
image; color temperatures turn into the known black-body hues; bad fields are refused in one
line naming them."""

import dataclasses
import json

import numpy as np
import pytest
from pydrake.geometry import RenderEngineVtkParams, Role
from pydrake.multibody.tree import RevoluteJoint

from pile_retrieval.diagrams.randomization import (
    Draw,
    LightRandomization,
    RandomizationConfig,
    blackbody_rgb,
    draw,
    light_direction_W,
    render_engine_params,
)
from pile_retrieval.diagrams.scenario import SCENARIO_DIR, ScenarioError
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.diagrams.station import MakeStation
from pile_retrieval.models import robot
from pile_retrieval.models.bags import LumpedBagParams
from pile_retrieval.models.world import TABLE_FRICTION

FULL = RandomizationConfig(
    bag_friction=[0.4, 0.9],
    table_friction=[0.3, 0.7],
    pad_friction=[0.8, 1.2],
    bag_mass_scale=[0.8, 1.25],
    hinge_stiffness_scale=[0.5, 2.0],
    hinge_damping_scale=[0.5, 2.0],
    light=LightRandomization(
        count=3,
        azimuth_deg=[0.0, 360.0],
        elevation_deg=[30.0, 90.0],
        intensity=[0.5, 1.5],
        color_temperature_k=[2700.0, 6500.0],
    ),
)
PHYSICS = (
    "bag_friction",
    "table_friction",
    "pad_friction",
    "bag_mass_scale",
    "hinge_stiffness_scale",
    "hinge_damping_scale",
)


def test_same_seed_same_draw_other_seed_other_draw():
    assert draw(FULL, 7) == draw(FULL, 7)
    a, b = draw(FULL, 7), draw(FULL, 8)
    for name in PHYSICS:
        assert getattr(a, name) != getattr(b, name)
    assert a.lights[0].intensity != b.lights[0].intensity


def test_every_draw_lies_in_its_range():
    for seed in range(50):
        d = draw(FULL, seed)
        for name in PHYSICS:
            lo, hi = getattr(FULL, name)
            assert lo <= getattr(d, name) <= hi
        assert len(d.lights) == 3
        for light in d.lights:
            assert 0.0 <= light.azimuth_deg <= 360.0
            assert 30.0 <= light.elevation_deg <= 90.0
            assert 0.5 <= light.intensity <= 1.5
            assert 2700.0 <= light.color_temperature_k <= 6500.0
            assert max(light.rgb) == 1.0 and min(light.rgb) > 0.0


def test_a_field_s_draw_does_not_depend_on_the_others():
    alone = draw(RandomizationConfig(bag_friction=[0.4, 0.9]), 3)
    assert alone.bag_friction == draw(FULL, 3).bag_friction
    assert alone.table_friction is None and alone.lights is None
    one_light = draw(dataclasses.replace(FULL, light=dataclasses.replace(FULL.light, count=1)), 3)
    assert one_light.lights[0] == draw(FULL, 3).lights[0]


def test_nothing_given_draws_nothing():
    for config in (None, RandomizationConfig()):
        d = draw(config, 5)
        assert d.is_empty and d == Draw()
    assert repr(render_engine_params(Draw())) == repr(RenderEngineVtkParams())
    # A light block with no ranges is the renderer's own headlight.
    d = draw(RandomizationConfig(light=LightRandomization()), 5)
    (light,) = render_engine_params(d).lights
    assert (light.frame, light.type, light.intensity) == ("camera", "directional", 1.0)
    np.testing.assert_array_equal(light.direction, [0.0, 0.0, 1.0])
    assert json.loads(json.dumps(draw(FULL, 1).to_dict()))["lights"][2]["rgb"]


def test_blackbody_colors_are_the_known_hues():
    # Linear sRGB, largest component 1: ~2700 K warm white, ~6500 K white (D65 is close to
    # the black body there), 10000 K blue.
    warm, white, blue = blackbody_rgb(2700), blackbody_rgb(6500), blackbody_rgb(10000)
    np.testing.assert_allclose(warm, [1.0, 0.42, 0.10], atol=0.03)
    np.testing.assert_allclose(white, [1.0, 1.0, 1.0], atol=0.07)
    np.testing.assert_allclose(blue, [0.61, 0.70, 1.0], atol=0.03)
    blues = [blackbody_rgb(t)[2] / blackbody_rgb(t)[0] for t in (1500, 3000, 6000, 15000)]
    assert blues == sorted(blues) and blues[0] < 0.01


def test_light_direction_points_from_where_it_comes():
    np.testing.assert_allclose(light_direction_W(0.0, 90.0), [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(light_direction_W(90.0, 0.0 + 1e-9), [0, -1, 0], atol=1e-8)


# ---------------------------------------------------------------------------------------------
# Loading.


@pytest.mark.parametrize(
    "override, field",
    [
        ("randomization.bag_friction=[0.9, 0.4]", "randomization.bag_friction"),
        ("randomization.table_friction=[-0.1, 0.4]", "randomization.table_friction"),
        ("randomization.pad_friction=[0.5]", "randomization.pad_friction"),
        ("randomization.bag_mass_scale=[0.0, 1.0]", "randomization.bag_mass_scale"),
        ("randomization.hinge_damping_scale=[-1, 2]", "randomization.hinge_damping_scale"),
        (
            "randomization.light={color_temperature_k: [1000, 3000]}",
            "randomization.light.color_temperature_k",
        ),
        (
            "randomization.light={azimuth_deg: [0, 90], elevation_deg: [0, 45]}",
            "randomization.light.elevation_deg",
        ),
        ("randomization.light={azimuth_deg: [0, 90]}", "randomization.light.azimuth_deg"),
        ("randomization.light={count: 0}", "randomization.light.count"),
        ("randomization.light={intensity: [2, 1]}", "randomization.light.intensity"),
        ("randomization.friction=[0.5, 1]", "randomization.friction"),
    ],
)
def test_bad_fields_are_one_line_naming_them(override, field):
    with pytest.raises(ScenarioError) as e:
        load_scenario(SCENARIO_DIR / "single_visible.yaml", [override])
    message = str(e.value)
    assert f"'{field}'" in message and "\n" not in message
    assert "allowed" in message


def test_the_resolved_scenario_reads_back_the_same_config():
    from pile_retrieval.diagrams.scenario import scenario_yaml
    from pile_retrieval.diagrams.scenario_loader import load_scenario_text

    s = load_scenario(
        SCENARIO_DIR / "single_visible.yaml",
        ["randomization.bag_friction=[0.4, 0.9]", "randomization.light={intensity: [1, 2]}"],
    )
    again = load_scenario_text(scenario_yaml(s))
    assert again.randomization == s.randomization
    assert draw(again.randomization, again.seed) == draw(s.randomization, s.seed)


# ---------------------------------------------------------------------------------------------
# In the station.


def _station(*overrides, render=False, size=("camera.width=80", "camera.height=60")):
    s = load_scenario(
        SCENARIO_DIR / "single_visible.yaml",
        [
            *([] if render else ["station.render=false", "planner.name=scripted"]),
            *size,
            *overrides,
        ],
    )
    return MakeStation(s)


def _frictions(h) -> dict:
    """Geometry name -> dynamic Coulomb friction of every collision geometry of the plant."""
    inspector = h.scene_graph.model_inspector()
    out = {}
    for gid in inspector.GetAllGeometryIds(Role.kProximity):
        props = inspector.GetProximityProperties(gid)
        if props.HasProperty("material", "coulomb_friction"):
            f = props.GetProperty("material", "coulomb_friction")
            assert f.static_friction() == f.dynamic_friction()
            out[inspector.GetName(gid)] = f.dynamic_friction()
    return out


def _bag_mass(h, name) -> float:
    return sum(b.default_mass() for b in h.bag_cells[name])


def _hinge_dampings(h) -> list:
    plant = h.plant
    return [
        plant.get_joint(j).default_damping()
        for mi in h.bag_instances.values()
        for j in plant.GetJointIndices(mi)
        if isinstance(plant.get_joint(j), RevoluteJoint)
    ]


def _is(name: str, part: str) -> bool:
    return part in name.split("::")[-1]


def test_without_randomization_the_station_has_today_s_values():
    h = _station()
    assert h.draw.is_empty
    f = _frictions(h)
    assert {v for k, v in f.items() if _is(k, "table")} == {TABLE_FRICTION}
    assert {v for k, v in f.items() if _is(k, "sphere")} == {LumpedBagParams().friction}
    assert {v for k, v in f.items() if _is(k, "pad")} == {robot.GripperGeometry().friction}
    for b in h.scenario.bags:
        assert _bag_mass(h, b.name) == pytest.approx(b.mass, rel=1e-12)
    assert set(_hinge_dampings(h)) == {LumpedBagParams().hinge_damping}


def test_the_station_carries_the_drawn_friction_mass_and_damping():
    h = _station(
        "randomization.bag_friction=[0.4, 0.9]",
        "randomization.table_friction=[0.3, 0.5]",
        "randomization.pad_friction=[1.1, 1.3]",
        "randomization.bag_mass_scale=[1.5, 2.0]",
        "randomization.hinge_damping_scale=[2.0, 3.0]",
    )
    d = h.draw
    f = _frictions(h)
    assert {v for k, v in f.items() if _is(k, "table")} == {d.table_friction}
    assert {v for k, v in f.items() if _is(k, "sphere")} == {d.bag_friction}
    assert {v for k, v in f.items() if _is(k, "pad")} == {d.pad_friction}
    assert 0.4 <= d.bag_friction <= 0.9 and 1.5 <= d.bag_mass_scale <= 2.0
    for b in h.scenario.bags:  # the robot's scenario keeps the masses it was given
        assert _bag_mass(h, b.name) == pytest.approx(b.mass * d.bag_mass_scale, rel=1e-12)
    assert set(_hinge_dampings(h)) == {h.scenario.station.bag.hinge_damping * d.hinge_damping_scale}
    assert h.scenario.station.bag.hinge_damping == LumpedBagParams().hinge_damping


def _mean_color(h) -> float:
    d = h.diagram
    ctx = d.CreateDefaultContext()
    d.GetInputPort("iiwa.position").FixValue(ctx, robot.IIWA_HOME_Q)
    d.GetInputPort("gripper.position").FixValue(ctx, [0.11])
    return np.asarray(d.GetOutputPort("camera.color_image").Eval(ctx).data)[..., :3]


def test_a_brighter_light_renders_a_brighter_image_and_the_default_is_today_s():
    today = _mean_color(_station(render=True))
    unit = _mean_color(_station("randomization.light={intensity: [1, 1]}", render=True))
    dim = _mean_color(_station("randomization.light={intensity: [0.4, 0.4]}", render=True))
    assert np.array_equal(unit, today)
    assert dim.astype(float).mean() < today.astype(float).mean() - 10
