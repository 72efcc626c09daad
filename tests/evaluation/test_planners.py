"""evaluation/planners.py on fake results (no simulation): resuming skips finished episodes, the
Table II aggregation and regret against the oracle; and scripts/evaluate_planners.py's command
line."""

import json
from pathlib import Path

import pytest

from pile_retrieval.evaluation import planners as ev

ROOT = Path(__file__).resolve().parents[2]
SINGLE = str(ROOT / "models" / "scenarios" / "single_visible.yaml")


def _cli():
    import importlib

    mod = importlib.import_module("pile_retrieval.cli.evaluate_planners")
    return mod.main


def _r(scen, planner, trial, actions, success=True, **kw):
    return dict(scenario=scen, planner=planner, trial=trial, actions=actions, success=success, **kw)


def test_aggregate_means_success_and_regret():
    res = [
        _r("hl", "nbo", 0, 3),
        _r("hl", "nbo", 1, 2),
        _r("hl", "nbo", 2, 9, success=False),
        _r("hl", "oracle", 0, 2),
        _r("hl", "oracle", 1, 2),
        _r("hl", "oracle", 2, 3),
        _r("hl", "baseline", 0, 5),
        _r("hl", "baseline", 1, 6),
        _r("hl", "baseline", 2, 4),
    ]
    agg = ev.aggregate(res)
    nbo = agg[("hl", "nbo")]
    assert nbo["n"] == 3 and nbo["successes"] == 2
    assert nbo["success_rate"] == pytest.approx(2 / 3)
    assert nbo["actions_mean"] == pytest.approx(2.5) and nbo["actions_std"] == pytest.approx(0.5)
    # Regret on the trials both succeeded in: (3 - 2) and (2 - 2).
    assert nbo["regret_mean"] == pytest.approx(0.5) and nbo["regret_n"] == 2
    base = agg[("hl", "baseline")]
    assert base["actions_mean"] == pytest.approx(5.0)
    assert base["regret_mean"] == pytest.approx((3 + 4 + 1) / 3)
    assert agg[("hl", "oracle")]["regret_mean"] == pytest.approx(0.0)


def test_table_has_table_ii_layout():
    res = [
        _r("four_square", p, k, a)
        for p, a in (("nbo", 4), ("baseline", 5), ("oracle", 4))
        for k in range(2)
    ]
    md = ev.table_markdown(ev.aggregate(res), ["four_square"], ["nbo", "baseline", "oracle"])
    lines = md.splitlines()
    # Paper order of the columns: Baseline, NBO, then the oracle.
    assert "| Scenario | Baseline | NBO | Oracle |" in lines
    assert "| four_square | 5.0 ± 0.0 | 4.0 ± 0.0 | 4.0 ± 0.0 |" in lines
    assert "| four_square | 2/2 | 2/2 | 2/2 |" in lines
    assert any(
        line.startswith("| four_square | 1.00 ± 0.00 (n=2) | 0.00 ± 0.00 (n=2)") for line in lines
    )
    assert "NBO mean regret over the scenarios: 0.00 actions" in md


def test_load_results_last_line_wins_and_truncated_line_ignored(tmp_path):
    p = tmp_path / "results.jsonl"
    p.write_text(
        json.dumps(_r("s", "nbo", 0, 3, error="boom"))
        + "\n"
        + json.dumps(_r("s", "nbo", 0, 2))
        + "\n"
        + '{"scenario": "s", "plan'
    )
    res = ev.load_results(p)
    assert len(res) == 1 and res[0]["actions"] == 2
    assert ev.done_keys(res) == {("s", "nbo", 0, None)}
    assert ev.done_keys([_r("s", "nbo", 1, None, error="x")]) == set()


def test_parse_trials():
    assert ev.parse_trials("3") == [0, 1, 2]
    assert ev.parse_trials("100-102") == [100, 101, 102]
    assert ev.parse_trials("0-1,100-101") == [0, 1, 100, 101]
    for bad in ("-3", "1.5", "5-2", "x"):
        with pytest.raises(ValueError):
            ev.parse_trials(bad)


def test_resume_skips_finished_episodes(tmp_path, monkeypatch):
    calls = []

    def fake_run_one(job, out_dir, record=False, figures=False):
        calls.append((job.planner, job.trial))
        return _r(
            "single_visible",
            job.planner,
            job.trial,
            1 if job.planner != "baseline" else 2,
            scenario_path=job.scenario_path,
        )

    monkeypatch.setattr(ev, "run_one", fake_run_one)
    out = tmp_path / "eval"
    out.mkdir()
    # One episode finished before, one errored (it runs again).
    (out / "results.jsonl").write_text(
        json.dumps(_r("single_visible", "nbo", 0, 1))
        + "\n"
        + json.dumps(_r("single_visible", "nbo", 1, None, success=False, error="x"))
        + "\n"
    )
    args = [
        "--scenarios",
        SINGLE,
        "--planners",
        "nbo,baseline",
        "--trials",
        "2",
        "--out",
        str(out),
        "--workers",
        "0",
    ]
    main = _cli()
    assert main(args) == 0
    assert sorted(calls) == [("baseline", 0), ("baseline", 1), ("nbo", 1)]
    calls.clear()
    assert main(args) == 0  # everything is done now
    assert calls == []
    table = (out / "table.md").read_text()
    assert "| single_visible | 2.0 ± 0.0 | 1.0 ± 0.0 |" in table
    assert (out / "actions.png").stat().st_size > 0


