"""Segmenters (perception.name) and target-shape estimators (registration.name) by name
(diagrams/plugins.py): each loads from an importable module, from a file (relative to the
scenario file) and from an entry point, the built-ins among them; each bad name is refused in
one line naming the field; a plug-in's config_type is what its kind's config mapping is parsed
into, checked like every other field, and what the plug-in is built with; the examples'
median segmenter segments a noisy image that the built-in breaks into pieces."""

import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import CAMERA, X_WC_down, quiet_episode, region, segment, two_rectangles
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from pile_retrieval.diagrams import plugins
from pile_retrieval.diagrams.episode import build_episode
from pile_retrieval.diagrams.scenario import SCENARIO_DIR, ScenarioError, scenario_yaml
from pile_retrieval.diagrams.scenario_loader import (
    load_scenario,
    load_scenario_text,
    scenario_from_raw,
)
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.perception import Rgb2dSegmenter
from pile_retrieval.systems.registration import TargetShapeEstimator
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.segmenter_config import SegmenterConfig

ROOT = Path(__file__).resolve().parents[2]
SINGLE = SCENARIO_DIR / "single_visible.yaml"
MEDIAN = f"{ROOT / 'examples' / 'median_segmenter.py'}:MedianSegmenter"
FIELDS = {"segmenter": "perception.name", "estimator": "registration.name"}
CLASSES = {"segmenter": "Blind", "estimator": "Visible"}

# Plug-ins of the three kinds, each with a config of its own; TAG tells which copy was loaded.
SOURCE = """
from dataclasses import dataclass

from pile_retrieval.systems.plan_types import PlannerConfig
from pile_retrieval.systems.registration_config import RegistrationConfig
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.segmenter_config import SegmenterConfig
from pile_retrieval.systems.target_estimate import TargetEstimate
from pile_retrieval.systems.user_estimator import UserEstimator
from pile_retrieval.systems.user_planner import UserPlanner
from pile_retrieval.systems.user_segmenter import UserSegmenter


@dataclass
class BlindConfig(SegmenterConfig):
    blur: int = 3


class Blind(UserSegmenter):
    TAG = {tag!r}
    config_type = BlindConfig

    def segment(self, images):
        return Segmentation()


@dataclass
class VisibleConfig(RegistrationConfig):
    lift: float = 0.0


class Visible(UserEstimator):
    TAG = {tag!r}
    config_type = VisibleConfig

    def estimate(self, segmentation):
        t = segmentation.target_index
        if t is None:
            return self.no_estimate("visible: the target is not seen")
        points = segmentation.regions[t].points + [0.0, 0.0, self.config.lift]
        return TargetEstimate(points=points, method="visible")


@dataclass
class ReachConfig(PlannerConfig):
    reach: float = 0.5


class Reach(UserPlanner):
    config_type = ReachConfig

    def plan(self, observation):
        return observation.give_up(f"reach {{observation.config.reach}}")


class BadConfig(UserSegmenter):
    config_type = dict


class OtherKindsConfig(UserEstimator):
    config_type = BlindConfig
"""


def write(path: Path, tag: str, text: str = SOURCE) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text.format(tag=tag)))
    return path


@pytest.fixture
def new_modules():
    """Forgets the modules a test imported (its plug-ins), so that each test imports its own."""
    before = set(sys.modules)
    yield
    for name in set(sys.modules) - before:
        del sys.modules[name]


def scenario_with(tmp_path: Path, **fields) -> Path:
    """single_visible with `fields` (top-level mappings) replaced, written under tmp_path."""
    raw = yaml.safe_load(SINGLE.read_text())
    raw.update(fields)
    path = tmp_path / "suite" / "pile.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize("kind", ["segmenter", "estimator"])
def test_each_kind_loads_from_a_module(kind, tmp_path, monkeypatch, new_modules):
    write(tmp_path / "lab_a" / "__init__.py", "", "")
    write(tmp_path / "lab_a" / "kinds.py", "module")
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = plugins.load_plugin(kind, f"lab_a.kinds:{CLASSES[kind]}")
    assert cls.__name__ == CLASSES[kind] and cls.TAG == "module"


