"""Planners by name (diagrams/plugins.py): a planner loads from an importable module, from a
file (relative to the scenario file, or to a given folder) and from an entry point, the
built-ins among them; each bad name is refused in one line naming the field, what was looked
for and where; a plug-in is wired into the episode as NBO is; its name becomes a safe part of
a results folder's name."""

import sys
import textwrap
import tomllib
from pathlib import Path

import pytest
import yaml

from pile_retrieval.diagrams import plugins
from pile_retrieval.diagrams.episode import build_episode
from pile_retrieval.diagrams.scenario import SCENARIO_DIR, ScenarioError, scenario_yaml
from pile_retrieval.diagrams.scenario_loader import (
    load_scenario,
    load_scenario_text,
    scenario_from_raw,
)
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.planner import BaselinePlanner, NextBestOption
from pile_retrieval.systems.random_planner import RandomPlanner
from pile_retrieval.systems.user_planner import UserPlanner

ROOT = Path(__file__).resolve().parents[2]
SINGLE = SCENARIO_DIR / "single_visible.yaml"

# A plug-in's source; TAG tells which copy was loaded.
SOURCE = """
from pile_retrieval.systems.user_planner import UserPlanner


class Mine(UserPlanner):
    TAG = {tag!r}

    def plan(self, observation):
        return observation.give_up("mine gives up")


class NeedsMore(UserPlanner):
    def __init__(self, config, gripper, extra):
        super().__init__(config, gripper)


class NotAPlanner:
    pass


def not_a_class(config, gripper):
    return None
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


def test_a_planner_loads_from_a_module(tmp_path, monkeypatch, new_modules):
    write(tmp_path / "lab_a" / "__init__.py", "", "")
    write(tmp_path / "lab_a" / "greedy.py", "module")
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = plugins.load_plugin("planner", "lab_a.greedy:Mine")
    assert cls.__name__ == "Mine" and cls.TAG == "module" and issubclass(cls, UserPlanner)


def test_a_planner_loads_from_a_file_relative_to_the_folder_given(tmp_path, new_modules):
    write(tmp_path / "one" / "mine.py", "one")
    write(tmp_path / "two" / "mine.py", "two")
    assert plugins.load_plugin("planner", "mine.py:Mine", tmp_path / "two").TAG == "two"
    assert plugins.load_plugin("planner", "one/mine.py:Mine", tmp_path).TAG == "one"
    absolute = f"{tmp_path / 'one' / 'mine.py'}:Mine"
    assert plugins.load_plugin("planner", absolute, tmp_path / "two").TAG == "one"
    assert plugins.absolute_name("one/mine.py:Mine", tmp_path) == absolute
    assert plugins.absolute_name("pkg.mod:Mine", tmp_path) == "pkg.mod:Mine"


def test_a_scenario_names_a_file_relative_to_its_own_folder(tmp_path, monkeypatch, new_modules):
    write(tmp_path / "suite" / "planners" / "mine.py", "beside the scenario")
    write(tmp_path / "planners" / "mine.py", "beside the working directory")
    scenario = tmp_path / "suite" / "pile.yaml"
    raw = yaml.safe_load(SINGLE.read_text())
    raw["planner"] = {"name": "planners/mine.py:Mine"}
    scenario.write_text(yaml.safe_dump(raw))
    monkeypatch.chdir(tmp_path)
    s = load_scenario(scenario)
    assert s.planner.name == f"{tmp_path / 'suite' / 'planners' / 'mine.py'}:Mine"
    assert plugins.load_plugin("planner", s.planner.name).TAG == "beside the scenario"
    # The resolved scenario an episode writes out names the same file wherever it is read.
    monkeypatch.chdir(tmp_path / "suite")
    assert scenario_from_raw(yaml.safe_load(scenario_yaml(s)), "elsewhere.yaml") == s


def test_a_planner_loads_from_an_installed_entry_point(tmp_path, monkeypatch, new_modules):
    # A tiny installed distribution: its dist-info on sys.path registers an entry point.
    write(tmp_path / "lab_b_planners.py", "entry point")
    info = tmp_path / "lab_b-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-b\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[pile_retrieval.planners]\nlab-greedy = lab_b_planners:Mine\n"
        "lab-broken = lab_b_missing:Mine\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert plugins.load_plugin("planner", "lab-greedy").TAG == "entry point"
    with pytest.raises(ConfigError) as err:
        plugins.load_plugin("planner", "lab-broken")
    assert "lab_b_missing" in str(err.value) and "pile_retrieval.planners" in str(err.value)
    # A scenario names it as it names a built-in.
    assert load_scenario(SINGLE, ["planner.name=lab-greedy"]).planner.name == "lab-greedy"


def test_the_perception_built_ins_are_entry_points_and_load_by_name():
    from importlib.metadata import entry_points

    builtins = plugins.KINDS["planner"].builtins
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert pyproject["project"]["entry-points"]["pile_retrieval.planners"] == builtins
    installed = {ep.name: ep.value for ep in entry_points(group="pile_retrieval.planners")}
    assert {k: installed.get(k) for k in builtins} == builtins
    assert plugins.load_plugin("planner", "nbo") is NextBestOption
    assert plugins.load_plugin("planner", "baseline") is BaselinePlanner
    assert plugins.load_plugin("planner", "random") is RandomPlanner


def test_a_built_in_loads_without_its_entry_point_in_stale_metadata(monkeypatch):
    # An editable install older than pyproject.toml's entry points still runs nbo.
    monkeypatch.setattr(plugins.importlib.metadata, "entry_points", lambda group: [])
    assert plugins.load_plugin("planner", "nbo") is NextBestOption
    with pytest.raises(ConfigError, match="no entry point"):
        plugins.load_plugin("planner", "lab-greedy")


def _bad_cases(tmp_path: Path) -> list:
    """(name, words the one line must hold) of each bad name."""
    mine = write(tmp_path / "mine.py", "bad")
    broken = tmp_path / "broken.py"
    broken.write_text("import this_module_does_not_exist_either\n")
    syntax = tmp_path / "syntax.py"
    syntax.write_text("class Mine(:\n")
    return [
        ("lab_nowhere.greedy:Mine", ["no module 'lab_nowhere'", sys.executable]),
        ("pile_retrieval.systems.no_such:Mine", ["no module", "no_such"]),
        (f"{tmp_path / 'missing.py'}:Mine", ["no file", str(tmp_path / "missing.py")]),
        (f"{mine}:Yours", ["defines no 'Yours'", str(mine), "Mine"]),
        (f"{mine}:not_a_class", ["a function", "not a subclass", "UserPlanner"]),
        (f"{mine}:NotAPlanner", ["a class, not a subclass", "PlannerSystem"]),
        (f"{mine}:NeedsMore", ["NeedsMore(config, gripper)", "extra"]),
        (f"{broken}:Mine", ["ModuleNotFoundError", "this_module_does_not_exist_either"]),
        (f"{syntax}:Mine", ["SyntaxError", "syntax.py:1"]),
        ("pile_retrieval.systems.scene:Scene", ["not a subclass", "PlannerSystem"]),
        ("psychic", ["no entry point", "pile_retrieval.planners", "nbo-task", "file.py:Class"]),
        ("mine.py:", ["allowed:"]),
        ("pile_retrieval.systems.planner:Next-Best", ["allowed:"]),
    ]


def test_each_bad_name_is_one_line_naming_the_field_what_and_where(tmp_path, new_modules):
    for name, words in _bad_cases(tmp_path):
        with pytest.raises(ConfigError) as err:
            plugins.load_plugin("planner", name)
        message = str(err.value)
        assert err.value.field == "planner.name" and "\n" not in message, message
        assert message.startswith(f"field 'planner.name' is {name!r}: "), message
        assert all(w in message for w in words), (words, message)


def test_a_scenario_with_a_bad_name_is_refused_in_one_line(tmp_path, new_modules):
    text = SINGLE.read_text()
    for name, words in _bad_cases(tmp_path)[:3]:
        with pytest.raises(ScenarioError) as err:
            load_scenario_text(text, "bad.yaml", [f"planner.name={name}"])
        message = str(err.value)
        assert message.startswith("bad.yaml: field 'planner.name' is "), message
        assert "\n" not in message and all(w in message for w in words), message


def test_a_plugin_is_wired_as_nbo_is(tmp_path, new_modules):
    mine = write(tmp_path / "mine.py", "wired")

    def planner_ports(name: str) -> dict:
        ep = build_episode(load_scenario(SINGLE, [f"planner.name={name}"]))
        own = ep.planner.get_name()
        out = {}
        for (sys_in, i), (sys_out, o) in ep.diagram.connection_map().items():
            a = (sys_in.get_name(), sys_in.get_input_port(i).get_name())
            b = (sys_out.get_name(), sys_out.get_output_port(o).get_name())
            if own in (a[0], b[0]):
                out[tuple("PLANNER" if n == own else n for n in a)] = tuple(
                    "PLANNER" if n == own else n for n in b
                )
        return out

    nbo = planner_ports("nbo")
    assert nbo[("PLANNER", "exclusions")] == ("supervisor", "exclusions")
    assert nbo[("recorder", "decision")] == ("PLANNER", "decision")
    assert planner_ports(f"{mine}:Mine") == nbo
    assert planner_ports("random") == nbo


def test_a_plugin_name_is_a_safe_part_of_a_file_name():
    a, b = "/one/greedy_planner.py:GreedyPlanner", "/two/greedy_planner.py:GreedyPlanner"
    for name in (a, b, "my_pkg.greedy:Greedy", "..", "a/../b.py:C"):
        part = plugins.file_part(name)
        assert part and not set(part) & set("/\\:.") and part not in (".", ".."), part
    assert plugins.file_part(a) != plugins.file_part(b)
    assert plugins.file_part(a).startswith("greedy_planner_py_GreedyPlanner-")
    assert plugins.file_part("nbo-task") == "nbo-task" and plugins.file_part("random") == "random"
    assert plugins.short_name(a) == "greedy_planner.py:GreedyPlanner"
