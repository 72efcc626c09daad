"""scripts/eval_registration.py: a tiny run end to end (1 synthetic trial per occlusion level,
one simulator pile, the default config) and its answer to bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "eval_registration.py"


def test_tiny_run_writes_sane_json_and_plot(cli, tmp_path, capsys):
    out = tmp_path / "sub" / "reg.json"
    assert (
        cli.main(
            [
                "--json",
                str(out),
                "--trials",
                "1",
                "--sim-seeds",
                "1",
                "--max-on-top",
                "0",
                "--default-only",
                "--quiet",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "config default" in printed and "done-when checks (mean Chamfer, mm)" in printed
    assert f"wrote {out} and {out.with_suffix('.png')}" in printed
    cases = json.loads(out.read_text())["cases"]
    by_source = {s: [c for c in cases if c["source"] == s] for s in ("synthetic", "simulator")}
    assert len(by_source["synthetic"]) == 5 * 3 and len(by_source["simulator"]) == 3
    assert {c["method"] for c in cases} == {"icp", "tps_rpm", "modified_tps_rpm"}
    assert {c["config"] for c in cases} == {"default"}
    for c in cases:
        assert c["ran"] in ("icp", "tps_rpm", "modified_tps_rpm"), c
        assert 0.0 < c["chamfer_mm"] < 20.0 and 0.0 < c["outline_chamfer_mm"] < 30.0, c
        assert 0.5 < c["footprint_iou"] <= 1.0 and c["ms"] > 0, c
        assert 0.0 <= c["real_occlusion"] < 1.0 and c["rigid_floor_mm"] >= c["tps_floor_mm"] > 0
    sim = by_source["simulator"]
    assert all(c["bags_on_top"] == 0 and c["occlusion"] == 0.0 for c in sim)
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert np.isfinite([c["chamfer_mm"] for c in cases]).all()


@pytest.mark.parametrize(
    "argv, says",
    [
        (["--trials", "-1"], "argument --trials: -1 is negative"),
        (["--sim-seeds", "many"], "argument --sim-seeds: 'many' is not an integer"),
        (["--max-on-top", "5"], "argument --max-on-top: 5 is more than 4"),
        (["--trials", "0", "--no-sim"], "nothing to evaluate"),
        (["--colour", "red"], "unrecognized arguments: --colour red"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(cli, capsys, argv, says):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("eval_registration.py: error: ")
    assert says in err, err


def test_bad_input_from_the_command_line(tmp_path):
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--json", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.splitlines() == [
        f"eval_registration.py: error: argument --json: '{tmp_path}' is a folder; give a file name"
    ]
