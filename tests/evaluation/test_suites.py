"""evaluation/suites.py: benchmarks/v1.yaml loads with disjoint splits; the content hash follows
every pile's file and every generator parameter, and not the suite file's comments; a bad
field is one line naming the file and the field."""

import shutil
from pathlib import Path

import pytest

from pile_retrieval.evaluation import pile_layouts, suites

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "models" / "scenarios"


def _suite(tmp_path, text: str, name="s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return suites.load_suite(path, cache_dir=tmp_path / "cache")


GENERATED = """name: tiny
test:
  generated:
    - {{name: rnd, layout: random, seed: {seed}, count: 2, bags: {bags}, trials: "0"}}
"""


def test_v1_loads_with_disjoint_splits_of_the_stated_size(tmp_path):
    suite = suites.load_suite("v1", cache_dir=tmp_path)
    assert suite.name == "v1" and suite.path == ROOT / "benchmarks" / "v1.yaml"
    pairs = {
        split: {(p.text, t) for p in suite.piles(split) for t in p.trials}
        for split in suites.SPLITS
    }
    assert not pairs["dev"] & pairs["test"]
    # 100 random piles at trial 0, 7 Table II scenarios x 10 trials, 6 task piles x 3 trials
    assert len(pairs["test"]) == 100 + 70 + 18
    assert len(pairs["dev"]) == 20 + 70 + 18
    table2 = [p for p in suite.piles("test") if p.path is not None and "mug" not in p.stem]
    assert len(table2) == 7 and all(p.trials == tuple(range(100, 110)) for p in table2)
    tasked = [p for p in suite.piles("test") if p.path is not None and "mug" in p.stem]
    assert len(tasked) == 6 and all(p.depends for p in tasked)  # their object specs, meshes


def test_generated_piles_are_the_files_make_piles_writes(tmp_path):
    suite = _suite(tmp_path, GENERATED.format(seed=4409, bags="[6, 12]"))
    listed = suite.scenarios("test")
    assert [(p.name, t) for p, t in listed] == [("pile_000.yaml", 0), ("pile_001.yaml", 0)]
    assert listed[0][0] == tmp_path / "cache" / "tiny" / "rnd" / "pile_000.yaml"
    raw, header = pile_layouts.pile_file(4409, 1, suites._pile_spec(suites.GeneratedPiles()))
    assert listed[1][0].read_text() == pile_layouts.pile_text(raw, header)
    assert (listed[0][0].parent / "piles.json").is_file()
    assert "name: pile_4409_001" in listed[1][0].read_text()


def test_the_hash_changes_with_a_generator_parameter_not_with_a_comment(tmp_path):
    h = _suite(tmp_path, GENERATED.format(seed=5, bags="[6, 12]")).content_hash()
    assert len(h) == 64
    commented = "# a comment\n" + GENERATED.format(seed=5, bags="[6,   12]")
    assert _suite(tmp_path, commented).content_hash() == h
    assert _suite(tmp_path, GENERATED.format(seed=6, bags="[6, 12]")).content_hash() != h
    assert _suite(tmp_path, GENERATED.format(seed=5, bags="[6, 11]")).content_hash() != h
    count3 = GENERATED.format(seed=5, bags="[6, 12]").replace("count: 2", "count: 3")
    assert _suite(tmp_path, count3).content_hash() != h


def test_the_hash_changes_when_a_committed_pile_changes(tmp_path):
    shutil.copy(SCENARIOS / "single_visible.yaml", tmp_path / "one.yaml")
    text = "name: tiny\ntest:\n  scenarios:\n    - {files: [one.yaml], trials: 0}\n"
    h = _suite(tmp_path, text).content_hash()
    assert _suite(tmp_path, text).content_hash() == h
    pile = tmp_path / "one.yaml"
    pile.write_text(pile.read_text().replace("mass: 0.12", "mass: 0.13", 1))
    assert _suite(tmp_path, text).content_hash() != h
    assert _suite(tmp_path, text.replace("trials: 0", "trials: 1")).content_hash() != h


@pytest.mark.parametrize(
    "text, message",
    [
        ("name: x\ntest: {generatd: []}\n", "field 'test.generatd'; allowed fields: generated, "),
        (
            "name: x\ntest:\n  generated: [{layout: heap}]\n",
            "field 'test.generated[0].layout' is 'heap'; allowed values: random, rows, ",
        ),
        (
            "name: x\ndev:\n  generated: [{bags: [9, 3]}]\n",
            "field 'dev.generated[0].bags' is [9, 3]; allowed: [LO, HI] of bag counts",
        ),
        (
            "name: x\ntest:\n  scenarios: [{files: [a.yaml], trials: 3-1}]\n",
            "field 'test.scenarios[0].trials' '3-1' holds no trial",
        ),
        ("name: x\ntest: {generated: [{count: ten}]}\n", "field 'test.generated[0].count' must"),
        (  # sides no scenario file may hold (the check make_piles makes)
            "name: x\ntest:\n  generated: [{length: [0.6, 0.7]}]\n",
            "field 'test.generated[0].length' is",
        ),
        (
            "name: x\ntest:\n  scenarios: [{files: [nowhere.yaml]}]\n",
            "field 'test.scenarios[0].files[0]' is 'nowhere.yaml': cannot read",
        ),
    ],
)
def test_a_bad_field_is_one_line_naming_file_and_field(tmp_path, text, message):
    with pytest.raises(suites.SuiteError) as e:
        _suite(tmp_path, text).piles("test")
    line = str(e.value)
    assert "\n" not in line and line.startswith(str(tmp_path / "s.yaml") + ": ")
    assert message in line


def test_a_pile_and_trial_in_both_splits_is_refused(tmp_path):
    shutil.copy(SCENARIOS / "single_visible.yaml", tmp_path / "one.yaml")
    text = (
        "name: x\ndev: {scenarios: [{files: [one.yaml], trials: 0-2}]}\n"
        "test: {scenarios: [{files: [one.yaml], trials: 2-4}]}\n"
    )
    with pytest.raises(suites.SuiteError, match="trial 2 is in both dev and test"):
        _suite(tmp_path, text)
    _suite(tmp_path, text.replace("2-4", "3-4"))


def test_jobs_pair_every_pile_trial_with_every_planner(tmp_path):
    shutil.copy(SCENARIOS / "single_visible.yaml", tmp_path / "one.yaml")
    suite = _suite(tmp_path, "name: x\ntest: {scenarios: [{files: [one.yaml], trials: 0-1}]}\n")
    jobs = suite.jobs("test", ["nbo", "random"])
    assert [(Path(j.scenario_path).name, j.planner, j.trial) for j in jobs] == [
        ("one.yaml", "nbo", 0),
        ("one.yaml", "random", 0),
        ("one.yaml", "nbo", 1),
        ("one.yaml", "random", 1),
    ]
    assert suites.split_scenarios(tmp_path / "s.yaml", "dev", tmp_path) == []
