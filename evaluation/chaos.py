"""A sweep under a chaos test (pile-retrieval chaos): worker processes killed at random while
it runs, then checked.

    Killer            a thread that, every `every` seconds, SIGKILLs one worker process chosen
                      at random among those running an episode (out_dir/running/<pid>.json,
                      written by evaluation.planners.run_one) and logs each kill, with the job
                      the worker ran, to out_dir/kills.jsonl
    check_lines       results.jsonl against the jobs: every job's line there exactly once, none
                      lost, none extra, how many recorded as a worker's death
    quiet_differences the outcomes (success, actions, reason) of episodes run again quietly
                      against the chaotic run's, for episodes whose worker was never killed
    dry_episode       a stand-in for diagrams.episode_run.run_episode without physics (a short
                      sleep, an outcome drawn from the scenario's content and trial), to test the
                      machinery in seconds

Killing a pool worker breaks the pool as a whole: every episode running then is run again, not
only the killed one (evaluation.planners._pool); on Ray only the killed task is.
"""

import hashlib
import json
import os
import random
import signal
import threading
import time
from pathlib import Path

from pile_retrieval.evaluation import planners as ev
from pile_retrieval.evaluation.results_file import RESULT_FIELDS, content_key, read_lines

# How long a dry episode takes, s.
DRY_S = 1.0
# What out_dir/running/<pid>.json and kills.jsonl say of a job (evaluation.planners.job_fields).
JOB_FIELDS = ("scenario_path", "planner", "trial", "overrides")


def dry_episode(scenario, out_dir, trial=None, **_) -> dict:
    """An episode's result without simulating it: after DRY_S seconds, a success and an action
    count drawn from the scenario's content (its seed holds the trial), the same on every run."""
    from pile_retrieval.diagrams.scenario import scenario_yaml

    t0 = time.time()
    time.sleep(DRY_S)
    draw = int(hashlib.sha256(scenario_yaml(scenario).encode()).hexdigest()[:8], 16)
    success = draw % 5 != 0
    return {
        "scenario": scenario.name,
        "planner": scenario.planner.name,
        "seed": scenario.seed,
        "success": success,
        "actions": 1 + draw % 4,
        "reason": "dry: target placed" if success else "dry: out of actions",
        "sim_time_s": 0.0,
        "wall_time_s": round(time.time() - t0, 2),
    }


class Killer(threading.Thread):
    """Every `every` seconds, SIGKILLs a random worker process running an episode of out_dir
    (never this process); stops after `limit` kills if given, or at stop(). `only(job)`, if
    given, chooses which jobs' workers may be killed."""

    def __init__(self, out_dir, every: float, seed: int = 0, limit=None, only=None):
        super().__init__(daemon=True)
        self.out_dir, self.every, self.limit, self.only = Path(out_dir), every, limit, only
        self.rng = random.Random(seed)
        self.kills: list = []
        self._stop_event = threading.Event()

    def stop(self) -> None:
        self._stop_event.set()
        self.join()

    def running(self) -> list:
        """[(pid, the job's fields)] of the worker processes running an episode now."""
        out = []
        for _, row in ev.running_markers(self.out_dir):
            pid = int(row.get("pid", 0))
            if pid and pid != os.getpid() and ev.alive(pid):
                if self.only is None or self.only(row):
                    out.append((pid, row))
        return out

    def run(self) -> None:
        while not self._stop_event.wait(self.every):
            if self.limit is not None and len(self.kills) >= self.limit:
                return
            victims = self.running()
            if not victims:
                continue
            pid, row = self.rng.choice(victims)
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                continue
            kill = {"time": time.time(), "pid": pid, **{k: row[k] for k in JOB_FIELDS}}
            self.kills.append(kill)
            with open(self.out_dir / "kills.jsonl", "a") as f:
                f.write(json.dumps(kill) + "\n")


def killed_jobs(kills: list) -> set:
    """The jobs (evaluation.planners.Job) whose worker a kill hit."""
    return {
        ev.Job(k["scenario_path"], k["planner"], int(k["trial"]), tuple(k["overrides"]))
        for k in kills
    }


def check_lines(jobs: list, results_path) -> dict:
    """results.jsonl against the jobs: {"jobs", "lines" (usable lines), "distinct", "lost"
    (jobs without a line), "extra" (lines of no job), "repeated" (keys on more than one line),
    "worker_errors" (lines recorded as a worker's death), "ok"}."""
    rows = [r for _, r in read_lines(results_path)[0]]
    keys = [content_key(r) for r in rows if all(f in r for f in RESULT_FIELDS)]
    wanted = {ev.job_key(j) for j in jobs}
    counts: dict = {}
    for k in keys:
        counts[k] = counts.get(k, 0) + 1
    lost = wanted - set(counts)
    extra = set(counts) - wanted
    repeated = {k for k, n in counts.items() if n > 1}
    worker_errors = sum(1 for r in rows if str(r.get("error", "")).startswith("worker:"))
    return {
        "jobs": len(jobs),
        "lines": len(keys),
        "distinct": len(counts),
        "lost": sorted(lost, key=str),
        "extra": sorted(extra, key=str),
        "repeated": sorted(repeated, key=str),
        "worker_errors": worker_errors,
        "ok": not lost and not extra and not repeated,
    }


def outcome(r: dict) -> tuple:
    """What a quiet run must repeat: success, actions and reason."""
    return (bool(r.get("success")), r.get("actions"), r.get("reason"))


def quiet_differences(chaotic: list, quiet: list) -> list:
    """[(key, chaotic outcome, quiet outcome)] of the episodes whose outcomes differ."""
    by_key = {content_key(r): r for r in chaotic}
    return [
        (content_key(q), outcome(by_key[content_key(q)]), outcome(q))
        for q in quiet
        if content_key(q) in by_key and outcome(by_key[content_key(q)]) != outcome(q)
    ]
