"""Workers killed at random (evaluation/chaos.py, evaluation/planners.sweep): on the process
pool and on Ray, a worker SIGKILLed mid-episode costs that episode only, which runs again; one
killed every time is recorded with its reason after the retries; every episode ends in
results.jsonl exactly once. The episodes are dry (no physics)."""

from pathlib import Path

import pytest

from pile_retrieval.evaluation import chaos
from pile_retrieval.evaluation import planners as ev

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = [str(ROOT / "models" / "scenarios" / f) for f in ("single_visible.yaml",)]


def _jobs(planners=("nbo", "baseline"), trials=(0, 1)):
    return [ev.Job(s, p, t) for s in SCENARIOS for p in planners for t in trials]


def _quiet(jobs, tmp_path, monkeypatch) -> dict:
    """The outcomes of the jobs run in this process without kills."""
    monkeypatch.setattr(chaos, "DRY_S", 0.0)
    out = tmp_path / "quiet"
    ev.sweep(jobs, out, 0, episode=chaos.dry_episode)
    return {ev.job_key(j): chaos.outcome(r) for j, r in zip(jobs, _lines(jobs, out), strict=True)}


def _lines(jobs, out) -> list:
    by_key = {ev.job_key(j): None for j in jobs}
    for r in ev.load_results(Path(out) / "results.jsonl"):
        by_key[(r["scenario"], r["planner"], r["trial"], r.get("scenario_hash"))] = r
    return [by_key[ev.job_key(j)] for j in jobs]


def _chaotic(jobs, out, executor, killer, retries=ev.RETRIES) -> list:
    killer.start()
    try:
        ev.sweep(jobs, out, 2, executor=executor, episode=chaos.dry_episode, retries=retries)
    finally:
        killer.stop()
    return _lines(jobs, out)


@pytest.mark.slow
@pytest.mark.parametrize(
    "executor, trials",
    [("pool", (0, 1)), ("ray", (0,))],  # one trial on Ray: Ray's start takes most of the time
)
def test_a_worker_killed_costs_its_episode_only(executor, trials, tmp_path, monkeypatch):
    if executor == "ray":
        pytest.importorskip("ray")
    jobs, out = _jobs(trials=trials), tmp_path / "chaos"
    killer = chaos.Killer(out, every=0.5, limit=1)
    results = _chaotic(jobs, out, executor, killer)
    assert len(killer.kills) == 1
    check = chaos.check_lines(jobs, out / "results.jsonl")
    assert check["ok"] and check["lines"] == len(jobs) and check["worker_errors"] == 0
    quiet = _quiet(jobs, tmp_path, monkeypatch)
    assert {ev.job_key(j): chaos.outcome(r) for j, r in zip(jobs, results, strict=True)} == quiet


@pytest.mark.slow
def test_an_episode_whose_worker_always_dies_is_recorded_after_its_retries(tmp_path):
    jobs, out = _jobs(trials=(0,)), tmp_path / "chaos"
    killer = chaos.Killer(out, every=0.2, only=lambda row: row["planner"] == "baseline")
    nbo, baseline = _chaotic(jobs, out, "pool", killer, retries=1)
    assert len(killer.kills) == 2  # the first run and its one retry
    assert baseline["error"].startswith("worker: died 2 time(s): BrokenProcessPool")
    assert baseline["reason"].startswith("error: worker: died 2 time(s)")
    assert not nbo.get("error")  # ended with the broken pool, not charged: it ran again
    assert chaos.check_lines(jobs, out / "results.jsonl")["ok"]


def test_the_chaos_verb_refuses_a_sweep_without_worker_processes(tmp_path, capsys):
    from pile_retrieval.cli import chaos_sweep

    argv = ["--scenarios", *SCENARIOS, "--out", str(tmp_path), "--workers", "0", "--dry"]
    assert chaos_sweep.main(argv) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error: --workers must be >= 1")
