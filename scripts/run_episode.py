#!/usr/bin/env python3
"""Runs one retrieval episode and writes DIR/episode.json, DIR/recording.html and one step figure
per decision, DIR/decision_<k>.png (paper Fig. 4 columns).

    python scripts/run_episode.py --scenario models/scenarios/hierarchical_line.yaml \
        --planner nbo --out runs/hierarchical_line
    python scripts/run_episode.py --scenario models/scenarios/four_square.yaml \
        --planner scripted --remove green,yellow,blue --out runs/four_square

--planner: nbo (Next Best Option, paper 000 Alg. 1), baseline (Alg. 6), oracle (fewest removals
from simulator ground truth), all three on the camera's perception (segmentation, target
estimate); scripted (ground-truth removal order, no perception).
--remove (scripted planner): bags to take off the pile, in order, before the target is carried
to the scenario's place. Without --remove the scripted planner removes, top first, the bags that
cover the target (footprint overlap and lying above it) as found from ground truth at each step.
--trial K perturbs the start as trial K of an evaluation (seed = scenario.seed + K).
Bad input (missing or invalid scenario file, unknown bag name) -> one line on stderr, exit 2.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", required=True, help="scenario YAML (models/scenarios/*.yaml)")
    ap.add_argument("--planner", default="scripted",
                    help="nbo, baseline, oracle or scripted (default: scripted)")
    ap.add_argument("--remove", default=None,
                    help="comma-separated bag names to remove first, in order (scripted planner;"
                         " default: the bags covering the target, top first)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    ap.add_argument("--trial", type=int, default=None,
                    help="perturb the start as trial K (seed = scenario seed + K)")
    ap.add_argument("--no-record", action="store_true", help="skip the Meshcat recording")
    ap.add_argument("--no-figures", action="store_true",
                    help="skip the per-decision step figures (decision_<k>.png)")
    ap.add_argument("--max-actions", type=int, default=15, help="action budget (default 15)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)

    import dataclasses

    from diagrams.scenario import ScenarioError, load_scenario, perturbed

    try:
        scenario = load_scenario(args.scenario)
        if args.seed is not None:
            scenario = dataclasses.replace(scenario, seed=args.seed)
        if args.trial is not None:
            scenario = perturbed(scenario, args.trial)
        remove = None
        if args.remove is not None:
            remove = [n.strip() for n in args.remove.split(",") if n.strip()]
        if args.max_actions < 1:
            raise ScenarioError(f"--max-actions must be >= 1, got {args.max_actions}")
        from diagrams.episode import PLANNERS, check_remove, run_episode
        if args.planner not in PLANNERS:
            raise ScenarioError(f"--planner {args.planner!r} is unknown; allowed: "
                                f"{', '.join(sorted(PLANNERS))}")
        if remove is not None:
            check_remove(scenario, remove)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        result = run_episode(scenario, planner=args.planner, remove=remove, out_dir=args.out,
                             seed=scenario.seed, record=not args.no_record,
                             progress=not args.quiet, max_actions=args.max_actions,
                             trial=args.trial, figures=not args.no_figures)
    except ScenarioError as e:  # e.g. a planner that cannot work on this scenario
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0 if result["success"] else 1


if __name__ == "__main__":
    sys.exit(main())
