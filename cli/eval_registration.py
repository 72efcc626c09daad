"""Evaluates target-shape estimation (Algorithm 3) against ground truth: ICP, plain TPS-RPM and
the paper's modified TPS-RPM, on synthetic cases (a bent bag outline occluded by 0-70 %) and on
simulator cases (a target bent in the table plane under 0..4 bags). Prints a table per config,
the done-when checks and the targets' deformation; writes JSON and a plot.

    .venv/bin/python scripts/eval_registration.py [--json PATH] [--plot PATH] [--trials N]
        [--sim-seeds N] [--max-on-top N] [--no-sim] [--default-only] [--quiet]

The cases, scores and report are evaluation/registration.py's.
"""

import argparse
import sys

from pile_retrieval.cli.args import OneLineParser, out_file
from pile_retrieval.evaluation import registration as er
from pile_retrieval.systems.table_grid import TableGrid


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{n} is negative")
    return n


def parser() -> argparse.ArgumentParser:
    summary = " ".join(__doc__.split("\n\n")[0].split())
    ap = OneLineParser(prog="eval_registration.py", named=True, description=summary)
    ap.add_argument(
        "--json",
        metavar="PATH",
        type=out_file,
        default="runs/eval_registration.json",
        help="where the per-case results go (default: %(default)s)",
    )
    ap.add_argument(
        "--plot",
        metavar="PATH",
        type=out_file,
        default=None,
        help="PNG path of the Chamfer-against-occlusion plot (default: the JSON path with .png)",
    )
    ap.add_argument(
        "--trials",
        metavar="N",
        type=_count,
        default=10,
        help="synthetic trials per occlusion level, >= 0 (default: %(default)s)",
    )
    ap.add_argument(
        "--sim-seeds",
        metavar="N",
        type=_count,
        default=12,
        help="simulator piles per number of bags on top, >= 0 (default: %(default)s)",
    )
    ap.add_argument(
        "--max-on-top",
        metavar="N",
        type=_count,
        default=er.MAX_ON_TOP,
        help=f"simulator piles have 0..N bags on the target, N <= {er.MAX_ON_TOP} "
        "(default: %(default)s)",
    )
    ap.add_argument("--no-sim", action="store_true", help="synthetic cases only")
    ap.add_argument(
        "--default-only",
        action="store_true",
        help="only the default config (skip the variants: Table I's t0, "
        "normalised targets, RANSAC-only ICP, the paper's y_a)",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    return ap


def _check(ap, args) -> None:
    """Input the evaluation cannot use: one line on stderr, exit status 2."""
    if args.max_on_top > er.MAX_ON_TOP:
        ap.error(f"argument --max-on-top: {args.max_on_top} is more than {er.MAX_ON_TOP}")
    if args.trials == 0 and (args.no_sim or args.sim_seeds == 0):
        ap.error("nothing to evaluate: --trials 0 and no simulator piles")


def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    _check(ap, args)
    grid = TableGrid()
    configs = er.run_configs(not args.default_only)
    template = er.scoring_template()
    progress = not args.quiet
    cases = er.synthetic_cases(configs, args.trials, template, grid, progress)
    if not args.no_sim:
        cases += er.simulator_cases(
            configs, args.sim_seeds, template, grid, args.max_on_top, progress
        )
    if not cases:
        sys.stderr.write(
            "eval_registration.py: no case was evaluated (perception found no target in any pile)\n"
        )
        return 1
    print("\n".join(er.report_lines(cases, list(configs))))
    out, png = er.write_results(cases, args.json, args.plot)
    print(f"wrote {out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
