"""evaluation/noise_report.py and `pile-retrieval noise` on hand-made results: the folders per
level, the figures against the level, the report's rows and plot, the command's refusals and its
resume (the episodes and frames faked)."""

import json
from pathlib import Path

import pytest

from pile_retrieval.cli import noise_report as cli
from pile_retrieval.evaluation import noise_report as nr
from pile_retrieval.evaluation import planners as sweeps

SINGLE = str(Path(__file__).resolve().parents[2] / "models" / "scenarios" / "single_visible.yaml")


def _r(scen, planner, actions, success=True):
    return dict(scenario=scen, planner=planner, trial=0, actions=actions, success=success)


def _frame(name, iou, tp, fp, fn, band):
    return dict(
        name=name,
        trial=0,
        mean_iou=iou,
        over=0,
        under=0,
        target_found=True,
        target_visible_fraction=0.5,
        target_wrong=False,
        on_top_tp=tp,
        on_top_fp=fp,
        on_top_fn=fn,
        on_top_precision=None,
        on_top_recall=None,
        on_top_band=band,
        ms_per_frame=100.0,
        cpu_ms_per_frame=100.0,
    )


def _write_level(out, level, results, frames):
    d = nr.level_dir(out, level)
    d.mkdir(parents=True)
    (d / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in results))
    (d / "perception.json").write_text(json.dumps({"scenarios": frames}))


def test_levels_and_their_overrides():
    assert (
        nr.level_dir("o", 0.5) == Path("o/level_0.5") and nr.level_dir("o", 1.0).name == "level_1"
    )
    assert nr.level_overrides("d435", 2.0) == ["camera.noise.preset=d435", "camera.noise.level=2"]
    assert cli.parse_levels("0, 0.5,1,2,1") == [0.0, 0.5, 1.0, 2.0]
    for bad, message in (("0,x", "'x' is not a number"), ("5", "outside [0, 4]")):
        with pytest.raises(ValueError, match=message.replace("[", r"\[")):
            cli.parse_levels(bad)


def test_figures_against_the_level(tmp_path):
    piles = [f"p{i}" for i in range(4)]
    # Level 0: both retrieve every pile, NBO in fewer actions; level 2: the baseline fails one.
    _write_level(
        tmp_path,
        0.0,
        [_r(p, "nbo", 2) for p in piles]
        + [_r(p, "baseline", 3) for p in piles]
        + [_r(p, "oracle", 2) for p in piles],
        [_frame("p0", 0.96, 3, 0, 0, [3, 0, 0]), _frame("p1", 0.94, 2, 1, 0, [2, 0, 0])],
    )
    _write_level(
        tmp_path,
        2.0,
        [_r(p, "nbo", 3) for p in piles]
        + [_r(p, "baseline", 4, success=p != "p3") for p in piles]
        + [_r(p, "oracle", 2) for p in piles],
        [_frame("p0", 0.90, 2, 1, 1, [2, 1, 0]), _frame("p1", 0.88, 1, 1, 1, [1, 0, 1])],
    )
    figures = nr.collect(tmp_path, [0.0, 1.0, 2.0])
    assert list(figures) == [0.0, 2.0]  # no folder for level 1: left out
    rows = {r["planner"]: r for r in figures[2.0]["planners"]}
    assert rows["baseline"]["successes"] == 3 and rows["nbo"]["regret"][0] == 1.0
    assert figures[0.0]["paired"]["actions"][0] == -1.0
    p0, p2 = figures[0.0]["perception"], figures[2.0]["perception"]
    assert p0["iou"][0] == pytest.approx(0.95) and p2["iou"][0] == pytest.approx(0.89)
    # Strict precision 5/6 at level 0; with the small overlaps don't-care, 5/5.
    assert p0["precision"][0] == pytest.approx(5 / 6) and p0["precision_band"][0] == 1.0
    assert p2["recall"][0] == pytest.approx(3 / 5) and p2["recall_band"][0] == pytest.approx(3 / 4)
    text = nr.markdown(figures, "d435")
    assert "| 2 | baseline | 4 | 3/4 |" in text and "| 0 | nbo | 4 | 4/4 |" in text
    assert "- level 0: -1.00 [-1.00, -1.00] (n=4)" in text
    assert "| 0 | 2 | 0.950 [" in text
    assert nr.plot(figures, tmp_path / "noise.png") == nr.PLANNER_PANELS + nr.PERCEPTION_PANELS
    assert (tmp_path / "noise.png").stat().st_size > 10_000
    # `--what perception`: only the perception panels, no empty planner axes
    perception_only = {lv: {**f, "planners": []} for lv, f in figures.items()}
    assert nr.plot(perception_only, tmp_path / "p.png") == nr.PERCEPTION_PANELS


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--levels", "0,7"], "--levels: 7 is outside [0, 4]"),
        (["--what", "planners,dance"], "--what: dance given; allowed: planners, perception"),
        (["--set", "camera.noise.level=3"], "--set camera.noise.level: set by --preset"),
        (["--trials", "x"], "--trials: 'x' is not a count"),
        (["--set", "camera.noise.lateral_std_px=-1"], "camera.noise.lateral_std_px"),
    ],
)
def test_bad_input_is_one_line_before_anything_runs(tmp_path, capsys, argv, message):
    out = tmp_path / "noise"
    assert cli.main(["--scenarios", SINGLE, "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_each_level_runs_in_its_folder_and_resumes(tmp_path, monkeypatch):
    episodes, frames = [], []

    def fake_run_one(job, out_dir, record=False, figures=False):
        episodes.append((Path(out_dir).name, job.planner, job.overrides[-1]))
        return _r("single_visible", job.planner, 1) | {"scenario_path": job.scenario_path}

    def fake_frame(scenario, name, trial, settle_time=None):
        frames.append(scenario.camera.noise.level)
        return _frame(name, 0.95, 1, 0, 0, [1, 0, 0]) | {"trial": trial}, None, None

    monkeypatch.setattr(sweeps, "run_one", fake_run_one)
    monkeypatch.setattr("pile_retrieval.evaluation.perception.evaluate_frame", fake_frame)
    argv = ["--scenarios", SINGLE, "--planners", "nbo,oracle", "--levels", "0,2"]
    argv += ["--out", str(tmp_path), "--workers", "0"]
    assert cli.main(argv) == 0
    assert episodes == [
        ("level_0", "nbo", "camera.noise.level=0"),
        ("level_0", "oracle", "camera.noise.level=0"),
        ("level_2", "nbo", "camera.noise.level=2"),
        ("level_2", "oracle", "camera.noise.level=2"),
    ]
    assert frames == [0.0, 2.0]
    assert "| 2 | nbo | 1 | 1/1 |" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "noise.png").exists()
    # Run again: nothing is done twice.
    assert cli.main(argv) == 0
    assert len(episodes) == 4 and len(frames) == 2