def test_each_kind_loads_from_a_file_relative_to_the_scenario(tmp_path, monkeypatch, new_modules):
    write(tmp_path / "suite" / "plugins" / "kinds.py", "beside the scenario")
    write(tmp_path / "plugins" / "kinds.py", "beside the working directory")
    path = scenario_with(
        tmp_path,
        perception={"name": "plugins/kinds.py:Blind"},
        registration={"name": "plugins/kinds.py:Visible"},
    )
    monkeypatch.chdir(tmp_path)
    s = load_scenario(path)
    beside = tmp_path / "suite" / "plugins" / "kinds.py"
    assert (s.perception.name, s.registration.name) == (f"{beside}:Blind", f"{beside}:Visible")
    assert plugins.load_plugin("segmenter", s.perception.name).TAG == "beside the scenario"
    assert plugins.load_plugin("estimator", s.registration.name).TAG == "beside the scenario"


def test_each_kind_loads_from_an_installed_entry_point(tmp_path, monkeypatch, new_modules):
    # A tiny installed distribution: its dist-info on sys.path registers the entry points.
    write(tmp_path / "lab_c_kinds.py", "entry point")
    info = tmp_path / "lab_c-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-c\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[pile_retrieval.segmenters]\nlab-blind = lab_c_kinds:Blind\n"
        "[pile_retrieval.estimators]\nlab-visible = lab_c_kinds:Visible\n"
        "lab-broken = lab_c_missing:Visible\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert plugins.load_plugin("segmenter", "lab-blind").TAG == "entry point"
    assert plugins.load_plugin("estimator", "lab-visible").TAG == "entry point"
    with pytest.raises(ConfigError, match="lab_c_missing") as err:
        plugins.load_plugin("estimator", "lab-broken")
    assert err.value.field == "registration.name"
    s = load_scenario(SINGLE, ["perception.name=lab-blind", "registration.name=lab-visible"])
    assert (s.perception.name, s.registration.name) == ("lab-blind", "lab-visible")
    assert type(s.perception).__name__ == "BlindConfig"


def test_the_built_ins_are_entry_points_and_load_by_name(monkeypatch):
    from importlib.metadata import entry_points

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]
    for kind, cls in (("segmenter", Rgb2dSegmenter), ("estimator", TargetShapeEstimator)):
        k = plugins.KINDS[kind]
        assert pyproject[k.group] == k.builtins
        installed = {ep.name: ep.value for ep in entry_points(group=k.group)}
        assert {n: installed.get(n) for n in k.builtins} == k.builtins
        assert plugins.load_plugin(kind, next(iter(k.builtins))) is cls
    s = load_scenario(SINGLE)
    assert (s.perception.name, s.registration.name) == ("rgb2d", "tps-rpm")
    assert type(s.perception) is SegmenterConfig
    # An editable install older than the entry points still finds the built-ins.
    monkeypatch.setattr(plugins.importlib.metadata, "entry_points", lambda group: [])
    assert plugins.load_plugin("segmenter", "rgb2d") is Rgb2dSegmenter
    assert plugins.load_plugin("estimator", "tps-rpm") is TargetShapeEstimator


def _bad_cases(tmp_path: Path, kind: str) -> list:
    """(name, words the one line must hold) of each bad name of `kind`."""
    mine = write(tmp_path / "kinds.py", "bad")
    other = CLASSES["estimator" if kind == "segmenter" else "segmenter"]
    base = plugins.KINDS[kind].base.partition(":")[2]
    group = plugins.KINDS[kind].group
    return [
        ("lab_nowhere.kinds:Blind", ["no module 'lab_nowhere'"]),
        (f"{tmp_path / 'missing.py'}:Blind", ["no file", str(tmp_path / "missing.py")]),
        (f"{mine}:Yours", ["defines no 'Yours'", "Blind", "Visible"]),
        (f"{mine}:{other}", ["a class, not a subclass", base]),
        ("pile_retrieval.systems.planner:NextBestOption", ["not a subclass", base]),
        ("psychic", ["no entry point", group, "file.py:Class"]),
        ("kinds.py:", ["allowed:"]),
    ] + (
        [(f"{mine}:BadConfig", ["config_type", "not a dataclass subclassing", "SegmenterConfig"])]
        if kind == "segmenter"
        else [(f"{mine}:OtherKindsConfig", ["config_type", "BlindConfig", "RegistrationConfig"])]
    )


