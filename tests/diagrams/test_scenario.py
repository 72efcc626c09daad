"""The scenario loader: shipped files load, and each kind of bad input is rejected with one line
that names the file and the field."""

import pytest

from diagrams.scenario import (SCENARIO_DIR, ScenarioError, load_scenario, load_scenario_text,
                               perturbed)

GOOD = """
name: t
target: red
bags:
  - {name: red, color: [0.8, 0.1, 0.1], size: [0.14, 0.085, 0.04], mass: 0.15, xyz: [0.6, 0.0, 0.025], rpy_deg: [0, 0, 0]}
  - {name: blue, color: [0.1, 0.1, 0.8], size: [0.14, 0.085, 0.04], mass: 0.15, xyz: [0.6, 0.1, 0.025], rpy_deg: [0, 0, 90]}
"""


def test_every_shipped_scenario_loads():
    files = sorted(SCENARIO_DIR.glob("*.yaml"))
    assert files, "no scenarios shipped"
    for f in files:
        s = load_scenario(f)
        assert s.name == f.stem
        assert s.target in [b.name for b in s.bags]


def test_issue_example_loads_unchanged():
    text = """
name: hierarchical_line
bag_model: lumped            # lumped | fem
seed: 0
camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, height: 480, fov_y_deg: 45}
target: red                  # name of the bag (later: object) to retrieve
task: null                   # optional task name, used by the grasp metric later
place: [0.30, -0.45, 0.05]   # pre-specified location for the retrieved target
drop: [0.30, 0.45, 0.05]     # where removed bags go
perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}   # per-trial deviation of the start (trial seeds)
bags:
  - {name: red, color: [0.8, 0.1, 0.1], size: [0.16, 0.11, 0.04], mass: 0.15, xyz: [0.60, 0.0, 0.025], rpy_deg: [0, 0, 0]}
"""
    s = load_scenario_text(text, "example.yaml")
    assert s.camera.fov_y_deg == 45.0 and isinstance(s.camera.fov_y_deg, float)
    assert s.bags[0].size == [0.16, 0.11, 0.04]
    assert s.task is None
    assert s.perturbation.yaw_std_deg == 2.0


@pytest.mark.parametrize("edit, field", [
    (lambda t: t.replace("name: t", "name: t\nbagz: 1"), "bagz"),
    (lambda t: t.replace("mass: 0.15, xyz: [0.6, 0.0", "mas: 0.15, xyz: [0.6, 0.0"), "bags[0].mas"),
    (lambda t: t.replace("mass: 0.15, xyz: [0.6, 0.0", "mass: heavy, xyz: [0.6, 0.0"), "bags[0].mass"),
    (lambda t: t.replace("name: t", "name: t\nseed: 1.5"), "seed"),
    (lambda t: t.replace("target: red", "target: green"), "target"),
    (lambda t: t.replace("name: blue", "name: red"), "bags[1].name"),
    (lambda t: t.replace("size: [0.14, 0.085, 0.04], mass: 0.15, xyz: [0.6, 0.1",
                         "size: [0.14, 0.0, 0.04], mass: 0.15, xyz: [0.6, 0.1"), "bags[1].size"),
    (lambda t: t.replace("mass: 0.15, xyz: [0.6, 0.1", "mass: -1, xyz: [0.6, 0.1"), "bags[1].mass"),
    (lambda t: t.replace("xyz: [0.6, 0.1, 0.025]", "xyz: [1.2, 0.1, 0.025]"), "bags[1].xyz"),
    (lambda t: t.replace("name: t", "name: t\nplace: [1.5, 0.0, 0.05]"), "place"),
    (lambda t: t.replace("name: t", "name: t\ndrop: [0.05, 0.0, 0.05]"), "drop"),
    (lambda t: t.replace("name: t", "name: t\nbag_model: jelly"), "bag_model"),
    (lambda t: t.replace("name: t", "name: t\ncamera: {fov_y_deg: 45, widht: 640}"), "camera.widht"),
    (lambda t: t.replace("xyz: [0.6, 0.1, 0.025]", "xyz: [0.6, 0.1, 0.025], bend_deg: 55"),
     "bags[1].bend_deg"),
    (lambda t: t.replace("xyz: [0.6, 0.1, 0.025]", "xyz: [0.6, 0.1, 0.025], bend_deg: 20")
     .replace("name: t", "name: t\nbag_model: fem"), "bags[1].bend_deg"),
])
def test_bad_input_names_file_and_field(edit, field):
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(edit(GOOD), "bad.yaml")
    message = str(err.value)
    assert message.startswith("bad.yaml: ")
    assert f"'{field}'" in message
    assert "\n" not in message


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.yaml")


def test_invalid_yaml_is_a_clear_error():
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario_text("bags: [", "broken.yaml")


def test_perturbation_is_seeded_and_small():
    s = load_scenario_text(GOOD, "good.yaml")
    s.perturbation.xy_std = 0.004
    a, b, c = perturbed(s, 1), perturbed(s, 1), perturbed(s, 2)
    assert [x.xyz for x in a.bags] == [x.xyz for x in b.bags]
    assert [x.xyz for x in a.bags] != [x.xyz for x in c.bags]
    assert a.seed == s.seed + 1
    for p, q in zip(s.bags, a.bags):
        assert abs(p.xyz[0] - q.xyz[0]) < 0.03 and p.xyz[2] == q.xyz[2]
    assert s.bags[0].xyz == [0.6, 0.0, 0.025]  # the original is untouched
