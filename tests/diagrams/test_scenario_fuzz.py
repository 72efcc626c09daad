"""Property-based fuzzing of the scenario loader: random YAML built from the real schema (the
Scenario dataclasses), valid values mixed with wrong types, out-of-range numbers, unknown and
missing fields, random strings, nested garbage, broken YAML text and --set overrides. Every
input is loaded or rejected with one ScenarioError line that starts with the file name and
names a field, the --set option, or the YAML / top level; nothing else escapes."""

import dataclasses
import logging
import math
import typing
import warnings
from collections import Counter

import pytest
import yaml
from helpers import fuzz_strategies
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pile_retrieval.diagrams.scenario import BagSpec, Scenario, ScenarioError
from pile_retrieval.diagrams.scenario_loader import load_scenario_text

FILE = "fuzz.yaml"
BASE_BAGS = [
    {
        "name": "red",
        "color": [0.8, 0.1, 0.1],
        "size": [0.14, 0.085, 0.04],
        "mass": 0.15,
        "xyz": [0.6, 0.0, 0.025],
        "rpy_deg": [0, 0, 0],
    },
    {
        "name": "blue",
        "color": [0.1, 0.1, 0.8],
        "size": [0.14, 0.085, 0.04],
        "mass": 0.15,
        "xyz": [0.6, 0.12, 0.025],
        "rpy_deg": [0, 0, 10],
    },
    {
        "name": "green",
        "color": [0.1, 0.7, 0.1],
        "size": [0.14, 0.085, 0.04],
        "mass": 0.15,
        "xyz": [0.6, 0.06, 0.07],
        "rpy_deg": [0, 0, 90],
    },
]
# Strings the schema's fields take (names, choices), beside random text.
WORDS = [
    "",
    "red",
    "blue",
    "green",
    "nbo",
    "baseline",
    "oracle",
    "scripted",
    "lumped",
    "fem",
    "area",
    "removals",
    "lagged",
    "similar",
    "sap",
    "icp",
    "occluder",
    "xy",
    "xyz",
    "a/b",
    "..",
    "é",
    "1e3",
    "null",
    "\n",
    "  ",
]

scalars, garbage = fuzz_strategies(WORDS, ["x", "name", "size", "0"])


def _number(default: float):
    b = abs(default) if default else 1.0
    extremes = [0.0, -1.0, 1e-9, 1e9, 1e300, -1e300, math.inf, -math.inf, math.nan]
    return st.one_of(st.just(default), st.floats(-3 * b, 3 * b), st.sampled_from(extremes))


