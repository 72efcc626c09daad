"""scripts/eval_perception.py: one scenario, one trial into a JSON file and a summary plot; bad
input is one line on stderr and exit status 2."""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "eval_perception.py"


def test_one_scenario_one_trial_writes_the_json(cli, tmp_path, capsys):
    out = tmp_path / "runs" / "perception.json"
    plot = tmp_path / "plots" / "summary.png"
    rc = cli.main(
        [
            "--scenarios",
            str(ROOT / "models/scenarios/twin_touching.yaml"),
            "--trials",
            "1",
            "--json",
            str(out),
            "--plot",
            str(plot),
            "--quiet",
        ]
    )
    assert rc == 0
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(out.read_text())
    (row,) = data["scenarios"]
    assert (row["name"], row["trial"]) == ("twin_touching", 0)
    assert row["mean_iou"] >= 0.9 and row["target_found"] and row["regions"] == 3
    assert row["true_on_top"] == [["blue_b", "blue_a"]]
    assert set(row["bag_iou"]) == {"red", "blue_a", "blue_b"}
    summary = data["summary"]
    assert summary["frames"] == 1 and set(summary["per_scenario"]) == {"twin_touching"}
    # The wall-time criterion depends on the machine's load, so it is reported, not asserted here.
    done_when = {k: v for k, v in summary["done_when"].items() if not k.startswith("ms_per_frame")}
    assert set(done_when) == {
        "mean_iou>=0.90",
        "target_found_whenever_20pct_visible",
        "on_top_precision>=0.90",
        "on_top_recall>=0.90",
    }
    assert all(done_when.values()), done_when
    printed = capsys.readouterr().out
    assert "\nALL: frames 1," in printed and f"wrote {out}" in printed
    assert f"wrote {plot}" in printed


def test_overrides_name_a_segmenter_field_or_a_scenario_path(cli):
    assert cli.overrides_of(["depth_step_min=10", "station.bag.cells=4"]) == [
        "perception.depth_step_min=10",
        "station.bag.cells=4",
    ]


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--scenarios", "no/such.yaml"], "cannot read the scenario file"),
        (["--scenarios", "models/scenarios/fan.yaml", "--set", "bogus_field=1"], "bogus_field"),
        (
            ["--scenarios", "models/scenarios/fan.yaml", "--set", "depth_step_min=-1"],
            "perception.depth_step_min",
        ),
        (["--scenarios", "models/scenarios/fan.yaml", "--trials", "0"], "--trials"),
        (["--scenarios", "models/scenarios/fan.yaml", "--settle", "soon"], "--settle"),
        ([], "--scenarios"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(cli, capsys, monkeypatch, argv, says):
    monkeypatch.chdir(ROOT)
    try:
        rc = cli.main(argv + ["--quiet"])
    except SystemExit as e:  # argparse's own checks
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("error: ") and err.count("\n") == 1 and says in err
