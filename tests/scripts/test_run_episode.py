"""scripts/run_episode.py and scripts/evaluate_planners.py as a user runs them: bad input is one
line and exit status 2; a tiny evaluation runs end to end."""

import importlib
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FOUR = str(ROOT / "models" / "scenarios" / "four_square.yaml")


def _module(script: str):
    return importlib.import_module("pile_retrieval.cli." + Path(script).stem)


def _main(script: str):
    return _module(script).main


@pytest.mark.parametrize(
    "args,words",
    [
        (["--scenario", "no/such.yaml"], "cannot read"),
        (["--scenario", FOUR, "--planner", "scripted", "--remove", "green,purple"], "purple"),
        (["--scenario", FOUR, "--planner", "psychic"], "psychic"),
        (["--scenario", FOUR, "--trial", "-3"], "trial"),
        (["--scenario", FOUR, "--set", "station.time_stepp=0.002"], "time_stepp"),
        (
            ["--scenario", FOUR, "--set", "planner.config.bbox_cost=cheap"],
            "planner.config.bbox_cost",
        ),
        (["--scenario", FOUR, "--max-actions", "0"], "supervisor.max_actions"),
    ],
)
def test_run_episode_bad_input_is_one_line_and_exit_2(args, words, capsys, tmp_path):
    assert _main("run_episode.py")(args + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error:") and words in err


def test_a_scenario_that_is_not_utf8_is_one_line(capsys, tmp_path):
    latin1 = tmp_path / "latin1.yaml"
    latin1.write_bytes(("# caf\u00e9\n" + Path(FOUR).read_text()).encode("latin-1"))
    assert _main("run_episode.py")(["--scenario", str(latin1), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err == f"error: {latin1}: not UTF-8 text (byte 0xe9 at offset 5); save the scenario "
        "as UTF-8"
    ), err


def test_remove_names_stay_names():
    # A bag may be named off or 007: --remove passes them quoted, not as YAML's false and 7.
    args = _module("run_episode.py").parse_args(
        ["--scenario", FOUR, "--out", "x", "--remove", "off, 007"]
    )
    assert _module("run_episode.py").overrides_of(args) == ['planner.remove=["off", "007"]']


@pytest.mark.slow
def test_evaluate_planners_runs_a_tiny_sweep(tmp_path, capsys):
    single = str(ROOT / "models" / "scenarios" / "single_visible.yaml")
    assert (
        _main("evaluate_planners.py")(
            [
                "--scenarios",
                single,
                "--planners",
                "scripted",
                "--trials",
                "1",
                "--out",
                str(tmp_path),
                "--workers",
                "0",
            ]
        )
        == 0
    )
    (line,) = (tmp_path / "results.jsonl").read_text().splitlines()
    r = json.loads(line)
    assert r["success"] and r["actions"] == 1 and r["trial"] == 0 and not r.get("error")
    assert "| single_visible | 1.0 ± 0.0 |" in (tmp_path / "table.md").read_text()
