"""The command lines of pile-retrieval: one module per verb, each with `main(argv) -> int`.
`pile-retrieval VERB [options]` (main below) and the thin `scripts/*.py` both call them."""

import importlib
import sys

# verb -> the module of pile_retrieval.cli that holds its main
VERBS = {
    "run": "run_episode",
    "sweep": "evaluate_planners",
    "report": "report",
    "compare": "compare",
    "bench": "bench",
    "chaos": "chaos_sweep",
    "leaderboard": "leaderboard",
    "piles": "make_piles",
    "perception": "eval_perception",
    "noise": "noise_report",
    "registration": "eval_registration",
    "grasp-metric": "evaluate_grasp_metric",
    "profile": "profile_episode",
    "bench-sim": "bench_sim",
    "bench-planner": "bench_planner",
    "bench-registration": "bench_registration",
    "bench-cpd": "bench_cpd",
    "bench-grasp-metric": "bench_grasp_metric",
}


def _module(verb: str):
    return importlib.import_module(f"{__name__}.{VERBS[verb]}")


def usage() -> str:
    width = max(map(len, VERBS))
    rows = [
        f"  {verb:<{width}}  {(_module(verb).__doc__ or '').strip().splitlines()[0]}"
        for verb in VERBS
    ]
    return (
        "usage: pile-retrieval VERB [options]   (pile-retrieval VERB --help for its options)"
        "\n\nverbs:\n" + "\n".join(rows) + "\n"
    )


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage(), end="")
        return 0 if argv else 2
    verb, rest = argv[0], argv[1:]
    if verb not in VERBS:
        print(f"error: unknown verb {verb!r}; allowed verbs: {', '.join(VERBS)}", file=sys.stderr)
        return 2
    return _module(verb).main(rest)
