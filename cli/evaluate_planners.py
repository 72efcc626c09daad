"""Evaluates planners over perturbed trials of scenarios and writes paper 000's Table II.

    python scripts/evaluate_planners.py --scenarios models/scenarios/*.yaml \\
        --planners nbo,baseline,oracle --trials 5 --out runs/eval --workers 2
    python scripts/evaluate_planners.py ... --trials 100-109 --out runs/eval_held_out

Trial k runs the scenario perturbed with seed scenario.seed + k. Each finished episode is one
line of DIR/results.jsonl, keyed by scenario name, planner, trial and the hash of the resolved
scenario; the same command run again skips what is done (episodes that raised, and those whose
scenario file changed since, run again; a worker that died runs its episode again). Writes
DIR/table.md, DIR/actions.png and DIR/episodes/<scenario>_<planner>_t<k>/.
Bad input is one line on stderr and exit status 2.
"""

import sys
import time
from pathlib import Path

from pile_retrieval.cli.args import (
    OneLineParser,
    add_sweep_options,
    episode_bar,
    print_error,
)


def parse_args(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    add_sweep_options(ap, trials="5")
    ap.add_argument("--record", action="store_true", help="write each episode's recording.html")
    ap.add_argument("--figures", action="store_true", help="write each episode's step figures")
    return ap.parse_args(argv)


def planner_names(text: str) -> list:
    """The planners of a --planners value, each loaded once to check it (a file's path made
    absolute here, where it was typed: the name each episode's scenario and result carry,
    whatever folder the scenario is in); raises ScenarioError "--planners: ..."."""
    from pile_retrieval.diagrams import plugins
    from pile_retrieval.diagrams.scenario import ScenarioError
    from pile_retrieval.evaluation import planners as ev
    from pile_retrieval.systems.checks import ConfigError

    planners = [plugins.absolute_name(p.strip(), Path.cwd()) for p in text.split(",") if p.strip()]
    if not planners:
        raise ScenarioError(f"--planners: none given; allowed: {', '.join(ev.PLANNERS)}")
    for p in planners:
        if p not in plugins.KINDS["planner"].wired:
            try:
                plugins.load_plugin("planner", p)
            except ConfigError as e:
                raise ScenarioError(f"--planners: {e}") from None
    return planners


def main(argv=None) -> int:
    args = parse_args(argv)
    from pile_retrieval.diagrams.scenario import ScenarioError
    from pile_retrieval.evaluation import planners as ev

    try:
        planners = planner_names(args.planners)
        if args.workers < 0:
            raise ScenarioError(f"--workers must be >= 0, got {args.workers}")
        trials, names = ev.checked_sweep(args.scenarios, args.set, args.trials, args.executor)
    except ScenarioError as e:
        return print_error(e)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [ev.Job(p, pl, k, tuple(args.set)) for p in names for pl in planners for k in trials]
    plan = ev.resume(jobs, out)
    for note in plan.notes(out / "results.jsonl"):
        print(note)
    done = len(jobs) - len(plan.todo)
    bar, finished = episode_bar(len(jobs), done)
    print(
        f"{len(jobs)} episodes, {done} already in {out / 'results.jsonl'}, "
        f"{len(jobs) - done} to run with {args.workers or 'no'} worker process(es)"
    )

    t0 = time.time()
    ran = ev.sweep(
        jobs,
        out,
        args.workers,
        args.record,
        args.figures,
        finished,
        args.executor,
        args.address,
    )
    bar.close()
    if ran:
        wall = time.time() - t0
        print(
            f"{len(ran)} episodes in {wall:.0f} s: {3600 * len(ran) / wall:.0f} episodes per "
            f"hour with {args.workers or 1} worker(s) ({args.executor})"
        )
    results, notes = ev.versioned(ev.job_results(jobs, ev.load_results(out / "results.jsonl")))
    agg = ev.aggregate(results)
    scen = list(dict.fromkeys(r["scenario"] for r in results))
    table = ev.table_markdown(agg, scen, planners)
    if notes:
        table += "\n" + "\n".join(f"Note: {n}." for n in notes) + "\n"
    (out / "table.md").write_text(table)
    ev.plot_actions(agg, out / "actions.png", scen, planners)
    print(table)
    print(
        f"results: {out / 'results.jsonl'}\ntable:   {out / 'table.md'}\n"
        f"plot:    {out / 'actions.png'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
