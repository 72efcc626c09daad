"""Planner plug-ins named on the command lines (pile-retrieval run --planner, sweep --planners):
a file is relative to the working directory, a bad name is one line, exit status 2, no
traceback, naming the field, and a sweep's episode folders take any name."""

import importlib
import json
from pathlib import Path

import pytest

from pile_retrieval.diagrams.plugins import file_part
from pile_retrieval.evaluation.planners import episode_dir, title

ROOT = Path(__file__).resolve().parents[2]
FOUR = str(ROOT / "models" / "scenarios" / "four_square.yaml")


def _cli(name: str):
    return importlib.import_module(f"pile_retrieval.cli.{name}")


def test_run_takes_a_planner_file_relative_to_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = _cli("run_episode").parse_args(
        ["--scenario", FOUR, "--out", "x", "--planner", "mine/greedy.py:Greedy"]
    )
    assert _cli("run_episode").overrides_of(args) == [
        f"planner.name={json.dumps(str(tmp_path / 'mine' / 'greedy.py') + ':Greedy')}"
    ]


@pytest.mark.parametrize(
    "cli, option",
    [
        ("run_episode", ["--scenario", FOUR, "--planner"]),
        ("evaluate_planners", ["--scenarios", FOUR, "--planners"]),
    ],
)
def test_a_bad_planner_name_is_one_line_and_exit_2(cli, option, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for name, words in (
        ("mine.py:Mine", ["no file", str(tmp_path / "mine.py")]),
        ("psychic", ["no entry point", "pile_retrieval.planners"]),
        ("lab_nowhere:Mine", ["no module 'lab_nowhere'"]),
    ):
        planners = name if cli == "run_episode" else f"nbo,{name}"
        assert _cli(cli).main(option + [planners, "--out", str(tmp_path / "out")]) == 2
        captured = capsys.readouterr()
        err = captured.err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("error: "), err
        assert "field 'planner.name'" in err and all(w in err for w in words), err
        assert "Traceback" not in captured.out + captured.err
    assert not (tmp_path / "out" / "results.jsonl").exists()


def test_a_sweeps_episode_folder_and_title_take_a_plugin_name(tmp_path):
    for name in ("/one/greedy_planner.py:Greedy", "my_pkg.greedy:Greedy", "nbo", "a/../b.py:C"):
        path = episode_dir(tmp_path, "pile", name, 3)
        assert path.parent == tmp_path / "episodes" and path.name == f"pile_{file_part(name)}_t3"
    assert title("/one/greedy_planner.py:Greedy") == "greedy_planner.py:Greedy"
    assert (title("nbo"), title("random"), title("my_pkg.greedy:Greedy")) == (
        "NBO",
        "Random",
        "my_pkg.greedy:Greedy",
    )
