"""Planners over perturbed trials of scenarios: paper 000's Table II.

An episode is a (scenario file, planner, trial) job: the scenario loaded with the sweep's
overrides and the planner's name, perturbed as trial k (diagrams.scenario.perturbed), run by
diagrams.episode_run.run_episode. `sweep` runs jobs in worker processes (pydrake systems are not
thread-parallel) and appends each finished episode to results.jsonl as one line (episode.json's
fields plus "trial", "scenario_path", the overrides and "scenario_hash", the hash of the resolved
scenario), so a killed run loses no finished episode and a restart skips every job already
there. A result is keyed by its content (scenario name, planner, trial, scenario hash): an
edited copy of a scenario that keeps its name is another episode, and a line whose scenario
file changed since runs again; lines written before results carried a hash are matched by
name, planner and trial. Episodes that raised run again; an episode whose worker process died
runs again up to RETRIES times, then is recorded as an error with the reason.

`aggregate`, `table_markdown` and `plot_actions` turn results into the table: actions mean and
std per scenario and planner (successful trials), success rates, regret against the oracle
(actions - the oracle's actions in the same trial).
"""

import functools
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from pile_retrieval.diagrams.plugins import file_part, short_name
from pile_retrieval.evaluation.results_file import (
    append_line,
    content_key,
    damaged_lines,
    load_results,
    write_lines,
)

# The built-in planners; --planners takes a plug-in's name too (diagrams/plugins.py).
PLANNERS = ("nbo", "nbo-task", "baseline", "random", "oracle", "scripted")
# Column titles, in the paper's order first.
TITLES = {
    "baseline": "Baseline",
    "nbo": "NBO",
    "nbo-task": "NBO-task",
    "oracle": "Oracle",
    "random": "Random",
    "scripted": "Scripted",
}


def title(planner: str) -> str:
    """A planner's column title: TITLES, else its name (a file's without its folder)."""
    return TITLES.get(planner, short_name(planner))


@dataclass(frozen=True)
class Job:
    scenario_path: str
    planner: str
    trial: int
    # Scenario overrides of the sweep ("field.path=value"), applied before the planner's name.
    overrides: tuple = field(default_factory=tuple)


def episode_dir(out_dir, scenario_name: str, planner: str, trial: int) -> Path:
    """out_dir/episodes/<scenario>_<planner>_t<trial>, a plug-in's name made a safe part of a
    file name (diagrams.plugins.file_part)."""
    return Path(out_dir) / "episodes" / f"{scenario_name}_{file_part(planner)}_t{trial}"


def content_hash(scenario) -> str:
    """The first 16 hex digits of the SHA-256 of a resolved scenario's YAML
    (diagrams.scenario.scenario_yaml): what an episode runs, every system config included."""
    from pile_retrieval.diagrams.scenario import scenario_yaml

    return hashlib.sha256(scenario_yaml(scenario).encode("utf-8")).hexdigest()[:16]


def scenario_identity(scenario_path: str, overrides: tuple = ()) -> tuple:
    """(name, content hash) of a scenario file loaded with a sweep's overrides (the planner's
    name, which every job sets and its key holds, not applied); raises ScenarioError. Loaded
    once per file state (its modification time and size)."""
    try:
        st = os.stat(scenario_path)
        state: tuple = (st.st_mtime_ns, st.st_size)
    except OSError:
        state = ()  # load_scenario says why
    return _identity(str(scenario_path), tuple(overrides), state)


@functools.lru_cache(maxsize=4096)
def _identity(scenario_path: str, overrides: tuple, state: tuple) -> tuple:
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    s = load_scenario(scenario_path, list(overrides))
    return s.name, content_hash(s)


