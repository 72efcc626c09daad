"""Scores RGB2D segmentation and TOPADJACENTREGION against the simulator's truth.

For every scenario file and trial k: the scenario with trial k's perturbation is built, settled
with the arm at its initial pose, and one camera frame is segmented by the Rgb2dSegmenter
system; the result is scored against truth/ (evaluation.perception) and printed as a table per
scenario, written as JSON, and drawn as one PNG per frame with --figures.

    python scripts/eval_perception.py --scenarios models/scenarios/*.yaml --trials 5 \\
        --json runs/perception/eval.json --plot runs/perception/summary.png \\
        --figures runs/perception/figures

Bad input (a missing or invalid scenario file, an unknown field, a bad number) is one line on
stderr and exit status 2.
"""

import dataclasses
import json
import sys

from pile_retrieval.cli.args import OneLineParser, integer, number, out_dir, out_file, print_error


def parse_args(argv=None):
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--scenarios",
        nargs="+",
        required=True,
        metavar="YAML",
        help="scenario files (models/scenarios/*.yaml)",
    )
    p.add_argument(
        "--trials",
        type=integer(1),
        default=5,
        help="perturbed trials per scenario, k = 0..N-1 (default 5)",
    )
    p.add_argument(
        "--json",
        type=out_file,
        default=None,
        metavar="PATH",
        help="write the rows and the summary here",
    )
    p.add_argument(
        "--figures",
        type=out_dir,
        default=None,
        metavar="DIR",
        help="write one PNG per frame here (camera image, regions, on-top graph)",
    )
    p.add_argument(
        "--plot",
        type=out_file,
        default=None,
        metavar="PNG",
        help="write the summary plot here (on-top errors by cause; precision and "
        "recall by bag count, with intervals)",
    )
    p.add_argument(
        "--settle",
        type=number(0.0),
        default=None,
        metavar="SECONDS",
        help="settling time before the frame (default: station.settle_time)",
    )
    p.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="override scenario fields in every scenario: a SegmenterConfig field by "
        "its name (depth_step_min=10: no depth refinement) or any scenario "
        "field by its dotted path (station.bag.cells=4)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def overrides_of(items) -> list:
    """The --set items as scenario overrides: a bare SegmenterConfig field name is the
    scenario's perception.<name>; a dotted path is taken as it is."""
    from pile_retrieval.systems.segmenter_config import SegmenterConfig

    fields = {f.name for f in dataclasses.fields(SegmenterConfig)}
    out = []
    for item in items:
        key = item.partition("=")[0].strip()
        out.append(f"perception.{item.strip()}" if key in fields else item)
    return out


def run(args) -> tuple:
    """(rows, summary) of every scenario and trial; ScenarioError on a bad scenario."""
    from tqdm import tqdm

    from pile_retrieval.diagrams.scenario import perturbed
    from pile_retrieval.diagrams.scenario_loader import load_scenario
    from pile_retrieval.evaluation import perception as ev

    overrides = overrides_of(args.set)
    scenarios = [load_scenario(p, overrides) for p in args.scenarios]
    # every trial's start drawn before the first frame: one that finds none is refused
    jobs = [(s, k, perturbed(s, k)) for s in scenarios for k in range(args.trials)]
    rows = []
    for base, k, s in tqdm(jobs, desc="frames", unit="frame", disable=args.quiet):
        row, frame, score = ev.evaluate_frame(s, base.name, k, args.settle)
        rows.append(row)
        if args.figures:
            ev.figure(args.figures / f"{base.name}_trial{k}.png", frame, score, s, k)
    return rows, ev.summary_of(rows)


def main(argv=None) -> int:
    args = parse_args(argv)
    from pile_retrieval.diagrams.scenario import ScenarioError
    from pile_retrieval.evaluation.perception import report

    try:
        for out in (args.json, args.plot):  # before the run, so that a bad path does not cost it
            if out:
                out.parent.mkdir(parents=True, exist_ok=True)
        rows, summary = run(args)
    except (ScenarioError, OSError) as e:
        return print_error(e)
    print(report(rows, summary))
    if args.json:
        args.json.write_text(json.dumps({"scenarios": rows, "summary": summary}, indent=1))
        print(f"wrote {args.json}")
    if args.plot:
        from pile_retrieval.evaluation.perception import summary_plot

        summary_plot(args.plot, rows, summary)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
