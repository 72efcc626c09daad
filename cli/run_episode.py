"""Runs one retrieval episode and writes DIR/episode.json, DIR/scenario.yaml (the resolved
scenario, which reproduces the run), DIR/recording.html and one step figure per decision,
DIR/decision_<k>.png (paper Fig. 4 columns).

    python scripts/run_episode.py --scenario models/scenarios/hierarchical_line.yaml \\
        --planner nbo --out runs/hierarchical_line
    python scripts/run_episode.py --scenario models/scenarios/four_square.yaml \\
        --planner scripted --remove green,orange,yellow,blue --out runs/four_square
    python scripts/run_episode.py --scenario runs/hierarchical_line/scenario.yaml --out runs/again

Bad input (a missing or invalid scenario file, an unknown bag or field) is one line on stderr
and exit status 2; an episode that fails to retrieve the target exits 1.
"""

import json
import sys
from pathlib import Path

from pile_retrieval.cli.args import OneLineParser, integer, out_dir, print_error


def parse_args(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--scenario",
        required=True,
        help="scenario YAML (models/scenarios/*.yaml, or the scenario.yaml an earlier run wrote)",
    )
    ap.add_argument(
        "--planner",
        default=None,
        help="nbo (Next Best Option, paper 000 Alg. 1), baseline (Alg. 6), random (a free "
        "graspable region drawn at random), oracle (fewest removals, from the simulator's "
        "truth), scripted (removes --remove in order, from the simulator's truth), or a "
        "plug-in: package.module:Class, path/to/file.py:Class (relative to the working "
        "directory) or an entry point of pile_retrieval.planners; default: the scenario's "
        "planner.name",
    )
    ap.add_argument(
        "--remove",
        default=None,
        help="scripted planner: comma-separated bags to take off first, in order "
        "(default: the bags covering the target, top first)",
    )
    ap.add_argument("--out", required=True, type=out_dir, help="output directory")
    ap.add_argument("--seed", type=integer(0), default=None, help="override the scenario's seed")
    ap.add_argument(
        "--trial",
        type=int,
        default=None,
        help="perturb the start as trial K of an evaluation (seed = scenario seed + K)",
    )
    ap.add_argument(
        "--max-actions",
        type=int,
        default=None,
        help="action budget (supervisor.max_actions; default 15)",
    )
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="override any scenario field, e.g. station.time_step=0.002 "
        "planner.config.bbox_cost=removals perception.on_top_min_dz=0.02",
    )
    ap.add_argument("--no-record", action="store_true", help="skip the Meshcat recording")
    ap.add_argument(
        "--no-figures",
        action="store_true",
        help="skip the per-decision step figures (decision_<k>.png)",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap.parse_args(argv)


def overrides_of(args) -> list:
    """The command line's scenario overrides, as FIELD=VALUE strings."""
    from pile_retrieval.diagrams.plugins import absolute_name

    out = list(args.set)
    if args.planner is not None:  # a file relative to where it is typed, quoted for YAML
        out.append(f"planner.name={json.dumps(absolute_name(args.planner, Path.cwd()))}")
    if args.remove is not None:
        names = [n.strip() for n in args.remove.split(",") if n.strip()]
        # Quoted: a bag named off or 007 stays a name, not YAML's false or 7.
        out.append(f"planner.remove=[{', '.join(json.dumps(n) for n in names)}]")
    if args.seed is not None:
        out.append(f"seed={args.seed}")
    if args.max_actions is not None:
        out.append(f"supervisor.max_actions={args.max_actions}")
    return out


def main(argv=None) -> int:
    args = parse_args(argv)
    from pile_retrieval.diagrams.scenario import ScenarioError, perturbed
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    try:  # a negative --trial is bad input like a bad scenario: one line, status 2, returned
        if args.trial is not None and args.trial < 0:
            raise ScenarioError(f"argument --trial: must be an integer >= 0, got {args.trial}")
        scenario = load_scenario(args.scenario, overrides_of(args))
        if args.trial is not None:
            scenario = perturbed(scenario, args.trial)
        from pile_retrieval.diagrams.episode_run import run_episode

        result = run_episode(
            scenario,
            out_dir=args.out,
            record=not args.no_record,
            figures=not args.no_figures,
            progress=not args.quiet,
            trial=args.trial,
        )
    except ScenarioError as e:
        return print_error(e)
    return 0 if result["success"] else 1


if __name__ == "__main__":
    sys.exit(main())