def run_one(job: Job, out_dir, record: bool = False, figures: bool = False, episode=None) -> dict:
    """Runs one job; returns the episode.json dict plus "trial", "scenario_path", "overrides"
    and "scenario_hash" (scenario_identity). An exception becomes a result with "error" (one
    broken episode must not stop an evaluation). `episode` replaces
    diagrams.episode_run.run_episode (same arguments; a module-level function, as it is sent to
    worker processes). While it runs, out_dir/running/<pid>.json names the job."""
    from pile_retrieval.diagrams.scenario import perturbed
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    global _marker
    t0 = time.time()
    name, digest = Path(job.scenario_path).stem, None
    marker = _mark_running(job, out_dir)
    try:
        name, digest = scenario_identity(str(job.scenario_path), tuple(job.overrides))
        base = load_scenario(  # the name quoted: a path may hold what YAML reads otherwise
            job.scenario_path, list(job.overrides) + [f"planner.name={json.dumps(job.planner)}"]
        )
        if episode is None:
            from pile_retrieval.diagrams.episode_run import run_episode as episode

        s = perturbed(base, job.trial)
        result = episode(
            s,
            out_dir=episode_dir(out_dir, name, job.planner, job.trial),
            record=record,
            figures=figures,
            progress=False,
            verbose=False,
            trial=job.trial,
        )
        result.pop("config", None)  # in the episode's own scenario.yaml; keep results.jsonl lean
    except Exception as e:  # noqa: BLE001 - recorded with its reason, the sweep goes on
        result = {
            "scenario": name,
            "planner": job.planner,
            "success": False,
            "actions": None,
            "reason": f"error: {type(e).__name__}: {e}",
            "error": f"{type(e).__name__}: {e}",
            "wall_time_s": round(time.time() - t0, 2),
        }
    finally:
        marker.unlink(missing_ok=True)
        _marker = None
    result.update(
        trial=int(job.trial), scenario_path=str(job.scenario_path), overrides=list(job.overrides)
    )
    if digest is not None:
        result["scenario_hash"] = digest
    return result


def running_dir(out_dir) -> Path:
    """out_dir/running: one <pid>.json per worker process running an episode, naming its job."""
    return Path(out_dir) / "running"


# This process's marker while it runs an episode (removed on SIGTERM in pool workers).
_marker: Path | None = None