@pytest.mark.parametrize(
    "args,words",
    [
        (["--planners", "nbo,magic"], "magic"),
        (["--trials", "-3"], "--trials"),
        (["--set", "supervisor.max_actionz=3"], "max_actionz"),
    ],
)
def test_bad_input_one_line_exit_2(tmp_path, capsys, args, words):
    assert _cli()(["--scenarios", SINGLE, "--out", str(tmp_path)] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and err[0].startswith("error:")


def test_pool_workers_die_with_a_sweep_killed_by_sigkill(tmp_path):
    # A sweep's parent killed with SIGKILL: its pool workers go too (they would otherwise run
    # their episode to its end as orphans and then block forever).
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "parent.py"
    script.write_text(
        "import multiprocessing, os, time\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "from pile_retrieval.evaluation.planners import _die_with_the_parent\n"
        "if __name__ == '__main__':\n"
        "    ctx = multiprocessing.get_context('spawn')\n"
        "    with ProcessPoolExecutor(1, mp_context=ctx, initializer=_die_with_the_parent) as p:\n"
        "        print(p.submit(os.getpid).result(), flush=True)\n"
        "        time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()

    def alive(pid):
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().split(")")[-1].split()[0] != "Z"  # a zombie has ended
        except FileNotFoundError:
            return False

    deadline = time.time() + 10
    while alive(worker) and time.time() < deadline:
        time.sleep(0.1)
    assert not alive(worker)


def _dry_sweep(monkeypatch):
    """The sweep command line with the dry episode in this process (no physics)."""
    from pile_retrieval.evaluation import chaos

    monkeypatch.setattr(chaos, "DRY_S", 0.0)
    real, calls = ev.run_one, []

    def run_one(job, out_dir, record=False, figures=False):
        calls.append(job)
        return real(job, out_dir, record, figures, episode=chaos.dry_episode)

    monkeypatch.setattr(ev, "run_one", run_one)
    return calls


def _sweep_args(out, *scenarios, trials="1"):
    return ["--scenarios", *map(str, scenarios), "--planners", "nbo", "--trials", trials] + [
        "--out",
        str(out),
        "--workers",
        "0",
    ]


def test_an_edited_copy_that_keeps_its_name_is_a_new_row(tmp_path, monkeypatch, capsys):
    calls = _dry_sweep(monkeypatch)
    copy = tmp_path / "copy" / "single_visible.yaml"
    copy.parent.mkdir()
    copy.write_text(Path(SINGLE).read_text().replace("mass: 0.12", "mass: 0.13", 1))
    out = tmp_path / "eval"
    assert _cli()(_sweep_args(out, SINGLE)) == 0
    assert _cli()(_sweep_args(out, SINGLE, copy)) == 0
    assert [Path(j.scenario_path) for j in calls] == [Path(SINGLE), copy]  # the copy ran too
    assert "1 already in" in capsys.readouterr().out
    table = (out / "table.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| single_visible @")]
    assert len(rows) == 4  # two versions, in the actions and the success tables
    assert "Note: single_visible (2 versions)" in table


def test_a_result_whose_scenario_changed_runs_again(tmp_path, monkeypatch, capsys):
    calls = _dry_sweep(monkeypatch)
    scen = tmp_path / "single_visible.yaml"
    scen.write_text(Path(SINGLE).read_text())
    out = tmp_path / "eval"
    assert _cli()(_sweep_args(out, scen)) == 0
    scen.write_text(Path(SINGLE).read_text().replace("mass: 0.12", "mass: 0.13", 1))
    capsys.readouterr()
    assert _cli()(_sweep_args(out, scen)) == 0
    assert len(calls) == 2
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "no longer match" in ln]
    assert len(lines) == 1 and ": 1 result(s) no longer match their scenario file" in lines[0]


def test_lines_without_a_hash_still_resume_and_say_so_once(tmp_path, monkeypatch, capsys):
    calls = _dry_sweep(monkeypatch)
    out = tmp_path / "eval"
    out.mkdir()
    (out / "results.jsonl").write_text(
        "".join(json.dumps(_r("single_visible", "nbo", t, 1)) + "\n" for t in (0, 1))
    )
    assert _cli()(_sweep_args(out, SINGLE, trials="3")) == 0
    assert [j.trial for j in calls] == [2]  # the two old lines are finished episodes
    said = [ln for ln in capsys.readouterr().out.splitlines() if "scenario hash" in ln]
    assert len(said) == 1 and "2 finished episode(s) written before results carried" in said[0]
    assert "| single_visible | " in (out / "table.md").read_text()  # one row, not two
