"""Compares two sweeps of the same piles: where success, actions and the NBO - baseline
difference agree and where they differ (lumped against FEM bags, an ideal against a noisy
camera, two versions of a planner).

    pile-retrieval compare runs/fem_lumped runs/fem_fem --labels lumped,fem \\
        --out runs/fem_vs_lumped.md

Episodes are paired by scenario, planner and trial (evaluation/compare.py). Prints the
comparison and writes it to --out if given. Bad input is one line on stderr and exit status 2.
"""

import sys
from pathlib import Path

from pile_retrieval.cli.args import OneLineParser, out_file, print_error


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", help="the first sweep's directory (holding results.jsonl)")
    ap.add_argument("b", help="the second sweep's directory")
    ap.add_argument("--labels", default="A,B", help="the two sweeps' names (default A,B)")
    ap.add_argument("--title", default="Two sweeps compared", help="the comparison's title")
    ap.add_argument("--out", type=out_file, default=None, help="write the markdown here")
    args = ap.parse_args(argv)
    from pile_retrieval.evaluation import compare, planners

    labels = [s.strip() for s in args.labels.split(",")]
    if len(labels) != 2 or not all(labels):
        return print_error(f"--labels: give two names separated by a comma, got {args.labels!r}")
    sides = []
    for d in (args.a, args.b):
        results, _ = planners.versioned(planners.load_results(Path(d) / "results.jsonl"))
        if not results:
            return print_error(f"{Path(d) / 'results.jsonl'}: no results to compare")
        sides.append(results)
    if not compare.paired_episodes(*sides):
        return print_error(f"{args.a} and {args.b} share no episode (scenario, planner, trial)")
    text = compare.markdown(*sides, labels=labels, title=args.title)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
