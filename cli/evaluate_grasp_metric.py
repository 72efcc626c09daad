"""Reproduces the thesis's grasp-metric experiment (Chapter 4, Tables 4.2-4.5) in simulation, and
goes past it (evaluation/grasp_metric.py holds the experiment).

    .venv/bin/python scripts/evaluate_grasp_metric.py --objects models/objects \\
        --out runs/grasp_metric [--splits 3] [--seed 0] [--cache runs/grasp_metric_cache] \\
        [--workers 2]

Writes OUT/tables.md, OUT/results.json and OUT/p_correct.png, and prints per-stage timing and a
summary. Input it cannot use (a missing objects directory, an unknown --set field...) is reported
in one line on stderr, exit status 2.
"""

import os

os.environ.setdefault(
    "OMP_NUM_THREADS", "1"
)  # one thread per worker process; pairs run in parallel

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import sys  # noqa: E402

from pile_retrieval.cli.args import (  # noqa: E402
    OneLineParser,
    cap_workers,
    integer,
    out_dir,
    print_config_error,
    print_error,
)
from pile_retrieval.diagrams.demo_scene import DemoConfig  # noqa: E402
from pile_retrieval.evaluation.grasp_metric import (  # noqa: E402
    EvalConfig,
    EvalError,
    metric_params_with,
    run,
    summary_lines,
    timing_lines,
)
from pile_retrieval.models.household import SpecError  # noqa: E402
from pile_retrieval.systems.checks import ConfigError  # noqa: E402
from pile_retrieval.systems.grasp_metric import MetricParams  # noqa: E402

PROG = "evaluate_grasp_metric.py"
# The option behind each EvalConfig field (for error messages).
OPTION_OF = {
    "splits": "--splits",
    "workers": "--workers",
    "only": "--only",
    "n_demos": "--demos",
    "n_cands": "--candidates",
    "demo.grasps": "--grasps",
    "antipodal_scenes": "--antipodal-scenes",
    "antipodal_candidates": "--antipodal-candidates",
    "metric": "--set",
}


def parser() -> argparse.ArgumentParser:
    d = EvalConfig()
    ap = OneLineParser(prog=PROG, named=True, description=__doc__.splitlines()[0])
    ap.add_argument("--objects", required=True, help="directory of object specs (*.yaml + meshes)")
    ap.add_argument(
        "--out",
        required=True,
        type=out_dir,
        help="output directory (tables.md, results.json, p_correct.png)",
    )
    ap.add_argument(
        "--splits",
        type=int,
        default=d.splits,
        help="random demonstration/candidate splits per object",
    )
    ap.add_argument(
        "--seed",
        type=integer(0),
        default=d.seed,
        help="seed of the demonstrator, the splits, the random baseline and the metric",
    )
    ap.add_argument(
        "--cache",
        type=out_dir,
        default=d.cache,
        help="cache directory of demonstrations and pair registrations",
    )
    ap.add_argument(
        "--workers",
        type=integer(1),
        default=min(2, os.cpu_count() or 1),
        help="worker processes for the pair registrations (1: none) and scoring threads, at "
        "most the CPU count",
    )
    ap.add_argument(
        "--only", nargs="*", default=None, metavar="NAME", help="evaluate only these objects"
    )
    ap.add_argument(
        "--grasps",
        type=int,
        default=DemoConfig().grasps,
        help="demonstrated grasps per object and task (at least --demos + --candidates)",
    )
    ap.add_argument(
        "--demos", type=int, default=d.n_demos, help="demonstrations per task in a split"
    )
    ap.add_argument(
        "--candidates", type=int, default=d.n_cands, help="candidates per task in a split"
    )
    ap.add_argument(
        "--antipodal-scenes",
        type=int,
        default=d.antipodal_scenes,
        help="held-out scenes per object/task for the antipodal check (0: skip)",
    )
    ap.add_argument(
        "--antipodal-candidates",
        type=int,
        default=d.antipodal_candidates,
        help="antipodal candidates sampled per scene",
    )
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="override MetricParams fields, e.g. --set registration.ransac.max_iterations=2000",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    ap.after_parse.append(cap_workers)
    return ap


def config_from(args) -> EvalConfig:
    """The EvalConfig of parsed arguments; raises ConfigError on a bad --set."""
    metric = metric_params_with(args.set, MetricParams(seed=args.seed))
    demo = dataclasses.replace(DemoConfig(), seed=args.seed, grasps=args.grasps)
    return EvalConfig(
        objects=args.objects,
        out=args.out,
        cache=args.cache,
        splits=args.splits,
        seed=args.seed,
        workers=args.workers,
        only=args.only,
        n_demos=args.demos,
        n_cands=args.candidates,
        antipodal_scenes=args.antipodal_scenes,
        antipodal_candidates=args.antipodal_candidates,
        progress=not args.quiet,
        demo=demo,
        metric=metric,
    )


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        results = run(config_from(args))
    except ConfigError as e:
        return print_config_error(e, OPTION_OF, PROG)
    except (SpecError, EvalError) as e:
        return print_error(e, PROG)
    print()
    print("\n".join(timing_lines(results["timing"])))
    print()
    print("\n".join(summary_lines(results["rows"])))
    print(
        f"\nwrote {os.path.join(args.out, 'tables.md')} and "
        f"{os.path.join(args.out, 'results.json')}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
