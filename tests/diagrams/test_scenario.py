"""The scenario loader: shipped files load, and each kind of bad input is rejected with one line
that names the file and the field."""

import numpy as np
import pytest

from pile_retrieval.diagrams.scenario import SCENARIO_DIR, ScenarioError, perturbed
from pile_retrieval.diagrams.scenario_loader import load_scenario, load_scenario_text

GOOD = """
name: t
target: red
bags:
  - {name: red, color: [0.8, 0.1, 0.1],
     size: [0.14, 0.085, 0.04], mass: 0.15, xyz: [0.6, 0.0, 0.025], rpy_deg: [0, 0, 0]}
  - {name: blue, color: [0.1, 0.1, 0.8],
     size: [0.14, 0.085, 0.04], mass: 0.15, xyz: [0.6, 0.1, 0.025], rpy_deg: [0, 0, 0]}
"""


def test_every_shipped_scenario_loads():
    files = sorted(SCENARIO_DIR.glob("*.yaml"))
    assert files, "no scenarios shipped"
    for f in files:
        s = load_scenario(f)
        assert s.name == f.stem
        assert s.target in s.item_names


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
"""  # noqa: E501 (the issue's example, verbatim)
    # Its 11 cm wide target is wider than the 0.11 m gripper can take with the grasp's 1 cm
    # clearance on both sides: refused, both widths named.
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(text, "example.yaml")
    msg = str(err.value)
    assert "'bags[0].size'" in msg and "0.11 m wide" in msg and "0.090 m" in msg
    # With a gripper that opens wider it loads, unchanged otherwise.
    s = load_scenario_text(text + "station: {gripper: {max_opening: 0.14}}\n", "example.yaml")
    assert s.camera.fov_y_deg == 45.0 and isinstance(s.camera.fov_y_deg, float)
    assert s.bags[0].size == [0.16, 0.11, 0.04]
    assert s.task is None
    assert s.perturbation.yaw_std_deg == 2.0


def test_a_bag_wider_than_the_gripper_takes_is_a_warning(caplog):
    wide = GOOD.replace(
        "size: [0.14, 0.085, 0.04], mass: 0.15, xyz: [0.6, 0.1",
        "size: [0.14, 0.10, 0.04], mass: 0.15, xyz: [0.6, 0.1",
    )
    with caplog.at_level("WARNING"):
        load_scenario_text(wide, "wide.yaml")
    (record,) = caplog.records
    assert "wide.yaml" in record.message and "'bags[1].size'" in record.message


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda t: t.replace("name: t", "name: t\nbagz: 1"), "bagz"),
        (
            lambda t: t.replace("mass: 0.15, xyz: [0.6, 0.0", "mas: 0.15, xyz: [0.6, 0.0"),
            "bags[0].mas",
        ),
        (
            lambda t: t.replace("mass: 0.15, xyz: [0.6, 0.0", "mass: heavy, xyz: [0.6, 0.0"),
            "bags[0].mass",
        ),
        (lambda t: t.replace("name: t", "name: t\nseed: 1.5"), "seed"),
        (lambda t: t.replace("target: red", "target: green"), "target"),
        (lambda t: t.replace("name: blue", "name: red"), "bags[1].name"),
        (
            lambda t: t.replace(
                "size: [0.14, 0.085, 0.04], mass: 0.15, xyz: [0.6, 0.1",
                "size: [0.14, 0.0, 0.04], mass: 0.15, xyz: [0.6, 0.1",
            ),
            "bags[1].size",
        ),
        (
            lambda t: t.replace("mass: 0.15, xyz: [0.6, 0.1", "mass: -1, xyz: [0.6, 0.1"),
            "bags[1].mass",
        ),
        (lambda t: t.replace("xyz: [0.6, 0.1, 0.025]", "xyz: [1.2, 0.1, 0.025]"), "bags[1].xyz"),
        (lambda t: t.replace("name: t", "name: t\nplace: [1.5, 0.0, 0.05]"), "place"),
        (lambda t: t.replace("name: t", "name: t\ndrop: [0.05, 0.0, 0.05]"), "drop"),
        (lambda t: t.replace("name: t", "name: t\nbag_model: jelly"), "bag_model"),
        (
            lambda t: t.replace("name: t", "name: t\ncamera: {fov_y_deg: 45, widht: 640}"),
            "camera.widht",
        ),
        (
            lambda t: t.replace("xyz: [0.6, 0.1, 0.025]", "xyz: [0.6, 0.1, 0.025], bend_deg: 55"),
            "bags[1].bend_deg",
        ),
        (
            lambda t: t.replace(
                "xyz: [0.6, 0.1, 0.025]", "xyz: [0.6, 0.1, 0.025], bend_deg: 20"
            ).replace("name: t", "name: t\nbag_model: fem"),
            "bags[1].bend_deg",
        ),
        # The robot tells the target by its color: a bag of that color, or a darker shade of it, is
        # another target to it; a palette without the target's color never sees it.
        (lambda t: t.replace("color: [0.1, 0.1, 0.8]", "color: [0.8, 0.1, 0.1]"), "bags[1].color"),
        (
            lambda t: t.replace("color: [0.1, 0.1, 0.8]", "color: [0.6, 0.07, 0.07]"),
            "bags[1].color",
        ),
        (
            lambda t: t.replace(
                "name: t", "name: t\nperception: {colors: [{name: blue, rgb: [0.1, 0.1, 0.8]}]}"
            ),
            "perception.colors",
        ),
    ],
)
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


def test_every_system_config_is_read_from_the_scenario():
    text = (
        GOOD
        + """
