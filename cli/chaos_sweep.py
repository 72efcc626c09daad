"""Runs a sweep while killing a random worker process every few seconds, then checks it.

    pile-retrieval chaos --scenarios runs/piles_2027/pile_*.yaml --planners nbo,baseline,oracle \\
        --trials 1 --out runs/chaos_2027 --workers 2 --executor ray --every 20 --quiet-check 100

The sweep is `pile-retrieval sweep`'s (OUT/results.jsonl, resumable); while it runs, a worker
running an episode is SIGKILLed every --every seconds (each kill and the job it hit in
OUT/kills.jsonl). Then: every episode's line is in OUT/results.jsonl exactly once, none lost;
with --quiet-check N, N episodes whose worker was never killed are run again without kills
(into OUT/quiet) and their outcomes (success, actions, reason) compared. --dry runs a stand-in
episode without physics (evaluation/chaos.py), to test the machinery in seconds. Exit status 0
if every check holds, 1 if not; bad input is one line on stderr and exit status 2.
"""

import random
import sys
import time
from pathlib import Path

from pile_retrieval.cli.args import (
    OneLineParser,
    add_sweep_options,
    integer,
    print_error,
)


def _seconds(text: str) -> float:
    import argparse

    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.1 <= value <= 3600:
        raise argparse.ArgumentTypeError(f"must be seconds in [0.1, 3600], got {text!r}")
    return value


def parse_args(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    add_sweep_options(ap, trials="1")
    ap.add_argument(
        "--every", type=_seconds, default=10.0, help="seconds between kills (default 10)"
    )
    ap.add_argument("--seed", type=integer(0), default=0, help="seed of the victims' draw")
    ap.add_argument(
        "--retries",
        type=integer(0),
        default=None,
        help="times an episode whose worker died runs again (default: the sweep's)",
    )
    ap.add_argument(
        "--quiet-check",
        type=integer(0),
        default=0,
        metavar="N",
        help="run N episodes never killed again without kills and compare their outcomes",
    )
    ap.add_argument("--dry", action="store_true", help="a stand-in episode without physics")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from pile_retrieval.cli.evaluate_planners import planner_names
    from pile_retrieval.diagrams.scenario import ScenarioError
    from pile_retrieval.evaluation import chaos
    from pile_retrieval.evaluation import planners as ev

    try:
        planners = planner_names(args.planners)
        if args.workers < 1:
            raise ScenarioError(
                f"--workers must be >= 1 (episodes in worker processes, to be killed), "
                f"got {args.workers}"
            )
        trials, _ = ev.checked_sweep(args.scenarios, args.set, args.trials, args.executor)
    except ScenarioError as e:
        return print_error(e)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        ev.Job(str(p), pl, k, tuple(args.set))
        for p in dict.fromkeys(args.scenarios)
        for pl in planners
        for k in trials
    ]
    episode = chaos.dry_episode if args.dry else None
    retries = ev.RETRIES if args.retries is None else args.retries
    todo = ev.resume(jobs, out).todo
    print(
        f"{len(jobs)} episodes, {len(todo)} to run with {args.workers} worker(s) "
        f"({args.executor}), a worker killed every {args.every:g} s"
    )
    killer = chaos.Killer(out, args.every, seed=args.seed)
    killer.start()
    t0 = time.time()
    try:
        ev.sweep(
            jobs,
            out,
            args.workers,
            executor=args.executor,
            address=args.address,
            episode=episode,
            retries=retries,
        )
    finally:
        killer.stop()
    check = chaos.check_lines(jobs, out / "results.jsonl")
    print(
        f"{len(todo)} episodes in {time.time() - t0:.0f} s, {len(killer.kills)} worker(s) "
        f"killed; {check['jobs']} jobs, {check['lines']} lines, {check['distinct']} distinct, "
        f"{len(check['lost'])} lost, {len(check['extra'])} extra, {len(check['repeated'])} "
        f"repeated, {check['worker_errors']} recorded as a worker's death"
    )
    for what in ("lost", "extra", "repeated"):
        for key in check[what][:10]:
            print(f"  {what}: {key}")
    ok = check["ok"]
    if args.quiet_check:
        ok = _quiet_check(args, jobs, out, episode) and ok
    print("chaos check: " + ("passed" if ok else "FAILED"))
    return 0 if ok else 1


def _quiet_check(args, jobs: list, out: Path, episode) -> bool:
    """Runs --quiet-check episodes never killed again into out/quiet; True if their outcomes
    equal the chaotic run's."""
    from pile_retrieval.evaluation import chaos
    from pile_retrieval.evaluation import planners as ev
    from pile_retrieval.evaluation.results_file import read_lines

    kills = [r for _, r in read_lines(out / "kills.jsonl")[0]]
    hit = chaos.killed_jobs(kills)
    chaotic = {ev.job_key(j): r for j, r in zip(jobs, _results_of(jobs, out), strict=True)}
    spared = [j for j in jobs if j not in hit and chaotic.get(ev.job_key(j)) is not None]
    spared = [j for j in spared if not chaotic[ev.job_key(j)].get("error")]
    chosen = random.Random(args.seed).sample(spared, min(args.quiet_check, len(spared)))
    quiet_dir = out / "quiet"
    ev.sweep(
        chosen,
        quiet_dir,
        args.workers,
        executor=args.executor,
        address=args.address,
        episode=episode,
    )
    quiet = ev.job_results(chosen, ev.load_results(quiet_dir / "results.jsonl"))
    diff = chaos.quiet_differences(list(chaotic.values()), quiet)
    print(
        f"quiet re-run of {len(chosen)} episodes never killed ({len(hit)} killed, "
        f"{len(spared)} to choose from): {len(quiet) - len(diff)} equal, {len(diff)} differ"
    )
    for key, a, b in diff[:10]:
        print(f"  {key}: chaotic {a}, quiet {b}")
    return not diff and len(quiet) == len(chosen)


def _results_of(jobs: list, out: Path) -> list:
    """Each job's result line in out/results.jsonl, or None."""
    from pile_retrieval.evaluation import planners as ev
    from pile_retrieval.evaluation.results_file import content_key

    by_key = {content_key(r): r for r in ev.load_results(out / "results.jsonl")}
    return [by_key.get(ev.job_key(j)) for j in jobs]


if __name__ == "__main__":
    sys.exit(main())
