"""Writes DIR/report.md and DIR/report.png from a sweep's DIR/results.jsonl
(scripts/evaluate_planners.py): success with Wilson 95 % intervals, actions and regret against
the oracle with bootstrap intervals, the paired nbo - baseline difference, success and actions
by bag count and target cover (from the piles' piles.json), failure reasons and step times;
for sweeps that push, the pushes and yielding grasps and DIR/report_pushes.png (measured
against predicted push displacement).

    python scripts/report.py runs/eval_piles

Bad input is one line on stderr and exit status 2.
"""

import sys
from pathlib import Path

from pile_retrieval.cli.args import OneLineParser, out_dir, print_error


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "dir", type=out_dir, help="the sweep's output directory (holding results.jsonl)"
    )
    ap.add_argument("--title", default=None, help="the report's title (default: the directory)")
    args = ap.parse_args(argv)
    from pile_retrieval.evaluation import planners, report

    out = Path(args.dir)
    results, notes = planners.versioned(planners.load_results(out / "results.jsonl"))
    if not results:
        return print_error(f"{out / 'results.jsonl'}: no results to report")
    text = report.markdown(results, args.title or f"Sweep {out}")
    if notes:
        text += "\n" + "\n".join(f"Note: {n}." for n in notes) + "\n"
    (out / "report.md").write_text(text)
    report.plots(results, out / "report.png")
    written = [out / "report.md", out / "report.png"]
    if report.push_plot(results, out / "report_pushes.png"):
        written.append(out / "report_pushes.png")
    print((out / "report.md").read_text())
    print(f"wrote {', '.join(str(p) for p in written[:-1])} and {written[-1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
