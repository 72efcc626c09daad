"""Object spec files (models/household.py load_object_spec): each kind of bad input is one
SpecError line naming the file and the field, an OBJ without normals still loads, and a
property-based fuzzer finds no input that escapes as anything else."""

import dataclasses
import math
import tempfile
import typing
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import fuzz_strategies
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pile_retrieval.models import household, meshes
from pile_retrieval.models.household import (
    OBJECTS_DIR,
    Approach,
    ObjectSpec,
    PartBox,
    SpecError,
    TaskSpec,
    load_object_spec,
    write_obj,
)

BOX_V, BOX_F = household.box_mesh((-0.05, -0.03, 0.0), (0.05, 0.03, 0.1))
GOOD = {
    "name": "box",
    "mesh": "box.obj",
    "mass": 0.2,
    "color": [0.5, 0.5, 0.5],
    "tasks": {
        "lift": {
            "part": {"center": [0.0, 0.0, 0.05], "size": [0.1, 0.06, 0.1]},
            "approach": {"axis": [0, 0, -1], "cone_deg": 30},
        },
        "push": {
            "part": {"center": [0.05, 0.0, 0.05], "size": [0.02, 0.06, 0.1]},
            "approach": {"axis": [-1, 0, 0]},
        },
    },
}


def _objects(d: Path) -> Path:
    """box.obj (with normals), bare.obj (without), broken.obj in d; returns d."""
    write_obj(d / "box.obj", BOX_V, BOX_F)
    lines = [f"v {x} {y} {z}" for x, y, z in BOX_V] + [f"f {a} {b} {c}" for a, b, c in BOX_F + 1]
    (d / "bare.obj").write_text("\n".join(lines) + "\n")
    (d / "broken.obj").write_text("v 0 0\nf 1 2 3\n")
    return d


def _spec(d: Path, spec: dict, name="spec.yaml") -> Path:
    p = d / name
    p.write_text(yaml.safe_dump(spec, sort_keys=False))
    return p


def _rejects(d: Path, spec: dict) -> str:
    p = _spec(d, spec)
    with pytest.raises(SpecError) as err:
        load_object_spec(p)
    message = str(err.value)
    assert message.startswith(f"{p}: ") and "\n" not in message, message
    return message


def _edit(**changes) -> dict:
    spec = yaml.safe_load(yaml.safe_dump(GOOD))
    for path, v in changes.items():
        node, keys = spec, path.split("__")
        for k in keys[:-1]:
            node = node[k]
        if v is KeyError:
            del node[keys[-1]]
        else:
            node[keys[-1]] = v
    return spec


def test_shipped_specs_load_unchanged():
    for p in sorted(OBJECTS_DIR.glob("*.yaml")):
        s = load_object_spec(p)
        assert s.mesh == str(p.with_suffix(".obj")) and len(s.tasks) == 2
        assert all(math.isclose(np.linalg.norm(t.approach.axis), 1.0) for t in s.tasks.values())


@pytest.mark.parametrize(
    "changes, says",
    [
        (
            dict(colour=[1, 0, 0]),
            "unknown field 'colour' (allowed: color, mass, mesh, name, tasks)",
        ),
        (dict(tasks__lift__grip=1), "unknown field 'tasks.lift.grip' (allowed: approach, part)"),
        (
            dict(tasks__lift__part__centre=[0, 0, 0]),
            "unknown field 'tasks.lift.part.centre' (allowed: center, size)",
        ),
        (
            dict(tasks__push__approach__angle=10),
            "unknown field 'tasks.push.approach.angle' (allowed: axis, cone_deg)",
        ),
    ],
)
def test_unknown_fields_at_every_level_name_the_allowed_ones(tmp_path, changes, says):
    assert says in _rejects(_objects(tmp_path), _edit(**changes))


