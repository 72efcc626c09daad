"""Benchmark: ranking antipodal candidates against a task's demonstrations, with registrations
shared by the candidates (systems/grasp_ranking.py) and per candidate (systems/grasp_metric.py),
and how far the two rankings agree (evaluation/grasp_metric_bench.py holds the benchmark).

    .venv/bin/python scripts/bench_grasp_metric.py [--case mug_a:pour --case mug_a:handover]
        [--demos 18] [--candidates 50] [--repeats 3] [--reference-repeats 1]

Prints a table per case: times are the whole ranking, isolation included, mean over the runs;
Spearman, top-1, top-5 and |m_suit difference| compare the shared ranking with the
per-candidate one, and each path with itself run with seed + 1 (the noise floor; the
per-candidate one with --reference-repeats 2). Then whether the shared ranking is within the
2 s target, with the machine's load average. Input it cannot use is reported in one line on
stderr, exit status 2.
"""

import argparse
import sys

from pile_retrieval.cli.args import OneLineParser as SharedParser
from pile_retrieval.cli.args import integer, out_dir, print_config_error, print_error
from pile_retrieval.diagrams.scenario import ScenarioError
from pile_retrieval.models.household import OBJECTS_DIR, SpecError
from pile_retrieval.systems.checks import ConfigError

PROG = "bench_grasp_metric.py"
OPTION_OF = {
    "n_demos": "--demos",
    "n_cands": "--candidates",
    "repeats": "--repeats",
    "reference_repeats": "--reference-repeats",
    "cases": "--case",
    "seed": "--seed",
    "rank.local_starts": "--local-starts",
    "rank.ransac_runs": "--ransac-runs",
}


def case(text):
    obj, sep, task = text.partition(":")
    if not sep or not obj or not task:
        raise argparse.ArgumentTypeError(f"{text!r} is not OBJECT:TASK (e.g. mug_a:pour)")
    return obj, task


def parser() -> argparse.ArgumentParser:
    ap = SharedParser(prog=PROG, description=__doc__.splitlines()[0], named=True)
    ap.add_argument(
        "--objects",
        default=str(OBJECTS_DIR),
        help="directory of object specs (default: the shipped ones)",
    )
    ap.add_argument(
        "--case",
        type=case,
        action="append",
        metavar="OBJECT:TASK",
        help="object and task to rank for (repeatable; default mug_a:pour and mug_a:handover)",
    )
    ap.add_argument("--demos", type=integer(2), default=18, help="demonstrations (default 18)")
    ap.add_argument(
        "--candidates", type=integer(1), default=50, help="antipodal candidates (default 50)"
    )
    ap.add_argument(
        "--repeats", type=integer(1), default=3, help="runs of the shared ranking (default 3)"
    )
    ap.add_argument(
        "--reference-repeats",
        type=integer(1),
        default=1,
        help=(
            "runs of the per-candidate ranking (default 1; a 2nd, with seed + 1, adds its noise "
            "floor)"
        ),
    )
    ap.add_argument(
        "--cache",
        type=out_dir,
        default="runs/grasp_metric_cache",
        help="cache directory of demonstrations",
    )
    ap.add_argument(
        "--seed",
        type=integer(0),
        default=0,
        help="seed of the demonstrator, the sampler and the metric",
    )
    ap.add_argument("--local-starts", type=int, default=None, help="RankParams.local_starts")
    ap.add_argument("--ransac-runs", type=int, default=None, help="RankParams.ransac_runs")
    ap.add_argument(
        "--step-scenario",
        default="models/scenarios/mug_pour.yaml",
        help='scenario whose perceive-plan step with ranking (nbo-task) is timed ("": none)',
    )
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    import dataclasses

    from pile_retrieval.evaluation import grasp_metric_bench as gb
    from pile_retrieval.evaluation.grasp_metric import EvalError
    from pile_retrieval.systems.grasp_metric import MetricParams
    from pile_retrieval.systems.grasp_ranking import RankParams

    over = {
        k: v
        for k, v in (("local_starts", args.local_starts), ("ransac_runs", args.ransac_runs))
        if v is not None
    }
    cfg = gb.BenchConfig(
        objects=args.objects,
        cases=args.case or gb.BenchConfig().cases,
        n_demos=args.demos,
        n_cands=args.candidates,
        repeats=args.repeats,
        reference_repeats=args.reference_repeats,
        cache=args.cache,
        seed=args.seed,
        metric=MetricParams(seed=args.seed),
        rank=dataclasses.replace(RankParams(), **over),
    )
    try:
        steps = [gb.perceive_plan_step(args.step_scenario)] if args.step_scenario else []
        results, extra = gb.run(cfg, extra_steps=steps, progress=lambda m: print(m, flush=True))
    except ConfigError as e:
        return print_config_error(e, OPTION_OF, PROG)
    except (SpecError, EvalError, ScenarioError) as e:
        return print_error(e, PROG)
    print("\n".join(gb.table_lines(results, extra)))
    print("\n" + "\n".join(gb.summary_lines(results)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
