"""scripts/bench_grasp_metric.py on a tiny case (3 demonstrations, 4 candidates), the extension
point for more timed rows, and its one-line errors on bad input."""

from pathlib import Path

import pytest

from pile_retrieval.evaluation import grasp_metric_bench as gb

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "bench_grasp_metric.py"


@pytest.mark.slow
def test_tiny_bench_prints_both_paths_and_their_agreement(cli, tmp_path, capsys):
    args = [
        "--case",
        "mug_a:pour",
        "--demos",
        "3",
        "--candidates",
        "4",
        "--repeats",
        "1",
        "--cache",
        str(tmp_path / "cache"),
    ]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| mug_a/pour")]
    assert len(rows) == 2 and rows[0].startswith("| mug_a/pour | 3 x 4 |")
    assert "shared vs shared, seed + 1" in rows[1]
    assert "mug_a/pour (shot 3" in out and "the 2 s target" in out


def test_extra_steps_are_timed_rows():
    import time

    calls = []

    def step():  # 20 ms asleep: wall time, next to no CPU time
        calls.append(1)
        time.sleep(0.02)
        return len(calls)

    row, out = gb.timed_row("perceive-plan step with ranking", step, 3)
    assert (row.runs, len(calls), out) == (3, 3, 3)
    assert 0.02 <= row.wall_s < 0.5 and 0.0 <= row.wall_sd < 0.5
    assert 0.0 <= row.cpu_s < row.wall_s
    lines = gb.table_lines([], [row])
    assert lines[-1].startswith("| perceive-plan step with ranking |")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--demos", "1"], "argument --demos: must be an integer >= 2, got '1'"),
        (["--repeats", "0"], "argument --repeats: must be an integer >= 1, got '0'"),
        (["--ransac-runs", "0"], "--ransac-runs: field 'rank.ransac_runs' is 0"),
        (["--case", "mug_a"], "argument --case: 'mug_a' is not OBJECT:TASK"),
        (["--case", "cup:pour"], "--case: field 'cases' is 'cup:pour'"),
        (["--case", "mug_a:drink"], "unknown task 'drink' (allowed: handover, pour)"),
        (["--objects", "/nonexistent"], "objects directory not found"),
    ],
)
def test_bad_input_is_one_line_and_status_2(cli, tmp_path, capsys, args, message):
    try:
        code = cli.main(args + ["--cache", str(tmp_path / "cache")])
    except SystemExit as e:  # argparse's own errors
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "cache").exists()