def typed(tp, default, depth: int = 0):
    """Values of the schema type `tp` (some of them out of range), near its default."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        return st.one_of(st.none(), typed(typing.get_args(tp)[0], default, depth))
    if dataclasses.is_dataclass(tp):
        return some_fields(tp, default, depth + 1)
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        items = list(default or [])
        n = len(items) if items else 3
        item = value(item_tp, items[0] if items else None, depth + 1)
        return st.one_of(st.just(items), st.lists(item, min_size=max(0, n - 1), max_size=n + 1))
    if tp is float:
        return _number(float(default or 0.0))
    if tp is int:
        d = int(default or 0)
        return st.one_of(
            st.just(d),
            st.integers(-3, 3 * abs(d) + 3),
            st.sampled_from([2**31, 2**63, -(2**70), 10**40]),
        )
    if tp is str:
        return st.one_of(st.sampled_from([default or ""] + WORDS), st.text(max_size=10))
    if tp is bool:
        return st.booleans()
    return garbage


def value(tp, default, depth: int = 0):
    """Mostly values of the type, sometimes garbage."""
    if depth > 4:
        return garbage
    return st.integers(0, 7).flatmap(lambda k: garbage if k == 0 else typed(tp, default, depth))


def some_fields(tp, default=None, depth: int = 0, base: dict = None, most: int = 3):
    """A mapping for dataclass `tp`: `base` with up to `most` of its fields set to fuzzed values,
    some removed, and now and then an unknown field."""
    default = default if dataclasses.is_dataclass(default) else tp()
    hints = typing.get_type_hints(tp)
    names = [f.name for f in dataclasses.fields(tp)]

    def build(args):
        chosen, unknown, drop = args
        parts = {n: value(hints[n], getattr(default, n), depth) for n in chosen}
        if unknown:
            parts["bogus_field"] = garbage
        kept = {k: v for k, v in (base or {}).items() if k not in drop}
        return st.fixed_dictionaries(parts).map(lambda vals: {**kept, **vals})

    drop = st.lists(st.sampled_from(sorted(base)), max_size=1) if base else st.just([])
    return st.tuples(
        st.lists(st.sampled_from(names), max_size=most, unique=True),
        st.integers(0, 9).map(lambda k: k == 0),
        st.integers(0, 3).flatmap(lambda k: drop if k == 0 else st.just([])),
    ).flatmap(build)


# Values in plausible ranges, so that the meaning checks (the camera's view of the pile area,
# spawn boxes in each other and in the table, place and drop) get inputs to judge.
def _floats(lo, hi, n):
    return st.lists(st.floats(lo, hi), min_size=n, max_size=n)


plausible_bag = st.fixed_dictionaries(
    {
        "xyz": st.tuples(st.floats(0.3, 0.8), st.floats(-0.3, 0.3), st.floats(-0.02, 0.12)).map(
            list
        ),
        "rpy_deg": st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-180, 180)).map(
            list
        ),
        "size": st.tuples(st.floats(0.05, 0.2), st.floats(0.03, 0.09), st.floats(0.01, 0.06)).map(
            list
        ),
    }
)
plausible_top = st.fixed_dictionaries(
    {},
    optional={
        "camera": st.fixed_dictionaries(
            {},
            optional={
                "position": _floats(-0.5, 1.5, 3),
                "look_at": _floats(-0.5, 1.5, 3),
                "fov_y_deg": st.floats(5, 120),
                "depth_range": _floats(0.0, 3.0, 2),
            },
        ),
        "place": _floats(-0.8, 0.8, 3),
        "drop": _floats(-0.8, 0.8, 3),
    },
)

fuzzed_bag = st.integers(1, 9).flatmap(
    lambda i: some_fields(BagSpec, base=BASE_BAGS[i % 3], most=2 if i < 5 else 0)
)
placed_bag = st.tuples(st.integers(0, 2), plausible_bag).map(lambda t: {**BASE_BAGS[t[0]], **t[1]})


def _pile(bags: list) -> list:
    """The bags, a later 'red' renamed (the target is the first red); two if there are none."""

    def renamed(k, b):
        return (
            dict(b, name=f"red_{k}") if k and isinstance(b, dict) and b.get("name") == "red" else b
        )

    return [renamed(k, b) for k, b in enumerate(bags)] or BASE_BAGS[:2]


bags = st.lists(st.one_of(fuzzed_bag, placed_bag), max_size=3).map(_pile)
fuzzed_top = some_fields(Scenario, base={"name": "fuzz", "target": "red"}, most=3)
top = st.tuples(
    st.one_of(fuzzed_top, plausible_top.map(lambda d: {"name": "fuzz", "target": "red", **d})), bags
).map(lambda t: t[0] if t[0].get("bags") else {**t[0], "bags": t[1]})

PATHS = [
    "seed",
    "target",
    "bag_model",
    "camera.fov_y_deg",
    "camera.position",
    "camera.width",
    "camera.depth_range",
    "bags[0].mass",
    "bags[1].xyz",
    "bags[0].xyz[2]",
    "bags[5].mass",
    "bags.name",
    "name.x",
    "place",
    "drop[1]",
    "station.time_step",
    "station.gripper",
    "planner.name",
    "planner.config.grasp.num_thetas",
    "supervisor.max_actions",
    "x.y[0].z",
    "seed[0]",
    "camera[0]",
    "perturbation.xy_std",
    "",
]
overrides = st.lists(
    st.tuples(
        st.sampled_from(PATHS),
        st.one_of(
            st.sampled_from(
                [
                    "1",
                    "0.5",
                    "-1",
                    "[0.3, -0.45, 0.02]",
                    "nbo",
                    "[",
                    "{a: 1}",
                    "",
                    "1e999",
                    "null",
                    "true",
                ]
            ),
            st.text(max_size=6),
        ),
    ).map(lambda t: f"{t[0]}={t[1]}"),
    max_size=2,
)
overrides = st.integers(0, 3).flatmap(lambda k: overrides if k == 0 else st.just([]))


def text_of(raw, mangle: int, noise: str) -> str:
    text = yaml.safe_dump(raw, sort_keys=False, allow_unicode=True)
    if mangle == 1:
        return text[: len(text) // 2] + noise  # cut off, trailing junk
    if mangle == 2:
        return noise  # anything at all
    if mangle == 3:
        return "- " + text.replace("\n", "\n  ")  # a list at the top level
    return text


cases = st.tuples(top, st.integers(0, 19), st.text(max_size=20), overrides)


def _check(text: str, sets: list, seen: Counter) -> None:
    try:
        with warnings.catch_warnings():  # numpy overflow warnings would be a second line
            warnings.simplefilter("error", RuntimeWarning)
            load_scenario_text(text, FILE, sets)
        seen["loaded"] += 1
    except ScenarioError as e:
        message = str(e)
        seen["rejected"] += 1
        assert "\n" not in message and "\r" not in message, message
        assert message.startswith(f"{FILE}: "), message
        assert any(w in message for w in ("field", "--set", "YAML", "top level")), message


@pytest.mark.slow
def test_the_loader_loads_or_rejects_in_one_line():
    seen = Counter()

    @settings(
        max_examples=250,
        deadline=None,
        database=None,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.data_too_large,
            HealthCheck.filter_too_much,
        ],
    )
    @given(cases)
    def run(case):
        raw, mangle, noise, sets = case
        _check(text_of(raw, mangle, noise), sets, seen)

    logging.disable(logging.WARNING)  # wide-bag warnings
    try:
        run()
    finally:
        logging.disable(logging.NOTSET)
    # The fuzzer reached both ends: files that load, and every kind of rejection.
    assert seen["loaded"] >= 5 and seen["rejected"] >= 100, seen


def test_hand_picked_garbage_is_rejected_in_one_line():
    seen = Counter()
    for text in [
        "bags: [",
        "- 1\n- 2",
        "seed: " + "9" * 5000,
        "a: " + "[" * 2000 + "]" * 2000,
        "x: &a [*a]\n",
        "camera: &c {position: *c}\n",
        "? [1, 2]\n: 3\n",
        "bags:\n  - {name: red, mass: 1" + "0" * 400 + "}\n",
        "\t",
        "%YAML 9.9\n---\n",
    ]:
        _check(text, [], seen)
    assert seen["loaded"] == 0