@pytest.mark.parametrize(
    "changes, says",
    [
        (dict(tasks=KeyError), "missing field 'tasks'"),
        (dict(tasks={}), "field 'tasks' must map task names"),
        (dict(tasks__lift=None), "field 'tasks.lift' must be a mapping"),
        (dict(tasks__lift__approach=KeyError), "missing field 'tasks.lift.approach'"),
        (dict(tasks__lift__part__size=KeyError), "missing field 'tasks.lift.part.size'"),
        (dict(mesh="nope.obj"), "field 'mesh': file 'nope.obj' not found"),
        (dict(mesh="box.txt"), "field 'mesh' must name a mesh file"),
        (dict(mesh="box.stl"), "field 'mesh': file 'box.stl' not found"),
        (dict(mesh="broken.obj"), "broken.obj: no triangle mesh in the file"),
        (dict(mesh=7), "field 'mesh' must be a non-empty string"),
        (dict(mass=True), "field 'mass' must be a positive number"),
        (dict(mass=float("nan")), "field 'mass' must be a positive number"),
        (dict(color=[1, 0, 2]), "field 'color' must be 3 numbers in [0, 1]"),
        (
            dict(tasks__lift__part__center=[0, 0, float("inf")]),
            "tasks.lift.part.center must be a list of 3 finite numbers",
        ),
        (
            dict(tasks__push__part__center=[0.3, 0.0, 0.05]),
            "tasks.push.part lies outside the mesh's bounds",
        ),
        (
            dict(tasks__lift__approach__cone_deg=95),
            "tasks.lift.approach.cone_deg must be a number in [0, 90]",
        ),
    ],
)
def test_bad_specs_are_one_line_naming_the_field(tmp_path, changes, says):
    assert says in _rejects(_objects(tmp_path), _edit(**changes))


def test_a_key_given_twice_is_one_line_naming_the_key_and_both_lines(tmp_path):
    # yaml.safe_load keeps the last of two keys: a second mass further down would silently win.
    p = _spec(_objects(tmp_path), GOOD)
    lines = p.read_text().splitlines()
    mass = next(i for i, line in enumerate(lines) if line.startswith("mass:"))
    p.write_text("\n".join(lines + ["mass: 5.0"]) + "\n")
    with pytest.raises(SpecError) as err:
        load_object_spec(p)
    message = str(err.value)
    assert message.startswith(f"{p}: not valid YAML: ") and "\n" not in message, message
    assert f"key 'mass' is given twice (lines {mass + 1} and {len(lines) + 1})" in message


def test_a_part_box_sticking_out_of_the_mesh_still_loads(tmp_path):
    # The shipped mugs' handle boxes reach 5 mm past the handle: only a box that misses the
    # mesh's bounds altogether is refused.
    d = _objects(tmp_path)
    for x in (0.06, 0.055):  # the box (2 cm long in x) wholly, then half, past the mesh's x = 0.05
        s = load_object_spec(_spec(d, _edit(tasks__push__part__center=[x, 0.0, 0.05])))
        push = s.tasks["push"]
        assert (push.part.center, push.part.size) == ([x, 0.0, 0.05], [0.02, 0.06, 0.1])
        assert list(push.approach.axis) == [-1.0, 0.0, 0.0] and push.approach.cone_deg == 30.0
        assert s.tasks["lift"].part.center == [0.0, 0.0, 0.05]
        assert (s.name, s.mesh, s.mass) == ("box", str(d / "box.obj"), 0.2)


def test_an_obj_without_normals_loads_and_renders(tmp_path, monkeypatch):
    from pile_retrieval.diagrams.demo_scene import DemoConfig, build_demo_scene

    monkeypatch.setattr(meshes, "GENERATED_DIR", tmp_path / "normals")

    s = load_object_spec(_spec(_objects(tmp_path), _edit(mesh="bare.obj")))
    V, F = meshes.read_mesh(s.mesh)  # a copy with normals: Drake's renderer needs them
    assert "vn " in Path(s.mesh).read_text() and len(F) == len(BOX_F)
    assert np.allclose(np.sort(V, axis=0), np.sort(np.asarray(BOX_V, float), axis=0))
    assert Path(s.mesh).parent == tmp_path / "normals"
    assert load_object_spec(tmp_path / "spec.yaml").mesh == s.mesh  # the same copy again
    build_demo_scene(s, DemoConfig(grasps=1, grasps_per_pose=1))


# ---------------------------------------------------------------------------------------------
# The fuzzer.