@pytest.mark.parametrize("kind", ["segmenter", "estimator"])
def test_each_bad_name_is_one_line_naming_the_field(kind, tmp_path, new_modules):
    field = FIELDS[kind]
    for name, words in _bad_cases(tmp_path, kind):
        with pytest.raises(ConfigError) as err:
            plugins.load_plugin(kind, name)
        message = str(err.value)
        assert err.value.field == field and "\n" not in message, message
        assert message.startswith(f"field '{field}' is {name!r}: "), message
        assert all(w in message for w in words), (words, message)
    # A scenario naming one is refused in one line naming its file and the field.
    text = SINGLE.read_text()
    for name, words in _bad_cases(tmp_path, kind)[:4]:
        with pytest.raises(ScenarioError) as err:
            load_scenario_text(text, "bad.yaml", [f"{field}={name}"])
        message = str(err.value)
        assert message.startswith(f"bad.yaml: field '{field}' is "), message
        assert "\n" not in message and all(w in message for w in words), message


def test_a_plugins_config_is_parsed_into_its_config_type(tmp_path, new_modules):
    write(tmp_path / "suite" / "kinds.py", "config")
    path = scenario_with(
        tmp_path,
        perception={"name": "kinds.py:Blind", "blur": 7, "fh_k": 200},
        registration={"name": "kinds.py:Visible", "lift": 1},
        planner={"name": "kinds.py:Reach", "config": {"reach": 0.3, "bbox_cost": "removals"}},
    )
    s = load_scenario(path, ["perception.blur=9"])
    assert type(s.perception).__name__ == "BlindConfig"
    assert (s.perception.blur, s.perception.fh_k) == (9, 200.0)
    assert type(s.registration).__name__ == "VisibleConfig" and s.registration.lift == 1.0
    assert isinstance(s.registration.lift, float)
    assert (s.planner.config.reach, s.planner.config.bbox_cost) == (0.3, "removals")
    assert s.planner_config().reach == 0.3
    # The resolved scenario an episode writes out reads back the same.
    assert scenario_from_raw(yaml.safe_load(scenario_yaml(s)), "elsewhere.yaml") == s
    # Without a config of its own the planner's is PlannerConfig's default.
    s = load_scenario(path, ["planner.config={}"])
    assert s.planner.config.reach == 0.5


def test_a_bad_config_field_is_refused_in_one_line(tmp_path, new_modules):
    write(tmp_path / "suite" / "kinds.py", "config")
    path = scenario_with(
        tmp_path,
        perception={"name": "kinds.py:Blind"},
        registration={"name": "kinds.py:Visible"},
        planner={"name": "kinds.py:Reach"},
    )
    text, name = path.read_text(), str(path)
    cases = [
        (["perception.blurr=5"], "unknown field 'perception.blurr'; allowed fields: name, "),
        (["perception.blur=wide"], "field 'perception.blur' must be an integer, got 'wide'"),
        (["registration.lifts=1"], "unknown field 'registration.lifts'"),
        (["planner.config.reaches=1"], "unknown field 'planner.config.reaches'"),
        (["perception.name=rgb2d", "perception.blur=5"], "unknown field 'perception.blur'"),
        (["planner.name=nbo", "planner.config.reach=1"], "unknown field 'planner.config.reach'"),
    ]
    for sets, words in cases:
        with pytest.raises(ScenarioError) as err:
            load_scenario_text(text, name, sets)
        message = str(err.value)
        assert message.startswith(f"{name}: {words}") and "\n" not in message, message
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(text, name, ["perception.blurr=5"])
    assert "blur" in str(err.value).rpartition("allowed fields:")[2]
    # The median segmenter's config checks its own field.
    with pytest.raises(ScenarioError) as err:
        load_scenario(SINGLE, [f"perception.name={MEDIAN}", "perception.median_kernel=4"])
    assert str(err.value).endswith(
        "field 'perception.median_kernel' is 4; allowed: an odd integer >= 3"
    ), str(err.value)


def test_an_object_target_takes_the_built_in_estimator_only(tmp_path, new_modules):
    mine = write(tmp_path / "kinds.py", "object")
    with pytest.raises(ScenarioError) as err:
        load_scenario(SCENARIO_DIR / "mug_pour.yaml", [f"registration.name={mine}:Visible"])
    message = str(err.value)
    assert "field 'registration.name'" in message and "is an object" in message, message


def perception_ports(ep) -> dict:
    """{(input system, port): (output system, port)} of every connection of the episode's
    segmenter and target estimator, the planner's name PLANNER."""
    own = {s.get_name() for s in ep.perception}

    def name(system) -> str:
        return "PLANNER" if system is ep.planner else system.get_name()

    out = {}
    for (sys_in, i), (sys_out, o) in ep.diagram.connection_map().items():
        a = (name(sys_in), sys_in.get_input_port(i).get_name())
        b = (name(sys_out), sys_out.get_output_port(o).get_name())
        if own & {a[0], b[0]}:
            out[a] = b
    return out