def _mark_running(job: Job, out_dir) -> Path:
    global _marker
    d = running_dir(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{os.getpid()}.json"
    path.write_text(json.dumps({"pid": os.getpid(), "started": time.time(), **job_fields(job)}))
    _marker = path
    return path


def alive(pid: int) -> bool:
    """Whether process `pid` runs (not ended, nor a zombie)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"  # a zombie has ended
    except (OSError, IndexError):
        return False


def running_markers(out_dir) -> list:
    """[(marker path, its row: pid, start and the job's fields)] of out_dir/running, skipping a
    marker being written or removed."""
    out = []
    for path in sorted(running_dir(out_dir).glob("*.json")):
        try:
            out.append((path, json.loads(path.read_text())))
        except (OSError, ValueError):
            continue
    return out


def died_running(out_dir) -> list:
    """[(marker path, job fields)] of the processes that died while running an episode
    (their marker stayed, their pid is gone)."""
    return [
        (path, {k: row.get(k) for k in ("scenario_path", "planner", "trial")})
        for path, row in running_markers(out_dir)
        if not alive(int(row.get("pid", 0)))
    ]


def job_fields(job: Job) -> dict:
    return {
        "scenario_path": str(job.scenario_path),
        "planner": job.planner,
        "trial": int(job.trial),
        "overrides": list(job.overrides),
    }


# ------------------------------------------------------------------------------------------------
# The results file (evaluation/results_file.py reads and writes it).


def key_of(r: dict) -> tuple:
    """(scenario name, planner, trial): how two sweeps' episodes are paired (compare)."""
    return (r["scenario"], r["planner"], int(r["trial"]))


def job_key(job: Job) -> tuple:
    """The content key (results_file.content_key) a job's result carries."""
    name, digest = scenario_identity(str(job.scenario_path), tuple(job.overrides))
    return (name, job.planner, int(job.trial), digest)


def done_keys(results: list) -> set:
    """Content keys of finished episodes (those with an error are run again)."""
    return {content_key(r) for r in results if not r.get("error")}


def append_result(path, result: dict) -> None:
    """One line per episode (results_file.append_line: tail repaired, flushed, fsynced)."""
    append_line(path, result)


def compact_results(path) -> None:
    """Rewrites results.jsonl with one complete line per finished episode (the last one per
    content key), dropping episodes that raised (they run again); atomic. Damaged lines (named
    in load_results' warning) are moved to results.jsonl.damaged as they were."""
    p = Path(path)
    if not p.exists():
        return
    kept = [r for r in load_results(p) if not r.get("error")]
    damaged = damaged_lines(p)
    if damaged:
        with open(p.with_name(p.name + ".damaged"), "ab") as f:
            f.write(b"".join(raw + b"\n" for raw in damaged))
            f.flush()
            os.fsync(f.fileno())
    write_lines(p, kept)


@dataclass
class Resume:
    """What a sweep's results.jsonl holds for its jobs: `todo` (to run), `done` (their
    content key matched), `legacy` (matched by scenario name, planner and trial: a line
    written before results carried a scenario hash) and `stale` (a line of the same scenario
    file, planner and trial whose hash differs: the file changed since; run again)."""

    todo: list
    done: list
    legacy: list
    stale: list

    def notes(self, results_path) -> list:
        """One line per kind of match that a user should know of."""
        out = []
        if self.legacy:
            out.append(
                f"{results_path}: {len(self.legacy)} finished episode(s) written before results "
                "carried a scenario hash are matched by scenario name, planner and trial"
            )
        if self.stale:
            out.append(
                f"{results_path}: {len(self.stale)} result(s) no longer match their scenario "
                "file (its resolved content changed since): run again"
            )
        return out


def resume(jobs: list, out_dir) -> Resume:
    """Sorts the jobs by what out_dir/results.jsonl holds for them (Resume)."""
    results = load_results(Path(out_dir) / "results.jsonl")
    done = done_keys(results)
    by_file: dict = {}
    for r in results:
        if r.get("scenario_hash") and not r.get("error"):
            file_key = (r.get("scenario_path"), r["planner"], int(r["trial"]))
            by_file.setdefault(file_key, set()).add(tuple(r.get("overrides") or ()))
    out = Resume([], [], [], [])
    for j in jobs:
        key = job_key(j)
        if key in done:
            out.done.append(j)
        elif key[:3] + (None,) in done:
            out.legacy.append(j)
        else:
            out.todo.append(j)
            if tuple(j.overrides) in by_file.get((str(j.scenario_path), j.planner, j.trial), ()):
                out.stale.append(j)
    return out


def pending_jobs(jobs: list, out_dir) -> list:
    """The jobs without a finished result in out_dir/results.jsonl (resume(...).todo; each
    job's name and hash come from scenario_identity)."""
    return resume(jobs, out_dir).todo


def job_results(jobs: list, results: list) -> list:
    """The result of each job that has one: the line of its content key, else a line without
    a hash of its name, planner and trial."""
    by_key = {content_key(r): r for r in results}
    out = []
    for j in jobs:
        key = job_key(j)
        r = by_key.get(key) or by_key.get(key[:3] + (None,))
        if r is not None:
            out.append(r)
    return out


def versioned(results: list) -> tuple:
    """(results, notes): results whose scenario name is shared by several scenario hashes get
    the name "<name> @<hash's first 8 digits>" ("@unhashed" for lines without one), so each
    version is its own row; notes holds one line per such name."""
    hashes: dict = {}
    for r in results:
        hashes.setdefault(r["scenario"], set()).add(r.get("scenario_hash"))
    shared = {n: hs for n, hs in hashes.items() if len({h for h in hs if h}) > 1}
    if not shared:
        return results, []
    out = [
        {**r, "scenario": f"{r['scenario']} @{(r.get('scenario_hash') or 'unhashed')[:8]}"}
        if r["scenario"] in shared
        else r
        for r in results
    ]
    files: dict = {}  # (name, hash) -> the scenario files of its lines
    for r in results:
        if r["scenario"] in shared:
            files.setdefault((r["scenario"], r.get("scenario_hash")), set()).add(
                str(r.get("scenario_path") or "?")
            )
    notes = [
        f"{n} ({len(hs)} versions): scenario files of different content share this name, "
        "each version its own row: "
        + "; ".join(
            f"@{(h or 'unhashed')[:8]} {', '.join(sorted(files[(n, h)]))}"
            for h in sorted(hs, key=lambda h: h or "")
        )
        for n, hs in sorted(shared.items(), key=lambda kv: kv[0])
    ]
    return out, notes


EXECUTORS = ("pool", "ray")
# Each episode runs on one core: Open3D's and numpy's thread pools, several per process, spin
# against each other when every core already runs an episode.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
# How many times an episode whose worker process died (SIGKILL, out of memory) is run again
# before it is recorded as an error with the reason.
RETRIES = 2


def _crashed(job: Job, e: BaseException, attempts: int = 1) -> dict:
    """The result of a job whose worker died `attempts` times (it never returned a result)."""
    try:
        name, digest = scenario_identity(str(job.scenario_path), tuple(job.overrides))
    except Exception:  # noqa: BLE001 - the scenario cannot be read: named by its file
        name, digest = Path(job.scenario_path).stem, None
    why = f"worker: died {attempts} time(s): {type(e).__name__}: {e}"
    out = {
        "scenario": name,
        "planner": job.planner,
        "trial": int(job.trial),
        "success": False,
        "actions": None,
        "scenario_path": str(job.scenario_path),
        "overrides": list(job.overrides),
        "reason": f"error: {why}",
        "error": why,
        "attempts": attempts,
    }
    if digest is not None:
        out["scenario_hash"] = digest
    return out


def _die_with_the_parent() -> None:
    """Pool worker initializer: on Linux, the kernel kills the worker when the process that
    started it dies (a sweep killed with SIGKILL would otherwise leave its workers running
    their episodes, then blocked forever)."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))


def _pool_worker() -> None:
    """Pool worker initializer: dies with the parent (_die_with_the_parent), and on SIGTERM
    (a broken pool ending its other workers) removes its running marker first, so that only a
    worker that died otherwise leaves one (the episode charged an attempt)."""
    import signal

    _die_with_the_parent()

    def ended(signum, frame):
        if _marker is not None:
            _marker.unlink(missing_ok=True)
        os._exit(128 + signum)

    signal.signal(signal.SIGTERM, ended)


def _pool(
    todo: list,
    out_dir,
    workers: int,
    record: bool,
    figures: bool,
    episode=None,
    retries: int = RETRIES,
):
    """Results of the jobs, as they finish, from a local process pool. At most `workers` jobs
    are submitted at once. A worker that dies breaks the whole pool (BrokenProcessPool): a new
    pool runs the jobs in flight again with the rest. The job whose worker died (its running
    marker stayed: died_running) is charged an attempt, the others ended with the pool are
    not; a job charged more than `retries` times is recorded as an error with the reason."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    ctx = multiprocessing.get_context("spawn")
    for k, v in WORKER_ENV.items():  # inherited by the spawned workers
        os.environ.setdefault(k, v)
    queue = list(todo)
    attempts: dict = {}  # job -> attempts charged
    while queue:
        lost: list = []
        broken = None
        # No max_tasks_per_child: with it the pool stopped replacing its workers (Python 3.12).
        with ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_pool_worker
        ) as pool:
            running: dict = {}
            while queue or running:
                while queue and len(running) < workers and broken is None:
                    try:  # the pool may have broken since the last result
                        f = pool.submit(run_one, queue[0], str(out_dir), record, figures, episode)
                    except BrokenProcessPool as e:
                        broken = e
                        break
                    running[f] = queue.pop(0)
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in finished:
                    j = running.pop(f)
                    try:
                        yield f.result()
                    except BrokenProcessPool as e:
                        broken = e
                        lost.append(j)
                    except Exception as e:  # noqa: BLE001 - not an episode's own error
                        yield _crashed(j, e)
                if broken is not None:
                    lost += list(running.values())
                    break
        dead = died_running(out_dir)
        for path, _ in dead:
            path.unlink(missing_ok=True)
        died = {(f["scenario_path"], f["planner"], f["trial"]) for _, f in dead}
        hit = [j for j in lost if (str(j.scenario_path), j.planner, int(j.trial)) in died]
        for j in hit or lost:  # none known: every job in flight is charged
            attempts[j] = attempts.get(j, 0) + 1
            if attempts[j] > retries:
                yield _crashed(j, broken or RuntimeError("pool broke"), attempts[j])
        queue = [j for j in lost if attempts.get(j, 0) <= retries] + queue


def _ray(
    todo: list,
    out_dir,
    workers: int,
    record: bool,
    figures: bool,
    address=None,
    episode=None,
    retries: int = RETRIES,
):
    """Results of the jobs, as they finish, from Ray tasks (a local Ray instance with
    `workers` CPUs, or the cluster at `address`); Ray schedules them, and runs a task whose
    worker died again up to `retries` times (its max_retries) before it is recorded as an
    error with the reason."""
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            num_cpus=None if address else workers,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": dict(WORKER_ENV)},
        )
    task = ray.remote(num_cpus=1, max_retries=retries)(run_one)
    refs = {task.remote(j, str(out_dir), record, figures, episode): j for j in todo}
    try:
        pending = list(refs)
        while pending:
            (ref,), pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(ref)
            except Exception as e:  # noqa: BLE001 - a worker died: record it, go on
                yield _crashed(refs[ref], e, retries + 1)
    finally:
        if started:
            ray.shutdown()


def sweep(
    jobs: list,
    out_dir,
    workers: int = 1,
    record: bool = False,
    figures: bool = False,
    on_result=None,
    executor: str = "pool",
    address=None,
    extra: dict | None = None,
    episode=None,
    retries: int = RETRIES,
) -> list:
    """Runs the pending jobs (pending_jobs) in `workers` processes of a local pool (0: in this
    process) or as Ray tasks (executor "ray", optionally on the cluster at `address`),
    appending each result, with the fields of `extra` added, to out_dir/results.jsonl as it
    finishes; calls on_result(result) after each. An episode whose worker died runs again up
    to `retries` times. `episode` replaces the episode function (run_one). Returns the jobs
    that were run."""
    results_path = Path(out_dir) / "results.jsonl"
    compact_results(results_path)
    todo = pending_jobs(jobs, out_dir)
    if not todo:
        return todo
    if executor == "ray":
        results = _ray(todo, out_dir, max(workers, 1), record, figures, address, episode, retries)
    elif workers == 0:
        extra_args = {} if episode is None else {"episode": episode}
        results = (run_one(j, str(out_dir), record, figures, **extra_args) for j in todo)
    else:
        results = _pool(todo, out_dir, workers, record, figures, episode, retries)
    for r in results:
        r.update(extra or {})
        append_result(results_path, r)
        if on_result is not None:
            on_result(r)
    for path, _ in died_running(out_dir):  # markers of workers killed (on Ray, retried there)
        path.unlink(missing_ok=True)
    return todo


# ------------------------------------------------------------------------------------------------
# Aggregation (no simulation: tested on fake results).


def _mean_std(values: list) -> tuple:
    if not values:
        return None, None
    m = sum(values) / len(values)
    return m, math.sqrt(sum((v - m) ** 2 for v in values) / len(values))


def aggregate(results: list) -> dict:
    """{(scenario, planner): {"n", "successes", "success_rate", "actions_mean", "actions_std"
    (over successful trials), "regret_mean", "regret_std", "regret_n" (trials where this planner
    and the oracle both succeeded: actions - oracle actions), "errors"}}."""
    by = {}
    for r in results:
        by.setdefault((r["scenario"], r["planner"]), {})[int(r["trial"])] = r
    out = {}
    for (scen, planner), trials in by.items():
        ok = {t: r for t, r in trials.items() if r.get("success") and r.get("actions") is not None}
        m, s = _mean_std([float(r["actions"]) for r in ok.values()])
        oracle = {
            t: r
            for t, r in by.get((scen, "oracle"), {}).items()
            if r.get("success") and r.get("actions") is not None
        }
        reg = [float(ok[t]["actions"]) - float(oracle[t]["actions"]) for t in ok if t in oracle]
        rm, rs = _mean_std(reg)
        tasked = [r for r in trials.values() if r.get("task")]
        out[(scen, planner)] = {
            "n": len(trials),
            "successes": len(ok),
            "success_rate": len(ok) / len(trials) if trials else 0.0,
            # an object target with a task: trials where it was carried by the task's part
            "task_n": len(tasked),
            "task_grasps": sum(1 for r in tasked if r.get("task_grasp_success")),
            "actions_mean": m,
            "actions_std": s,
            "regret_mean": rm,
            "regret_std": rs,
            "regret_n": len(reg),
            "errors": sum(1 for r in trials.values() if r.get("error")),
        }
    return out


def order(planners) -> list:
    known = [
        p for p in ("baseline", "nbo", "nbo-task", "oracle", "random", "scripted") if p in planners
    ]
    return known + sorted(p for p in planners if p not in known)


def _fmt(m, s, digits=1):
    return "-" if m is None else f"{m:.{digits}f} ± {s:.{digits}f}"


def _rows(agg, scenarios, planners, cell) -> list:
    return [
        f"| {s} | " + " | ".join(cell(agg.get((s, p))) for p in planners) + " |" for s in scenarios
    ]


def table_markdown(agg: dict, scenarios: list = None, planners: list = None) -> str:
    """Table II layout: one row per scenario, one column per planner, mean ± std of actions
    (successful trials), then success rates and regrets against the oracle."""
    scenarios = scenarios or sorted({k[0] for k in agg})
    planners = order(planners or {k[1] for k in agg})
    head = [
        "| Scenario | " + " | ".join(title(p) for p in planners) + " |",
        "|---|" + "---|" * len(planners),
    ]
    n_trials = max((a["n"] for a in agg.values()), default=0)

    def rows(cell) -> list:
        return _rows(agg, scenarios, planners, cell)

    lines = [
        f"Average actions taken for each scenario, across {n_trials} trials per planner "
        "(mean ± std over successful trials)",
        "",
        *head,
    ]
    lines += rows(
        lambda a: "-" if a is None else _fmt(a["actions_mean"], a["actions_std"]),
    )
    lines += ["", "Success rate (target resting at its place)", "", *head]
    lines += rows(
        lambda a: (
            "-"
            if a is None
            else f"{a['successes']}/{a['n']}" + (f" ({a['errors']} errors)" if a["errors"] else "")
        ),
    )
    if any(a.get("task_n") for a in agg.values()):
        lines += [
            "",
            "Task-grasp success (an object target carried by its task's part, judged "
            "by the simulator)",
            "",
            *head,
        ]
        lines += rows(
            lambda a: "-" if a is None or not a["task_n"] else f"{a['task_grasps']}/{a['task_n']}",
        )
    if "oracle" in planners:
        lines += [
            "",
            "Regret: actions - oracle actions in the same trial (mean ± std, trials "
            "where both succeeded)",
            "",
            *head,
        ]
        lines += rows(
            lambda a: (
                "-"
                if a is None or a["regret_mean"] is None
                else f"{_fmt(a['regret_mean'], a['regret_std'], 2)} (n={a['regret_n']})"
            ),
        )
        for p in planners:
            reg = [
                agg[(s, p)]["regret_mean"]
                for s in scenarios
                if (s, p) in agg and agg[(s, p)]["regret_mean"] is not None
            ]
            if p != "oracle" and reg:
                lines += [
                    "",
                    f"{title(p)} mean regret over the scenarios: {sum(reg) / len(reg):.2f} actions",
                ]
    return "\n".join(lines) + "\n"


def plot_actions(agg: dict, path, scenarios: list = None, planners: list = None) -> None:
    """Grouped bar chart: mean actions per scenario (groups) and planner (bars), std bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    scenarios = scenarios or sorted({k[0] for k in agg})
    planners = order(planners or {k[1] for k in agg})
    x = np.arange(len(scenarios))
    w = 0.8 / max(1, len(planners))
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(scenarios) * max(1, len(planners)) / 2, 3.6))
    for k, p in enumerate(planners):
        m = [agg.get((s, p), {}).get("actions_mean") for s in scenarios]
        e = [agg.get((s, p), {}).get("actions_std") for s in scenarios]
        ax.bar(
            x + (k - (len(planners) - 1) / 2) * w,
            [v or 0.0 for v in m],
            w,
            yerr=[v or 0.0 for v in e],
            capsize=3,
            label=title(p),
        )
    ax.set_xticks(x)
    ax.set_xticklabels(scenarios, rotation=15)
    ax.set_ylabel("actions (mean ± std)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def checked_sweep(scenarios, overrides, trials_text: str, executor: str = "pool") -> tuple:
    """What a sweep checks before its first episode: `trials_text` parses (parse_trials), Ray
    imports when it is the executor, every scenario file loads with `overrides` and every
    trial of it draws a valid start (diagrams.scenario.perturbed). Returns (trials, {path:
    scenario name}); raises ScenarioError naming what is wrong."""
    from pile_retrieval.diagrams.scenario import ScenarioError, perturbed
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    try:
        trials = parse_trials(trials_text)
    except ValueError as e:
        raise ScenarioError(f"--trials: {e}") from None
    if executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ScenarioError("--executor ray needs Ray: pip install -e '.[ray]'") from None
    names = {str(p): scenario_identity(str(p), tuple(overrides))[0] for p in scenarios}
    for p in names:
        scenario = load_scenario(p, list(overrides))
        for k in trials:
            perturbed(scenario, k)
    return trials, names


def parse_trials(text: str) -> list:
    """Trial numbers from "5" (0..4), "100-109" or a comma list of both ("0-4,100-109");
    raises ValueError naming what is wrong."""
    out = []
    for part in str(text).split(","):
        part = part.strip()
        lo, dash, hi = part.partition("-")
        if not (lo.isdigit() and (not dash or hi.isdigit())):
            raise ValueError(f"{part!r} is not a count (5) or a range (100-109) of trials")
        a, b = (0, int(lo) - 1) if not dash else (int(lo), int(hi))
        if b < a:
            raise ValueError(f"{part!r} holds no trial")
        out += [k for k in range(a, b + 1) if k not in out]
    return out
