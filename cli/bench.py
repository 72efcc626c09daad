"""Runs a frozen benchmark suite's split (benchmarks/<suite>.yaml) and writes its leaderboard.

    pile-retrieval bench --suite v1 --split test \\
        --planners nbo,baseline,oracle,random,examples/greedy_planner.py:GreedyPlanner \\
        --workers 2 [--executor ray [--address ADDR]] [--out runs/bench_v1_test]

Every (pile, trial) of the split runs with every planner, as `pile-retrieval sweep` runs them:
each finished episode is one line of OUT/results.jsonl, carrying the suite's name, content
hash and split and the code's version; the same command run again skips what is done. A
results file of another suite hash in OUT is refused. Writes OUT/leaderboard.md and
OUT/leaderboard.png (evaluation/leaderboard.py); the generated piles are written under --cache.
Bad input is one line on stderr and exit status 2.
"""

import argparse
import sys
import time
from pathlib import Path

from pile_retrieval.cli.args import (
    OneLineParser,
    add_executor_options,
    episode_bar,
    out_dir,
    print_error,
)


def parse_args(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--suite",
        default="v1",
        help="a suite of benchmarks/ by name (v1) or a suite file's path (default v1)",
    )
    ap.add_argument(
        "--split",
        default="test",
        choices=("dev", "test"),
        help="dev: the piles to tune on; test: the piles to report on (default test)",
    )
    ap.add_argument(
        "--planners",
        default="nbo,baseline,oracle,random",
        help="comma-separated built-ins or plug-ins, as `pile-retrieval sweep --planners` takes "
        "them (default nbo,baseline,oracle,random)",
    )
    ap.add_argument(
        "--out",
        type=out_dir,
        default=None,
        help="output directory (default runs/bench_<suite>_<split>)",
    )
    ap.add_argument(
        "--cache",
        type=out_dir,
        default=None,
        help="where the generated piles are written (default build/suites)",
    )
    add_executor_options(ap)
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from pile_retrieval.cli.evaluate_planners import planner_names
    from pile_retrieval.diagrams.scenario import ScenarioError
    from pile_retrieval.evaluation import leaderboard, suites
    from pile_retrieval.evaluation import planners as ev

    try:
        planners = planner_names(args.planners)
        if args.executor == "ray":
            try:
                import ray  # noqa: F401
            except ImportError:
                raise ScenarioError("--executor ray needs Ray: pip install -e '.[ray]'") from None
        suite = suites.load_suite(args.suite, args.cache)
        jobs = suite.jobs(args.split, planners)
        names = {}
        for j in jobs:
            if j.scenario_path not in names:
                names[j.scenario_path] = ev.scenario_identity(str(j.scenario_path))[0]
        twice = [n for n in set(names.values()) if list(names.values()).count(n) > 1]
        if twice:
            raise ScenarioError(
                f"{suite.path}: split {args.split} names scenario {twice[0]!r} in two files"
            )
        if args.out is None:  # the default, checked as a given --out is at parse
            default = Path("runs") / f"bench_{suite.name}_{args.split}"
            try:
                args.out = out_dir(str(default))
            except argparse.ArgumentTypeError as e:
                raise ScenarioError(f"argument --out (default {default}): {e}") from None
    except (ScenarioError, suites.SuiteError) as e:
        return print_error(e)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    about = {"suite": suite.name, "suite_hash": suite.content_hash(), "split": args.split}
    results_path = out / "results.jsonl"
    try:  # a results file of another suite (or none) is not resumed into
        leaderboard.check_one_suite(
            [(f"{suite.path} now", [about]), (results_path, ev.load_results(results_path))]
        )
    except leaderboard.MixedResults as e:
        return print_error(f"{e}; give another --out")
    plan = ev.resume(jobs, out)
    for note in plan.notes(results_path):
        print(note)
    done = len(jobs) - len(plan.todo)
    bar, finished = episode_bar(len(jobs), done)
    print(
        f"suite {suite.name} ({about['suite_hash'][:12]}), split {args.split}: {len(jobs)} "
        f"episodes, {done} already in {results_path}, {len(jobs) - done} to run with "
        f"{args.workers or 'no'} worker process(es)"
    )

    t0 = time.time()
    ran = ev.sweep(
        jobs,
        out,
        args.workers,
        on_result=finished,
        executor=args.executor,
        address=args.address,
        extra={**about, "code_version": suites.code_version()},
    )
    bar.close()
    if ran:
        print(f"{len(ran)} episodes in {time.time() - t0:.0f} s")
    results = ev.job_results(jobs, ev.load_results(results_path))
    written = leaderboard.write(results, about, out)
    print(written[0].read_text())
    print(f"results:     {results_path}\nleaderboard: {written[0]}\nplot:        {written[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