WORDS = [
    "",
    "box",
    "box.obj",
    "bare.obj",
    "broken.obj",
    "nope.obj",
    "box.stl",
    "../box.obj",
    "lift",
    "x" * 300,
    "a\0b",
    "null",
    "1e3",
]
scalars, garbage = fuzz_strategies(WORDS, ["x", "part", "axis", "0"])


def _typed(tp, default):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return _mapping(
            tp,
            {TaskSpec: ("part", "approach"), PartBox: ("center", "size"), Approach: ("axis",)}.get(
                tp, ()
            ),
        )
    if origin is dict:
        return st.dictionaries(
            st.one_of(st.sampled_from(["lift", "push", "pour"]), scalars),
            _value(TaskSpec, None),
            min_size=0,
            max_size=3,
        )
    if origin is list:
        d = list(default or [0.0, 0.0, 0.0])
        item = st.one_of(st.floats(-0.2, 0.2), st.sampled_from([0, 1, -1, 1e9, math.nan]))
        return st.one_of(
            st.lists(item, min_size=len(d), max_size=len(d)), st.lists(item, max_size=5)
        )
    if tp is float:
        return st.one_of(st.floats(-1.0, 100.0), st.sampled_from([0.0, -1.0, math.inf, math.nan]))
    if tp is str:
        return st.sampled_from(WORDS)
    return garbage


def _value(tp, default):
    return st.integers(0, 7).flatmap(lambda k: garbage if k == 0 else _typed(tp, default))


def _mapping(tp, required=()):
    """A mapping for dataclass tp: its `required` fields and about half of the others, fuzzed;
    one time in ten an unknown field."""
    hints = typing.get_type_hints(tp)
    d = tp()
    fields = {f.name: _value(hints[f.name], getattr(d, f.name)) for f in dataclasses.fields(tp)}
    return st.tuples(
        st.fixed_dictionaries(
            {k: v for k, v in fields.items() if k in required},
            optional={k: v for k, v in fields.items() if k not in required},
        ),
        st.integers(0, 9),
        garbage,
    ).map(lambda t: {**t[0], "extra": t[2]} if t[1] == 0 else t[0])


# Mostly the good spec with one or two fields fuzzed (so the deep checks are reached), or a
# whole spec made from the schema.
PATHS = [
    "name",
    "mesh",
    "mass",
    "color",
    "tasks",
    "tasks__lift",
    "tasks__lift__part",
    "tasks__lift__part__center",
    "tasks__lift__part__size",
    "tasks__push__approach",
    "tasks__push__approach__axis",
    "tasks__push__approach__cone_deg",
    "tasks__lift__bogus",
]
TYPES = {
    "name": str,
    "mesh": str,
    "mass": float,
    "color": list[float],
    "tasks": dict[str, TaskSpec],
    "tasks__lift": TaskSpec,
    "tasks__lift__part": PartBox,
    "tasks__lift__part__center": list[float],
    "tasks__lift__part__size": list[float],
    "tasks__push__approach": Approach,
    "tasks__push__approach__axis": list[float],
    "tasks__push__approach__cone_deg": float,
    "tasks__lift__bogus": float,
}
edits = st.lists(st.sampled_from(PATHS), min_size=1, max_size=2, unique=True).flatmap(
    lambda paths: st.fixed_dictionaries(
        {
            p: st.integers(0, 3).flatmap(
                lambda k, p=p: st.just(KeyError) if k == 0 else _value(TYPES[p], None)
            )
            for p in paths
        }
    )
)


def _fuzz_edit(changes: dict) -> dict:
    """GOOD with the changes applied where their path still exists (an earlier change may have
    replaced a mapping on the way)."""
    spec = yaml.safe_load(yaml.safe_dump(GOOD))
    for path, v in changes.items():
        node, keys = spec, path.split("__")
        for k in keys[:-1]:
            node = node.get(k) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            continue
        if v is KeyError:
            node.pop(keys[-1], None)
        else:
            node[keys[-1]] = v
    return spec


