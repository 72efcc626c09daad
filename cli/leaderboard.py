"""Writes a benchmark's leaderboard.md and leaderboard.png from results files of `bench`.

    pile-retrieval leaderboard runs/bench_v1_test/results.jsonl [more/results.jsonl ...] \\
        [--out DIR]

One row per planner (evaluation/leaderboard.py); the results of every file must carry one
suite hash and one split: a file of another is refused with one line naming it and both
hashes, exit status 2. The same (scenario, planner, trial) in two files: the later file wins.
"""

import sys
from pathlib import Path

from pile_retrieval.cli.args import OneLineParser, out_dir, print_error


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="+", help="results.jsonl files of `pile-retrieval bench`")
    ap.add_argument(
        "--out",
        type=out_dir,
        default=None,
        help="the folder to write leaderboard.md into (default: the first file's folder)",
    )
    args = ap.parse_args(argv)
    from pile_retrieval.evaluation import leaderboard, planners

    try:
        results, about = leaderboard.load_checked(args.results)
    except leaderboard.MixedResults as e:
        return print_error(e)
    by_key = {planners.key_of(r): r for r in results}
    written = leaderboard.write(
        list(by_key.values()), about, args.out or Path(args.results[0]).parent
    )
    print(written[0].read_text())
    print(f"wrote {written[0]} and {written[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