station: {time_step: 0.002, gripper: {max_opening: 0.12}}
perception: {on_top_min_dz: 0.02}
registration: {t0: 0.001}
planner: {name: baseline, config: {bbox_cost: removals, grasp: {num_thetas: 8}}}
pick_and_place: {lift_height: 0.25}
supervisor: {max_actions: 7}
"""
    )
    s = load_scenario_text(text, "full.yaml")
    assert s.station.time_step == 0.002 and s.station.gripper.max_opening == 0.12
    assert s.perception.on_top_min_dz == 0.02 and s.registration.t0 == 0.001
    assert s.planner.name == "baseline" and s.planner.config.bbox_cost == "removals"
    assert s.planner.config.grasp.num_thetas == 8
    assert s.pick_and_place.lift_height == 0.25 and s.supervisor.max_actions == 7


def test_overrides_go_through_the_same_checks():
    s = load_scenario_text(
        GOOD,
        "good.yaml",
        [
            "station.time_step=0.002",
            "bags[1].mass=0.2",
            "planner.config.grasp.num_thetas=6",
            "place=[0.3, -0.45, 0.06]",
        ],
    )
    assert s.station.time_step == 0.002 and s.bags[1].mass == 0.2
    assert s.planner.config.grasp.num_thetas == 6 and s.place == [0.3, -0.45, 0.06]
    for bad, field in [
        ("station.time_stepp=1", "station.time_stepp"),
        ("station.time_step=0.5", "station.time_step"),
        ("planner.config.bbox_cost=cheap", "planner.config.bbox_cost"),
        ("supervisor.max_actions=0", "supervisor.max_actions"),
        ("bags[1].mass=heavy", "bags[1].mass"),
        ("registration.anneal_rate=1.5", "registration.anneal_rate"),
    ]:
        with pytest.raises(ScenarioError) as err:
            load_scenario_text(GOOD, "good.yaml", [bad])
        assert str(err.value).startswith("good.yaml: ") and f"'{field}'" in str(err.value)
    with pytest.raises(ScenarioError, match="FIELD=VALUE"):
        load_scenario_text(GOOD, "good.yaml", ["station.time_step"])
    with pytest.raises(ScenarioError, match="no item 5"):
        load_scenario_text(GOOD, "good.yaml", ["bags[5].mass=1"])


@pytest.mark.parametrize(
    "edit, field",
    [
        ("perception: {width: 320}", "perception.width"),
        ("perception: {bag_max_size: [0.2]}", "perception.bag_max_size"),
        ("perception: {bag_max_size: [0.2, -0.1]}", "perception.bag_max_size"),
        ("perception: {footprint_bag_size: [0.2]}", "perception.footprint_bag_size"),
        ("perception: {footprint_bag_size: [0.2, 0.0]}", "perception.footprint_bag_size"),
        ("perception: {footprint_min_overlap: -1.0e-4}", "perception.footprint_min_overlap"),
        ("planner: {name: psychic}", "planner.name"),
        ("planner: {name: scripted, remove: [red]}", "planner.remove[0]"),
        ("planner: {name: scripted, remove: [green]}", "planner.remove[0]"),
        ("planner: {name: nbo, remove: [blue]}", "planner.remove"),
        ("station: {gripper: {max_opening: 0.04}}", "planner.config.grasp.clearance"),
        ("seed: -1", "seed"),
    ],
)
def test_system_config_errors_name_their_path(edit, field):
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(GOOD + edit + "\n", "bad.yaml")
    assert f"'{field}'" in str(err.value) and "\n" not in str(err.value)


def test_the_resolved_scenario_reads_back_the_same():
    import yaml

    from pile_retrieval.diagrams.scenario import scenario_yaml
    from pile_retrieval.diagrams.scenario_loader import scenario_from_raw

    s = load_scenario(SCENARIO_DIR / "mixed_pile.yaml", ["planner.name=oracle"])
    again = scenario_from_raw(yaml.safe_load(scenario_yaml(s)), "resolved.yaml")
    assert again == s


# ---------------------------------------------------------------------------------------------
# Checks of meaning before anything is built: the camera's view, spawn boxes, place and drop,
# values Drake refuses at build time.


def _rejects(text: str, overrides=()) -> str:
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(text, "bad.yaml", list(overrides))
    message = str(err.value)
    assert message.startswith("bad.yaml: ") and "\n" not in message, message
    return message


@pytest.mark.parametrize(
    "camera",
    [
        "{look_at: [1.5, 0.0, 0.0]}",  # looks past the pile
        "{fov_y_deg: 20}",  # too narrow
        "{position: [0.6, 0.0, 0.3]}",  # too close: 44 % of it
        "{position: [0.6, 0.0, 0.5], look_at: [0.6, 0.2, 0.0]}",  # askew: 61 % of it
    ],
)
def test_a_camera_that_misses_the_pile_area_is_refused(camera):
    message = _rejects(GOOD + f"camera: {camera}\n")
    for name in ("camera.position", "camera.look_at", "camera.fov_y_deg"):
        assert f"'{name}'" in message
    assert "at least 90%" in message and "pile area" in message


def test_a_camera_that_sees_most_of_the_pile_area_loads():
    from pile_retrieval.diagrams import scenario_geometry as geom
    from pile_retrieval.diagrams.scenario_checks import MIN_PILE_VIEW
    from pile_retrieval.systems.camera import intrinsics
    from pile_retrieval.systems.camera import look_at as camera_pose

    for text, position, look_at, fov in (
        ("{position: [0.6, 0.0, 1.2], fov_y_deg: 40}", [0.6, 0.0, 1.2], [0.6, 0.0, 0.0], 40),
        (
            "{position: [0.1, 0.0, 1.0], look_at: [0.6, 0.0, 0.0]}",
            [0.1, 0.0, 1.0],
            [0.6, 0.0, 0.0],
            45,
        ),
    ):
        cam = load_scenario_text(GOOD + f"camera: {text}\n", "ok.yaml").camera
        assert (cam.position, cam.look_at, cam.fov_y_deg) == (position, look_at, fov)
        assert (cam.width, cam.height, cam.depth_range) == (640, 480, [0.1, 3.0])
        seen = geom.visible_fraction(
            geom.pile_grid(),
            camera_pose(position, look_at).GetAsMatrix4(),
            intrinsics(640, 480, fov),
            640,
            480,
            cam.depth_range,
        )
        assert MIN_PILE_VIEW <= seen <= 1.0


@pytest.mark.parametrize(
    "camera, field",
    [
        ("{depth_range: [3.0, 0.1]}", "camera.depth_range"),
        ("{depth_range: [0.0, 3.0]}", "camera.depth_range"),
        ("{depth_range: [0.1, 0.5]}", "camera.depth_range"),  # the pile lies 0.95 m away
        ("{width: 100000}", "camera.width"),
        ("{width: 1}", "camera.width"),  # Drake's CameraInfo refuses it at station build
        ("{position: [0.6, 0.0, -0.5], look_at: [0.6, 0.0, 0.5]}", "camera.position"),
    ],
)
def test_camera_values_that_fail_later_are_refused(camera, field):
    assert f"'{field}'" in _rejects(GOOD + f"camera: {camera}\n")


@pytest.mark.parametrize(
    "field, bad, bound, says",
    [
        ("supervisor.settle_s", "1.0e+6", "60", "is 1000000.0; allowed: 0 .. 60 s"),
        ("station.time_step", "1.0e-9", "0.0001", "is 1e-09; allowed: 0.0001 .. 0.02 s"),
        ("supervisor.period", "1.0e-9", "0.001", "is 1e-09; allowed: 0.001 .. 1 s"),
        ("supervisor.max_actions", "100000", "100", "is 100000; allowed: an integer in 1 .. 100"),
        ("name", "n" * 300, "n" * 128, "300 bytes; it names output files"),
    ],
)
def test_values_that_would_not_finish_or_cannot_name_a_file_are_refused(field, bad, bound, says):
    assert f"field '{field}' " in _rejects(GOOD, [f"{field}={bad}"])
    assert says in _rejects(GOOD, [f"{field}={bad}"])
    load_scenario_text(GOOD, "ok.yaml", [f"{field}={bound}"])  # the bound itself is allowed


def test_bags_spawned_inside_each_other_are_refused_beyond_5_mm():
    # red spans y -0.0425 .. 0.0425; blue (unrotated, 0.085 wide) centred at y.
    def at(y):
        return GOOD.replace("xyz: [0.6, 0.1, 0.025]", f"xyz: [0.6, {y}, 0.025]")

    load_scenario_text(at(0.085 - 0.004), "ok.yaml")  # 4 mm: settles apart
    message = _rejects(at(0.085 - 0.006))  # 6 mm
    assert "'bags[0].xyz'" in message and "'bags[1].xyz'" in message
    assert "'red' and 'blue'" in message and "6 mm" in message and "at most 5 mm" in message
    # The boxes are oriented: blue turned 45 degrees lies clear of red where its axis-aligned
    # bounds would not.
    turned = GOOD.replace(
        "xyz: [0.6, 0.1, 0.025], rpy_deg: [0, 0, 0]", "xyz: [0.72, 0.1, 0.025], rpy_deg: [0, 0, 45]"
    )
    load_scenario_text(turned, "ok.yaml")
    # Stacked: blue lies on red, 5 mm above it.
    load_scenario_text(GOOD.replace("xyz: [0.6, 0.1, 0.025]", "xyz: [0.6, 0.0, 0.07]"), "ok.yaml")
    assert "'bags[1].xyz'" in _rejects(
        GOOD.replace("xyz: [0.6, 0.1, 0.025]", "xyz: [0.6, 0.0, 0.05]")
    )


def test_a_bag_spawned_into_the_table_is_refused():
    tilted = GOOD.replace("rpy_deg: [0, 0, 0]}", "rpy_deg: [30, 0, 0]}", 1)
    message = _rejects(tilted)
    assert "'bags[0].xyz'" in message and "into the table" in message


@pytest.mark.parametrize(
    "edit, field",
    [
        ("place: [0.5, 0.0, 0.02]", "place"),  # on the pile
        ("place: [0.3, 0.3, 0.02]", "place"),  # within 6 cm of it
        ("drop: [0.3, 0.3, 0.05]", "drop"),  # the bin's walls in the pile area
        ("place: [0.3, 0.45, 0.02]", "place"),  # into the drop bin
    ],
)
def test_a_place_or_drop_that_would_fail_is_refused(edit, field):
    assert f"'{field}'" in _rejects(GOOD + edit + "\n")


@pytest.mark.parametrize(
    "edit, field",
    [
        ("station: {iiwa_kp: [4000, 4000, -1, 2000, 1000, 500, 300]}", "station.iiwa_kp"),
        ("station: {gripper_force_limit: 0}", "station.gripper_force_limit"),
        ("station: {bag: {sphere_spacing: 0}}", "station.bag.sphere_spacing"),
        ("station: {bag: {in_plane_limit_deg: 20}}", "station.bag.in_plane_limit_deg"),
        ("station: {bag: {knuckle_mass_fraction: 0.5}}", "station.bag.knuckle_mass_fraction"),
        ("station: {fem_bag: {poissons_ratio: 0.5}}", "station.fem_bag.poissons_ratio"),
        ("station: {fem_bag: {divisions: [4, 1]}}", "station.fem_bag.divisions"),
        ("station: {render: false}", "station.render"),  # nbo needs the camera
        ("perturbation: {xy_std: .nan}", "perturbation.xy_std"),
        ("seed: 99999999999999999999", "seed"),
        ("name: ../elsewhere", "name"),
    ],
)
def test_values_drake_or_the_episode_would_refuse_are_refused(edit, field):
    assert f"'{field}'" in _rejects(GOOD + edit + "\n")


def test_huge_numbers_and_infinities_are_refused():
    assert "'bags[0].mass'" in _rejects(GOOD.replace("mass: 0.15", "mass: .inf", 1))
    assert "'bags[0].mass'" in _rejects(GOOD.replace("mass: 0.15", "mass: 1" + "0" * 400, 1))
    assert "not valid YAML" in _rejects(GOOD.replace("mass: 0.15", "mass: 1" + "0" * 5000, 1))
    assert "not valid YAML" in _rejects("bags: " + "[" * 5000 + "]" * 5000)


def test_an_override_into_a_list_by_name_is_one_line():
    assert "--set 'bags.mass=1'" in _rejects(GOOD, ["bags.mass=1"])
    assert "bags[0]" in _rejects(GOOD, ["bags.mass=1"])


@pytest.mark.parametrize("name", ["fem_divisions", "fem_youngs_modulus", "fem_poissons_ratio"])
def test_the_fem_bag_parameters_are_read_only_nested_under_fem_bag(name):
    assert "unknown field 'station." + name + "'" in _rejects(GOOD + f"station: {{{name}: 1}}\n")
    s = load_scenario_text(GOOD + "station: {fem_bag: {divisions: [6, 3, 2]}}\n", "good.yaml")
    assert s.station.fem_bag.divisions == [6, 3, 2] and s.station.fem_bag.youngs_modulus == 3.0e4


def test_box_penetration_agrees_with_a_linear_program():
    """The separating-axis depth is > 0 exactly when the boxes' interiors meet (a point lies
    inside both with slack t > 0), and for axis-aligned boxes it is the least interval overlap."""
    import numpy as np
    from scipy.optimize import linprog

    from pile_retrieval.diagrams import scenario_geometry as geom

    def slack(c, R, h):
        # max t such that some x has |a_k . (x - c_b)| + t <= h_bk for every box b and axis k
        A, b = [], []
        for cb, Rb, hb in zip(c, R, h):
            for k in range(3):
                a = Rb[:, k]
                A += [[*a, 1.0], [*-a, 1.0]]
                b += [hb[k] + a @ cb, hb[k] - a @ cb]
        r = linprog([0, 0, 0, -1], A_ub=A, b_ub=b, bounds=[(None, None)] * 3 + [(None, 1)])
        return -r.fun

    rng = np.random.default_rng(0)
    n = 150
    sizes = rng.uniform(0.02, 0.2, (2 * n, 3))
    xyz = rng.uniform(-0.1, 0.1, (2 * n, 3))
    rpy = rng.uniform(-180, 180, (2 * n, 3))
    agree = 0
    for k in range(n):
        pair = slice(2 * k, 2 * k + 2)
        c, R, h = geom.box_frames(sizes[pair], xyz[pair], rpy[pair])
        (depth,) = geom.box_penetration(c, R, h)[2]
        t = slack(c, R, h)
        if abs(depth) > 1e-6 and abs(t) > 1e-6:
            assert (depth > 0) == (t > 0), (k, depth, t)
            agree += 1
    assert agree > 0.9 * n
    c, R, h = geom.box_frames(
        [[0.2, 0.1, 0.04], [0.1, 0.1, 0.04]],
        [[0, 0, 0], [0.14, 0.03, 0.01]],
        [[0, 0, 0], [0, 0, 0]],
    )
    assert geom.box_penetration(c, R, h)[2][0] == pytest.approx(0.01)  # x: 0.1 + 0.05 - 0.14


def test_yaml_11_exponents_are_explained_and_huge_values_refused():
    message = _rejects(GOOD + "station: {time_step: 2e-3}\n")
    assert "'station.time_step'" in message and "write 1.0e-3" in message
    for edit, field in [
        ("camera: {position: [0.6, 0.0, 1.0e+300]}", "camera.position"),
        ("perturbation: {xy_std: 0.5}", "perturbation.xy_std"),
    ]:
        assert f"'{field}'" in _rejects(GOOD + edit + "\n")
    assert "'bags[0].size'" in _rejects(GOOD.replace("size: [0.14,", "size: [1.0e+300,", 1))
    assert "'bags[0].mass'" in _rejects(GOOD.replace("mass: 0.15", "mass: 1.0e+300", 1))


def test_the_planners_pads_reach_at_most_the_thickest_bag_of_the_pile():
    s = load_scenario_text(GOOD, "good.yaml")
    length, width, thickness = s.largest_bag()
    assert (length, width, thickness) == (
        max(max(b.size[:2]) for b in s.bags),
        max(min(b.size[:2]) for b in s.bags),
        max(b.size[2] for b in s.bags),
    )
    assert thickness < s.planner.config.grasp.max_pad_depth
    cfg = s.planner_config()
    assert cfg.grasp.max_pad_depth == thickness
    assert s.planner.config.grasp.max_pad_depth == 0.05  # the scenario's own field is kept
    # A thinner setting stays; 0 (off) stays off.
    s = load_scenario_text(GOOD, "good.yaml", ["planner.config.grasp.max_pad_depth=0.02"])
    assert s.planner_config().grasp.max_pad_depth == 0.02
    s = load_scenario_text(GOOD, "good.yaml", ["planner.config.grasp.max_pad_depth=0.0"])
    assert s.planner_config().grasp.max_pad_depth == 0.0


def test_the_planners_seed_is_the_trials_unless_the_config_names_one():
    s = load_scenario_text(GOOD, "good.yaml", ["seed=7"])
    assert s.planner.config.seed is None and s.planner_config().seed == 7
    assert perturbed(s, 3).planner_config().seed == 10  # each trial draws its own
    s = load_scenario_text(GOOD, "good.yaml", ["seed=7", "planner.config.seed=5"])
    assert perturbed(s, 3).planner_config().seed == 5
    for bad in ("-1", "1.5", "true"):
        assert "'planner.config.seed'" in _rejects(GOOD, [f"planner.config.seed={bad}"])


def test_a_key_given_twice_is_one_line():
    # PyYAML keeps the last of two keys: a second target further down would silently win.
    message = _rejects(GOOD + "target: blue\n")
    assert "key 'target' is given twice (lines 3 and 9)" in message
    message = _rejects(
        GOOD.replace("mass: 0.15, xyz: [0.6, 0.1", "mass: 0.15, mass: 0.2, xyz: [0.6, 0.1")
    )
    assert "key 'mass' is given twice" in message


def _first_draw_fails(s, trial) -> bool:
    """Whether trial's first draw of s (the trial's own seed) breaks the spawn rules."""
    from pile_retrieval.diagrams import scenario as sc
    from pile_retrieval.diagrams.scenario_checks import check_start

    try:
        check_start(sc._drawn_start(s, s.seed + trial, np.random.default_rng(s.seed + trial)))
    except ScenarioError:
        return True
    return False


def test_a_trial_whose_first_draw_keeps_the_spawn_rules_starts_as_before():
    s = load_scenario(SCENARIO_DIR / "four_square.yaml")
    t3 = perturbed(s, 3)
    # trial 3 as drawn before draws were checked: the offsets of the trial's seed, unchanged
    assert t3.seed == 3 and t3.bags[0].name == "red"
    assert t3.bags[0].xyz == [0.6081636764855407, -0.010222660125256727, 0.021]
    assert t3.bags[0].rpy_deg == [0.0, 0.0, 0.8361976934515577]
    assert not any(_first_draw_fails(s, k) for k in (*range(5), *range(100, 110)))


def test_a_trial_that_breaks_the_spawn_rules_is_drawn_again_else_refused(monkeypatch):
    from pile_retrieval.diagrams import scenario as sc
    from pile_retrieval.diagrams.scenario_checks import check_start

    s = load_scenario(SCENARIO_DIR / "four_square.yaml", ["perturbation.xy_std=0.03"])
    k = next(k for k in range(100) if _first_draw_fails(s, k))
    first = sc._drawn_start(s, s.seed + k, np.random.default_rng(s.seed + k))
    again = perturbed(s, k)
    check_start(again)  # a start the spawn rules allow, not the first draw, the same each time
    assert [b.xyz for b in again.bags] != [b.xyz for b in first.bags]
    assert [b.xyz for b in perturbed(s, k).bags] == [b.xyz for b in again.bags]
    assert again.seed == s.seed + k
    monkeypatch.setattr(sc, "MAX_START_DRAWS", 1)
    with pytest.raises(ScenarioError) as err:
        perturbed(s, k)
    message = str(err.value)
    assert message.startswith(f"scenario 'four_square', trial {k}: none of 1 draws of the start")
    assert "mm inside each other" in message and "\n" not in message


def test_the_perturbation_bounds_are_where_a_valid_start_is_still_drawn():
    # four_square at the largest deviations allowed: every one of 100 trials draws a valid
    # start, though its first draw breaks the rules in many of them
    largest = ["perturbation.xy_std=0.03", "perturbation.yaw_std_deg=20.0"]
    s = load_scenario(SCENARIO_DIR / "four_square.yaml", largest)
    assert sum(_first_draw_fails(s, k) for k in range(100)) > 10
    for k in range(100):
        perturbed(s, k)
    for field, bad in (("xy_std", "0.05"), ("yaw_std_deg", "30.0")):
        message = _rejects(GOOD, [f"perturbation.{field}={bad}"])
        assert "'perturbation.xy_std'" in message and "[0, 0.03] m and [0, 20] degrees" in message
