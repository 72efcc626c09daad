"""scripts/evaluate_grasp_metric.py end to end on a tiny configuration (one object, one split,
a few grasps and candidates), and its one-line errors on bad input."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from pile_retrieval.models.household import OBJECTS_DIR

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "evaluate_grasp_metric.py"


def tiny_args(tmp_path, *extra):
    return [
        "--objects",
        str(OBJECTS_DIR),
        "--out",
        str(tmp_path / "out"),
        "--cache",
        str(tmp_path / "cache"),
        "--only",
        "mug_a",
        "--splits",
        "1",
        "--grasps",
        "6",
        "--demos",
        "3",
        "--candidates",
        "3",
        "--antipodal-scenes",
        "1",
        "--antipodal-candidates",
        "3",
        "--workers",
        "1",
        "--quiet",
        *extra,
    ]


@pytest.mark.slow
def test_tiny_run_writes_sane_results(cli, tmp_path, capsys):
    assert cli.main(tiny_args(tmp_path)) == 0
    printed = capsys.readouterr().out
    assert "m_suit p_correct mean" in printed and "random baseline p_correct mean" in printed
    out = tmp_path / "out"
    for name in ("tables.md", "results.json", "p_correct.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0
    res = json.loads((out / "results.json").read_text())
    metric = [r for r in res["rows"] if r["scorer"] == "metric"]
    rnd = [r for r in res["rows"] if r["scorer"] == "random"]
    # 2 tasks x 2 normalisations x 3 subsets x 2 symmetry settings, and one random row per task
    assert len(metric) == 24 and len(rnd) == 2
    for r in metric + rnd:
        for key in ("p_correct", "c_correct"):
            assert all(0.0 <= v <= 100.0 for v in r[key].values())
        assert all(0.0 <= v <= 1.0 for v in r["map"].values())
    # the random baseline's c_correct is measured: with 3 candidates it is a multiple of 100/3
    for r in rnd:
        c = r["c_correct"]["m_suit"]
        assert math.isclose(c * 3 / 100, round(c * 3 / 100), abs_tol=1e-9)
    assert res["timing"]["unscorable grasps"] == 0 and res["timing"]["total, s"] > 0
    assert len(res["antipodal"]) == 2 and res["config"]["n_demos"] == 3
    assert "Table 4.5" in (out / "tables.md").read_text()
    # a rerun takes every registration from the cache
    assert cli.main(tiny_args(tmp_path)) == 0
    res2 = json.loads((out / "results.json").read_text())
    assert res2["timing"]["registrations computed (not cached)"] == 0
    assert res2["rows"] == res["rows"]


@pytest.mark.parametrize(
    "extra, message",
    [
        (
            ["--set", "voxel_size=0.01"],
            "--set: field 'metric.voxel_size' is not a MetricParams field",
        ),
        (["--set", "dreg_k=three"], "--set: field 'metric.dreg_k' is 'three'; allowed: an integer"),
        (
            ["--set", "registration.preprocess.voxel=-1"],
            "--set: field 'metric.registration.preprocess.voxel' is -1.0",
        ),
        (["--demos", "1"], "--demos: field 'n_demos' is 1"),
        (["--grasps", "5"], "--grasps: field 'demo.grasps' is 5"),
        (["--only", "cup"], "--only: field 'only' is 'cup'"),
    ],
)
def test_bad_input_is_one_line_and_status_2(cli, tmp_path, capsys, extra, message):
    assert cli.main(tiny_args(tmp_path, *extra)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


def test_missing_objects_directory_exits_2_with_one_line(tmp_path):
    for args, message in (
        (
            ["--objects", str(tmp_path / "nope"), "--out", str(tmp_path / "out")],
            "objects directory not found",
        ),
        (
            ["--objects", str(OBJECTS_DIR), "--out", str(tmp_path / "out"), "--splits", "x"],
            "argument --splits: invalid int value",
        ),
    ):
        r = subprocess.run(
            [sys.executable, str(SCRIPT), *args],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            timeout=120,
        )
        assert r.returncode == 2
        assert r.stderr.count("\n") == 1 and message in r.stderr, r.stderr