def test_plugins_are_wired_as_the_built_ins_and_built_with_their_configs(tmp_path, new_modules):
    mine = write(tmp_path / "kinds.py", "wired")
    built_in = build_episode(load_scenario(SINGLE))
    sets = [
        f"perception.name={mine}:Blind",
        "perception.blur=5",
        f"registration.name={mine}:Visible",
        "registration.lift=0.01",
        f"planner.name={mine}:Reach",
        "planner.config.reach=0.25",
    ]
    ep = build_episode(load_scenario(SINGLE, sets))
    seg, est = ep.perception
    assert (type(seg).__name__, type(est).__name__) == ("Blind", "Visible")
    assert (seg.config.blur, est.config.lift, ep.planner.config.reach) == (5, 0.01, 0.25)
    assert seg.target_color == built_in.perception[0].target_color
    assert perception_ports(ep) == perception_ports(built_in)
    assert perception_ports(built_in)[("target_estimator", "segmentation")] == (
        "segmenter",
        "segmentation",
    )


def test_a_user_estimator_is_one_method_on_the_segmentation(tmp_path, new_modules):
    cls = plugins.load_plugin("estimator", f"{write(tmp_path / 'kinds.py', 'eval')}:Visible")
    system = cls(bag_size=[0.14, 0.085, 0.04], config=cls.config_type(lift=0.01))
    points = np.array([[0.6, 0.0, 0.04], [0.62, 0.01, 0.04]])
    context = system.CreateDefaultContext()
    port = system.GetInputPort("segmentation")
    port.FixValue(context, Segmentation(regions=[region(0, points, "red")], target_index=0))
    te = system.GetOutputPort("target_estimate").Eval(context)
    assert te.method == "visible"
    np.testing.assert_allclose(te.points, points + [0.0, 0.0, 0.01])
    port.FixValue(context, Segmentation())
    te = system.GetOutputPort("target_estimate").Eval(context)
    assert te.method == "none" and te.footprint.shape == system.grid.shape
    assert not te.footprint.any() and "not seen" in te.message


def test_the_median_segmenter_segments_a_noisy_image_the_built_in_breaks_up(new_modules):
    rgb, depth = two_rectangles(step=True)  # A (target) under B, both red, on a gray table
    noisy = rgb.copy()
    rng = np.random.default_rng(0)
    hit = rng.random(rgb.shape[:2]) < 0.3  # salt and pepper of every color on 30 % of pixels
    noisy[hit] = rng.integers(0, 256, (int(hit.sum()), 3))
    assert len(segment(noisy, depth).regions) > 2  # the built-in sees speckle as bags
    cls = plugins.load_plugin("segmenter", MEDIAN)
    from helpers import segmenter_config

    config = cls.config_type(**vars(segmenter_config()), median_kernel=5)
    system = cls(config, CAMERA, "red")
    context = system.CreateDefaultContext()
    color = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    color.mutable_data[:, :, :3] = noisy
    color.mutable_data[:, :, 3] = 255
    d = ImageDepth32F(depth.shape[1], depth.shape[0])
    d.mutable_data[:, :, 0] = depth
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, d)
    system.GetInputPort("X_WC").FixValue(context, X_WC_down())
    seg = system.GetOutputPort("segmentation").Eval(context)
    assert len(seg.regions) == 2 and seg.target_index == 0 and seg.on_top == {0: [1], 1: []}
    clean = segment(rgb, depth)
    for r, c in zip(seg.regions, clean.regions):
        assert abs(int(r.mask.sum()) - int(c.mask.sum())) < 0.01 * c.mask.sum()


@pytest.mark.slow
def test_an_episode_with_the_median_segmenter_named_by_file(tmp_path):
    path = scenario_with(
        tmp_path,
        perception={"name": "../median.py:MedianSegmenter"},
    )
    (tmp_path / "median.py").write_text((ROOT / "examples" / "median_segmenter.py").read_text())
    s = load_scenario(path)
    assert s.perception.name == f"{tmp_path / 'median.py'}:MedianSegmenter"
    result = quiet_episode(s, tmp_path / "run")
    assert result["success"], result.get("reason")
    assert result["config"]["perception"]["median_kernel"] == 5
