"""Profile of one episode: where its wall time goes (build, plant steps and per-step systems,
perceive and plan by stage, writing), the Simulator's counts, and cProfile's top functions.

    pile-retrieval profile --scenario models/scenarios/four_square.yaml [--planner nbo]
                           [--trial K] [--set FIELD=VALUE ...] [--top 25] [--out DIR]

The episode runs as a sweep runs it: no recording, no figures. The split comes from the
episode's own clocks (episode.json's wall_split_s and the decisions' timing_ms): "plant steps
and per-step systems" is the simulation's wall time less the perceive-and-plan steps. cProfile
sees Python frames only, and Drake's C++ calls back into Python from inside a step: its own
times of C++ work are unreliable, so the project's functions are listed by cumulative time (the
C++ they call included). With --top 0 the episode runs without cProfile (its overhead is some
10 %).
"""

import cProfile
import io
import pstats
import re
import tempfile
from pathlib import Path

from pile_retrieval.cli.args import OneLineParser, integer, out_dir, print_error
from pile_retrieval.cli.run_episode import overrides_of


def split_rows(r: dict) -> list:
    """(stage, wall s) rows of episode result `r` (episode.json), in order."""
    split = r["wall_split_s"]
    timing = [d.get("timing_ms", {}) for d in r["decisions"]]

    def total(key):
        return sum(t.get(key, 0.0) for t in timing) / 1e3

    decide = total("decide_ms")
    return [
        ("build the diagram", split["build"]),
        ("plant steps and per-step systems", split["simulate"] - decide),
        (f"perceive and plan ({len(timing)} decisions)", decide),
        ("  of which segmentation", total("segmentation_ms")),
        ("  of which target estimate", total("registration_ms")),
        ("write the outputs", split["write"]),
        ("episode", r["wall_time_s"]),
    ]


def table(r: dict) -> str:
    """The split of `r` as a markdown table, and the Simulator's counts."""
    wall = r["wall_time_s"]
    lines = ["| stage | wall s | share |", "|---|---|---|"]
    lines += [f"| {name} | {s:.2f} | {100 * s / wall:.0f} % |" for name, s in split_rows(r)]
    n = r["simulator"]
    lines += [
        "",
        f"simulated {r['sim_time_s']:.2f} s in {r['wall_split_s']['simulate']:.2f} s of wall "
        f"(real-time factor {r['sim_time_s'] / max(r['wall_split_s']['simulate'], 1e-9):.2f}); "
        f"{n['steps']} steps, {n['unrestricted_updates']} unrestricted updates, "
        f"{n['discrete_updates']} discrete updates, {n['publishes']} publishes",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", required=True, help="scenario YAML")
    ap.add_argument("--planner", default=None, help="planner name (default: the scenario's)")
    ap.add_argument("--trial", type=integer(0), default=None, help="perturbed trial K")
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="overrides")
    ap.add_argument("--top", type=integer(0), default=25, help="cProfile rows (0: no cProfile)")
    ap.add_argument("--out", type=out_dir, default=None, help="episode folder (default: temporary)")
    ap.set_defaults(remove=None, seed=None, max_actions=None)  # run's overrides, unused here
    args = ap.parse_args(argv)

    from pile_retrieval.diagrams.episode_run import run_episode
    from pile_retrieval.diagrams.scenario import ScenarioError, perturbed
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    try:
        s = load_scenario(args.scenario, overrides_of(args))
    except ScenarioError as e:
        return print_error(e)
    if args.trial is not None:
        s = perturbed(s, args.trial)
    profiler = cProfile.Profile() if args.top else None
    with tempfile.TemporaryDirectory(prefix="profile_episode_") as tmp:
        run = dict(record=False, figures=False, progress=False, verbose=False, trial=args.trial)
        if profiler is not None:
            profiler.enable()
        r = run_episode(s, args.out or tmp, **run)
        if profiler is not None:
            profiler.disable()
    print(
        f"episode {s.name}, {r['planner']}: success={r['success']} actions={r['actions']}"
        f" ({r['reason']})\n"
    )
    print(table(r))
    if profiler is not None:
        out = io.StringIO()
        root = str(Path(__file__).resolve().parents[1])  # the project's own functions
        stats = pstats.Stats(profiler, stream=out).sort_stats("cumulative")
        stats.print_stats(re.escape(root), args.top)
        body = out.getvalue()
        print(
            f"\ncProfile, the project's top {args.top} functions by cumulative time (C++ they "
            f"call included):\n{body[body.find('   ncalls') :]}"
        )
    return 0
