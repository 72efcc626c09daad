"""pile-retrieval bench and pile-retrieval leaderboard: a bad suite field, and results of
another suite hash (in the output folder, or among the files ranked), are one line and exit
status 2; a tiny suite (one scenario, one trial) runs end to end with one planner and writes
results lines that carry the suite's hash and a leaderboard."""

import json
import shutil
from pathlib import Path

import pytest

from pile_retrieval.cli import bench, leaderboard

ROOT = Path(__file__).resolve().parents[2]
TINY = "name: tiny\ntest:\n  scenarios:\n    - {files: [single_visible.yaml], trials: 0}\n"


def _tiny(tmp_path) -> Path:
    shutil.copy(ROOT / "models" / "scenarios" / "single_visible.yaml", tmp_path)
    (tmp_path / "tiny.yaml").write_text(TINY)
    return tmp_path / "tiny.yaml"


def _err(capsys) -> list:
    return capsys.readouterr().err.strip().splitlines()


def test_a_bad_suite_field_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\ntest:\n  generated: [{layout: heap}]\n")
    assert bench.main(["--suite", str(bad), "--out", str(tmp_path / "o")]) == 2
    (line,) = _err(capsys)
    assert line.startswith(f"error: {bad}: field 'test.generated[0].layout' is 'heap'; ")
    assert bench.main(["--suite", "v0"]) == 2
    (line,) = _err(capsys)
    assert "v0.yaml: cannot read the suite file" in line and "suites here: v1" in line


def _line(**kw) -> dict:
    return dict(scenario="single_visible", planner="nbo", trial=0, success=True, actions=1, **kw)


def test_results_of_another_suite_in_the_output_folder_are_refused(tmp_path, capsys):
    suite, out = _tiny(tmp_path), tmp_path / "out"
    out.mkdir()
    (out / "results.jsonl").write_text(json.dumps(_line(suite="tiny", suite_hash="f" * 64)))
    argv = ["--suite", str(suite), "--planners", "nbo", "--out", str(out), "--workers", "0"]
    assert bench.main(argv) == 2
    (line,) = _err(capsys)
    assert line.startswith(f"error: {out / 'results.jsonl'}: results of suite tiny hash {'f' * 64}")
    assert line.endswith("; give another --out")


def test_the_leaderboard_refuses_two_suite_hashes(tmp_path, capsys):
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    about = dict(suite="v1", split="test", code_version="x")
    a.write_text(json.dumps(_line(suite_hash="1" * 64, **about)) + "\n")
    b.write_text(json.dumps(_line(suite_hash="2" * 64, **about)) + "\n")
    assert leaderboard.main([str(a), str(b), "--out", str(tmp_path)]) == 2
    (line,) = _err(capsys)
    assert line.startswith(f"error: {b}: ") and "1" * 64 in line and "2" * 64 in line
    assert not (tmp_path / "leaderboard.md").exists()
    assert leaderboard.main([str(a), "--out", str(tmp_path)]) == 0
    assert "| 1 | nbo | 1 | 1/1 (100.0 %) |" in (tmp_path / "leaderboard.md").read_text()


@pytest.mark.slow
def test_a_tiny_suite_runs_end_to_end(tmp_path, capsys):
    from pile_retrieval.evaluation import suites

    suite, out = _tiny(tmp_path), tmp_path / "out"
    argv = ["--suite", str(suite), "--planners", "nbo", "--out", str(out), "--workers", "0"]
    assert bench.main(argv + ["--cache", str(tmp_path / "cache")]) == 0
    (r,) = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert r["suite"] == "tiny" and r["split"] == "test" and r["trial"] == 0
    assert r["suite_hash"] == suites.load_suite(suite).content_hash()
    assert r["code_version"].startswith("0.") and r["planner"] == "nbo"
    md = (out / "leaderboard.md").read_text()
    assert md.startswith("# Leaderboard: suite tiny, split test\n") and r["suite_hash"] in md
    assert f"| 1 | nbo | 1 | {int(r['success'])}/1 " in md and r["code_version"] in md
    assert (out / "leaderboard.png").is_file()
    capsys.readouterr()
    assert bench.main(argv) == 0  # resumed: nothing left to run
    assert "1 episodes, 1 already in" in capsys.readouterr().out