valid = st.fixed_dictionaries(
    {},
    optional={
        "mass": st.floats(0.01, 5.0),
        "color": st.lists(st.floats(0, 1), min_size=3, max_size=4),
        "tasks__lift__approach__cone_deg": st.floats(0, 90),
        "tasks__push__approach__axis": st.lists(st.floats(-1, 1), min_size=3, max_size=3),
        "tasks__lift__part__center": st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3),
        "mesh": st.sampled_from(["box.obj", "bare.obj"]),
    },
)
specs = st.one_of(
    edits.map(_fuzz_edit), valid.map(_fuzz_edit), _mapping(ObjectSpec, ("name", "mesh", "tasks"))
)
texts = st.tuples(specs, st.integers(0, 14), st.text(max_size=20)).map(
    lambda t: yaml.safe_dump(t[0]) if t[1] > 1 else (t[2] if t[1] else yaml.safe_dump(t[0])[:30])
)


@pytest.mark.slow
def test_the_spec_loader_loads_or_rejects_in_one_line(monkeypatch):
    seen = Counter()
    with tempfile.TemporaryDirectory() as d:
        monkeypatch.setattr(meshes, "GENERATED_DIR", Path(d) / "normals")
        d = _objects(Path(d))
        p = d / "fuzz.yaml"

        @settings(
            max_examples=250,
            deadline=None,
            database=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        )
        @given(texts)
        def run(text):
            p.write_text(text, errors="surrogatepass")
            try:
                load_object_spec(p)
                seen["loaded"] += 1
            except SpecError as e:
                seen["rejected"] += 1
                m = str(e)
                assert "\n" not in m and "\r" not in m and m.startswith(f"{p}: "), m
                assert any(w in m for w in ("field", "tasks", "YAML", "top level")), m

        run()
    assert seen["loaded"] >= 10 and seen["rejected"] >= 100, seen


obj_token = st.one_of(
    st.integers(-12, 12).map(str),
    st.floats(-0.2, 0.2).map(str),
    st.sampled_from(["1/1/1", "2//2", "-1", "0", "x", "nan", "inf", "1e400"]),
)
obj_line = st.tuples(
    st.sampled_from(["v", "vn", "vt", "f", "#", "o", "", "v\t"]), st.lists(obj_token, max_size=5)
).map(lambda t: " ".join([t[0], *t[1]]))
obj_texts = st.lists(obj_line, max_size=20).map(lambda ls: "\n".join(ls) + "\n")


def test_random_obj_files_load_or_are_one_line(monkeypatch):
    seen = Counter()
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        monkeypatch.setattr(meshes, "GENERATED_DIR", d / "normals")
        spec = _spec(
            d,
            _edit(
                mesh="m.obj",
                tasks__push=KeyError,
                tasks__lift__part={"center": [0, 0, 0], "size": [1, 1, 1]},
            ),
        )

        @settings(max_examples=150, deadline=None, database=None)
        @given(
            st.one_of(
                obj_texts,
                obj_texts.map(
                    lambda t: "\n".join(f"v {x} {y} {z}" for x, y, z in BOX_V) + "\nf 1 2 3\n" + t
                ),
            )
        )
        def run(text):
            (d / "m.obj").write_text(text)
            try:
                load_object_spec(spec)
                seen["loaded"] += 1
            except SpecError as e:
                seen["rejected"] += 1
                assert "\n" not in str(e) and "field 'mesh'" in str(e), str(e)

        run()
    assert seen["loaded"] >= 10 and seen["rejected"] >= 10, seen


def test_an_objects_folder_with_two_specs_of_one_name_is_one_line(tmp_path):
    # Results are keyed by object name: the second would replace the first's figures silently.
    _objects(tmp_path)
    first, second = _spec(tmp_path, GOOD, "a.yaml"), _spec(tmp_path, GOOD, "b.yaml")
    with pytest.raises(SpecError) as e:
        household.load_object_dir(tmp_path)
    assert str(e.value) == (
        f"{second}: field 'name': 'box' names the object of {first} already; names must differ"
    )
    _spec(tmp_path, dict(GOOD, name="box2"), "b.yaml")
    assert [s.name for s in household.load_object_dir(tmp_path)] == ["box", "box2"]
