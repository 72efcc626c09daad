"""Planners over perturbed trials of scenarios: paper 000's Table II.

An episode is a (scenario file, planner, trial) job: the scenario loaded with the sweep's
overrides and the planner's name, perturbed as trial k (diagrams.scenario.perturbed), run by
diagrams.episode_run.run_episode. `sweep` runs jobs in worker processes (pydrake systems are not
thread-parallel) and appends each finished episode to results.jsonl as one line (episode.json's
fields plus "trial", "scenario_path" and the overrides), so a killed run loses no finished
episode and a restart skips every job already there (episodes that raised are run again).

`aggregate`, `table_markdown` and `plot_actions` turn results into the table: actions mean and
std per scenario and planner (successful trials), success rates, regret against the oracle
(actions - the oracle's actions in the same trial).
"""

import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from pile_retrieval.diagrams.plugins import file_part, short_name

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


def run_one(job: Job, out_dir, record: bool = False, figures: bool = False) -> dict:
    """Runs one job; returns the episode.json dict plus "trial", "scenario_path" and
    "overrides". An exception becomes a result with "error" (one broken episode must not stop
    an evaluation)."""
    from pile_retrieval.diagrams.scenario import perturbed
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    t0 = time.time()
    name = Path(job.scenario_path).stem
    try:
        base = load_scenario(  # the name quoted: a path may hold what YAML reads otherwise
            job.scenario_path, list(job.overrides) + [f"planner.name={json.dumps(job.planner)}"]
        )
        name = base.name
        from pile_retrieval.diagrams.episode_run import run_episode

        s = perturbed(base, job.trial)
        result = run_episode(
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
    result.update(
        trial=int(job.trial), scenario_path=str(job.scenario_path), overrides=list(job.overrides)
    )
    return result


# ------------------------------------------------------------------------------------------------
# The results file.


def key_of(r: dict) -> tuple:
    return (r["scenario"], r["planner"], int(r["trial"]))


def load_results(path) -> list:
    """The results in results.jsonl (empty if missing); a later line for the same (scenario,
    planner, trial) replaces an earlier one. A truncated last line (killed run) is ignored."""
    p = Path(path)
    if not p.exists():
        return []
    by_key = {}
    for line in p.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        by_key[key_of(r)] = r
    return list(by_key.values())


def done_keys(results: list) -> set:
    """Keys of finished episodes (those with an error are run again)."""
    return {key_of(r) for r in results if not r.get("error")}


def append_result(path, result: dict) -> None:
    """One line per episode, written whole and flushed to disk (a run killed mid-write leaves
    at most a truncated last line, which compact_results drops)."""
    with open(path, "a") as f:
        f.write(json.dumps(result) + "\n")
        f.flush()
        os.fsync(f.fileno())


def compact_results(path) -> None:
    """Rewrites results.jsonl with one complete line per finished episode (the last one per
    key), dropping truncated lines and episodes that raised (they run again); atomic."""
    p = Path(path)
    if not p.exists():
        return
    kept = [r for r in load_results(p) if not r.get("error")]
    tmp = p.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in kept))
    os.replace(tmp, p)


def pending_jobs(jobs: list, names: dict, out_dir) -> list:
    """The jobs without a finished result in out_dir/results.jsonl (names: scenario path ->
    scenario name)."""
    done = done_keys(load_results(Path(out_dir) / "results.jsonl"))
    return [j for j in jobs if (names[j.scenario_path], j.planner, j.trial) not in done]


EXECUTORS = ("pool", "ray")
# Each episode runs on one core: Open3D's and numpy's thread pools, several per process, spin
# against each other when every core already runs an episode.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def _crashed(job: Job, e: Exception) -> dict:
    """The result of a job whose worker died (it never returned its own result)."""
    return {
        "scenario": Path(job.scenario_path).stem,
        "planner": job.planner,
        "trial": int(job.trial),
        "success": False,
        "actions": None,
        "scenario_path": str(job.scenario_path),
        "overrides": list(job.overrides),
        "reason": f"error: worker: {type(e).__name__}: {e}",
        "error": f"worker: {type(e).__name__}: {e}",
    }


def _die_with_the_parent() -> None:
    """Pool worker initializer: on Linux, the kernel kills the worker when the process that
    started it dies (a sweep killed with SIGKILL would otherwise leave its workers running
    their episodes, then blocked forever)."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))


def _pool(todo: list, out_dir, workers: int, record: bool, figures: bool):
    """Results of the jobs, as they finish, from a local process pool."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    for k, v in WORKER_ENV.items():  # inherited by the spawned workers
        os.environ.setdefault(k, v)
    # No max_tasks_per_child: with it the pool stopped replacing its workers (Python 3.12).
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_die_with_the_parent
    ) as pool:
        futs = {pool.submit(run_one, j, str(out_dir), record, figures): j for j in todo}
        for f in as_completed(futs):
            try:
                yield f.result()
            except Exception as e:  # noqa: BLE001 - a worker died: record it, go on
                yield _crashed(futs[f], e)


def _ray(todo: list, out_dir, workers: int, record: bool, figures: bool, address=None):
    """Results of the jobs, as they finish, from Ray tasks (a local Ray instance with
    `workers` CPUs, or the cluster at `address`); Ray schedules them."""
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
    task = ray.remote(num_cpus=1, max_retries=0)(run_one)
    refs = {task.remote(j, str(out_dir), record, figures): j for j in todo}
    try:
        pending = list(refs)
        while pending:
            (ref,), pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(ref)
            except Exception as e:  # noqa: BLE001 - a worker died: record it, go on
                yield _crashed(refs[ref], e)
    finally:
        if started:
            ray.shutdown()


def sweep(
    jobs: list,
    names: dict,
    out_dir,
    workers: int = 1,
    record: bool = False,
    figures: bool = False,
    on_result=None,
    executor: str = "pool",
    address=None,
    extra: dict | None = None,
) -> list:
    """Runs the pending jobs (pending_jobs) in `workers` processes of a local pool (0: in this
    process) or as Ray tasks (executor "ray", optionally on the cluster at `address`),
    appending each result, with the fields of `extra` added, to out_dir/results.jsonl as it
    finishes; calls on_result(result) after each. Returns the jobs that were run."""
    results_path = Path(out_dir) / "results.jsonl"
    compact_results(results_path)
    todo = pending_jobs(jobs, names, out_dir)
    if not todo:
        return todo
    if executor == "ray":
        results = _ray(todo, out_dir, max(workers, 1), record, figures, address)
    elif workers == 0:
        results = (run_one(j, str(out_dir), record, figures) for j in todo)
    else:
        results = _pool(todo, out_dir, workers, record, figures)
    for r in results:
        r.update(extra or {})
        append_result(results_path, r)
        if on_result is not None:
            on_result(r)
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
