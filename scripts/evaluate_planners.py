#!/usr/bin/env python3
"""Evaluates the planners over perturbed trials of scenarios and writes paper 000's Table II.

    python scripts/evaluate_planners.py --scenarios models/scenarios/hierarchical_line.yaml \\
        models/scenarios/four_square.yaml --planners nbo,baseline,oracle --trials 5 \\
        --out runs/eval --workers 2

Trial k runs the scenario perturbed with seed k (diagrams.scenario.perturbed(s, k)). Episodes run
in separate processes (--workers, default 1; pydrake systems are not thread-parallel), each
finished episode is appended to DIR/results.jsonl (the episode.json fields plus "trial" and
"scenario_path"). The run is resumable: a restart skips every (scenario, planner, trial) already
in results.jsonl (episodes that raised an error are run again). A cluster can call
`run_one(scenario_path, planner, trial, out_dir) -> dict` itself and append its results.

Outputs: DIR/results.jsonl, DIR/table.md (Table II layout: actions mean and std per scenario and
planner, success rate, regret = actions - the oracle's actions in the same trial),
DIR/actions.png (grouped bars with std error bars), DIR/episodes/<scenario>_<planner>_t<k>/
(episode.json, recording.html with --record, decision_<k>.png with --figures).
--workers 0 runs the episodes in this process (debugging).
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

PLANNER_NAMES = ("nbo", "baseline", "oracle", "scripted", "nbo_removals")
# Column titles, in the paper's order first.
TITLES = {"baseline": "Baseline", "nbo": "NBO", "oracle": "Oracle", "scripted": "Scripted",
          "nbo_removals": "NBO (removals)"}


def episode_dir(out_dir, scenario_name: str, planner: str, trial: int) -> Path:
    return Path(out_dir) / "episodes" / f"{scenario_name}_{planner}_t{trial}"


def run_one(scenario_path, planner: str, trial: int, out_dir, record: bool = False,
            figures: bool = False, max_actions: int = 15) -> dict:
    """Runs trial `trial` of the scenario file with the planner; returns the episode.json dict
    plus "trial" and "scenario_path" (an exception becomes a result with "error")."""
    from diagrams.scenario import load_scenario, perturbed
    t0 = time.time()
    scenario = load_scenario(scenario_path)
    name = scenario.name
    try:
        from diagrams.episode import run_episode
        s = perturbed(scenario, trial)
        result = run_episode(s, planner=planner, out_dir=episode_dir(out_dir, name, planner, trial),
                             seed=s.seed, record=record, progress=False, verbose=False,
                             trial=trial, figures=figures, max_actions=max_actions)
    except Exception as e:  # one broken episode must not stop an evaluation
        result = {"scenario": name, "planner": planner, "success": False, "actions": None,
                  "reason": f"error: {type(e).__name__}: {e}", "error": f"{type(e).__name__}: {e}",
                  "wall_time_s": round(time.time() - t0, 2)}
    result["trial"] = int(trial)
    result["scenario_path"] = str(scenario_path)
    return result


# ------------------------------------------------------------------------------------------------
# Results file and aggregation (no simulation: tested on fake results).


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
    with open(path, "a") as f:
        f.write(json.dumps(result) + "\n")
        f.flush()


def _mean_std(values: list) -> tuple:
    if not values:
        return None, None
    m = sum(values) / len(values)
    var = sum((v - m) ** 2 for v in values) / len(values)
    return m, math.sqrt(var)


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
        oracle = {t: r for t, r in by.get((scen, "oracle"), {}).items()
                  if r.get("success") and r.get("actions") is not None}
        reg = [float(ok[t]["actions"]) - float(oracle[t]["actions"]) for t in ok if t in oracle]
        rm, rs = _mean_std(reg)
        out[(scen, planner)] = {
            "n": len(trials), "successes": len(ok),
            "success_rate": len(ok) / len(trials) if trials else 0.0,
            "actions_mean": m, "actions_std": s,
            "regret_mean": rm, "regret_std": rs, "regret_n": len(reg),
            "errors": sum(1 for r in trials.values() if r.get("error")),
        }
    return out


def _order(planners) -> list:
    known = [p for p in ("baseline", "nbo", "nbo_removals", "oracle", "scripted") if p in planners]
    return known + sorted(p for p in planners if p not in known)


def _fmt(m, s, digits=1):
    return "-" if m is None else f"{m:.{digits}f} ± {s:.{digits}f}"


def table_markdown(agg: dict, scenarios: list = None, planners: list = None) -> str:
    """Table II layout: one row per scenario, one column per planner, mean ± std of actions
    (successful trials), then success rates and regrets against the oracle."""
    scenarios = scenarios or sorted({k[0] for k in agg})
    planners = _order(planners or {k[1] for k in agg})
    head = "| Scenario | " + " | ".join(TITLES.get(p, p) for p in planners) + " |"
    sep = "|---|" + "---|" * len(planners)

    def rows(cell):
        out = []
        for s in scenarios:
            out.append(f"| {s} | " + " | ".join(cell(agg.get((s, p))) for p in planners) + " |")
        return out

    n_trials = max((a["n"] for a in agg.values()), default=0)
    lines = [f"Average actions taken for each scenario, across {n_trials} trials per planner "
             "(mean ± std over successful trials)", "", head, sep]
    lines += rows(lambda a: "-" if a is None else _fmt(a["actions_mean"], a["actions_std"]))
    lines += ["", "Success rate (target resting at its place)", "", head, sep]
    lines += rows(lambda a: "-" if a is None else
                  f"{a['successes']}/{a['n']}" + (f" ({a['errors']} errors)" if a["errors"] else ""))
    if any(p == "oracle" for p in planners):
        lines += ["", "Regret: actions - oracle actions in the same trial (mean ± std, trials where "
                  "both succeeded)", "", head, sep]
        lines += rows(lambda a: "-" if a is None or a["regret_mean"] is None else
                      f"{_fmt(a['regret_mean'], a['regret_std'], 2)} (n={a['regret_n']})")
        for p in planners:
            if p == "oracle":
                continue
            reg = [agg[(s, p)]["regret_mean"] for s in scenarios
                   if (s, p) in agg and agg[(s, p)]["regret_mean"] is not None]
            if reg:
                lines.append("")
                lines.append(f"{TITLES.get(p, p)} mean regret over the scenarios: "
                             f"{sum(reg) / len(reg):.2f} actions")
    return "\n".join(lines) + "\n"


def plot_actions(agg: dict, path, scenarios: list = None, planners: list = None) -> None:
    """Grouped bar chart: mean actions per scenario (groups) and planner (bars), std error
    bars."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    scenarios = scenarios or sorted({k[0] for k in agg})
    planners = _order(planners or {k[1] for k in agg})
    x = np.arange(len(scenarios))
    w = 0.8 / max(1, len(planners))
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(scenarios) * max(1, len(planners)) / 2, 3.6))
    for k, p in enumerate(planners):
        m = [agg.get((s, p), {}).get("actions_mean") for s in scenarios]
        e = [agg.get((s, p), {}).get("actions_std") for s in scenarios]
        ax.bar(x + (k - (len(planners) - 1) / 2) * w, [v or 0.0 for v in m], w,
               yerr=[v or 0.0 for v in e], capsize=3, label=TITLES.get(p, p))
    ax.set_xticks(x)
    ax.set_xticklabels(scenarios, rotation=15)
    ax.set_ylabel("actions (mean ± std)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", required=True, help="scenario YAML files")
    ap.add_argument("--planners", default="nbo,baseline,oracle",
                    help="comma-separated planners (default nbo,baseline,oracle)")
    ap.add_argument("--trials", type=int, default=5, help="trials per scenario and planner")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--workers", type=int, default=1,
                    help="episode processes (default 1; 0: in this process)")
    rec = ap.add_mutually_exclusive_group()
    rec.add_argument("--record", action="store_true", help="write each episode's recording.html")
    rec.add_argument("--no-record", action="store_true", help="no recordings (the default)")
    ap.add_argument("--figures", action="store_true", help="write the step figures per episode")
    ap.add_argument("--max-actions", type=int, default=15, help="action budget (default 15)")
    args = ap.parse_args(argv)

    from diagrams.scenario import ScenarioError, load_scenario

    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    try:
        bad = [p for p in planners if p not in PLANNER_NAMES]
        if bad or not planners:
            raise ScenarioError(f"--planners: unknown {', '.join(bad) or '(none given)'}; "
                                f"allowed: {', '.join(PLANNER_NAMES)}")
        if args.trials < 1:
            raise ScenarioError(f"--trials must be >= 1, got {args.trials}")
        if args.workers < 0:
            raise ScenarioError(f"--workers must be >= 0, got {args.workers}")
        names = {str(p): load_scenario(p).name for p in args.scenarios}
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.jsonl"
    done = done_keys(load_results(results_path))
    jobs = [(p, pl, k) for p in names for pl in planners for k in range(args.trials)
            if (names[p], pl, k) not in done]
    n_all = len(names) * len(planners) * args.trials
    print(f"{n_all} episodes, {n_all - len(jobs)} already in {results_path}, {len(jobs)} to run "
          f"with {args.workers or 'no'} worker process(es)")

    from tqdm import tqdm
    bar = tqdm(total=n_all, initial=n_all - len(jobs), unit="episode")
    kwargs = dict(record=args.record, figures=args.figures, max_actions=args.max_actions)

    def finished(r):
        append_result(results_path, r)
        bar.set_postfix_str(f"{r['scenario']} {r['planner']} t{r['trial']}: "
                            f"{'ok' if r.get('success') else 'FAIL'} {r.get('actions')} actions",
                            refresh=False)
        bar.update(1)
        if r.get("error"):
            tqdm.write(f"episode {key_of(r)}: {r['error']}")

    if args.workers == 0:
        for p, pl, k in jobs:
            finished(run_one(p, pl, k, out, **kwargs))
    elif jobs:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed
        ctx = multiprocessing.get_context("spawn")
        # No max_tasks_per_child: with it the pool stopped replacing its workers here (Python
        # 3.12: the run hung after workers x max_tasks_per_child episodes).
        with ProcessPoolExecutor(max_workers=args.workers, mp_context=ctx) as pool:
            futs = [pool.submit(run_one, p, pl, k, out, **kwargs) for p, pl, k in jobs]
            for f in as_completed(futs):
                finished(f.result())
    bar.close()

    results = [r for r in load_results(results_path)
               if r["scenario"] in names.values() and r["planner"] in planners]
    agg = aggregate(results)
    scen = list(dict.fromkeys(names.values()))
    table = table_markdown(agg, scen, planners)
    (out / "table.md").write_text(table)
    plot_actions(agg, out / "actions.png", scen, planners)
    print(table)
    print(f"results: {results_path}\ntable:   {out / 'table.md'}\nplot:    {out / 'actions.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
