"""The leaderboard of a benchmark suite's results (pile-retrieval bench, pile-retrieval
leaderboard): one row per planner, from results lines that carry the suite's name, content hash,
split and the code's version (evaluation/suites.py).

Per planner: success with its Wilson 95 % interval; actions (successful episodes) and regret
against the oracle with bootstrap 95 % intervals (evaluation/report.planner_rows); the paired
difference in actions to NBO on the piles both retrieved (report.paired); task-grasp success
on the piles whose target has a task (Wilson); the mean time per decision (the decisions'
decide_ms: render, perception and planning) with its bootstrap interval; the code versions its
episodes ran. The planners are ranked by success, then by fewer actions; the oracle, which reads
the simulator's truth, is a reference listed last. Results of different suite hashes or splits
are refused (MixedResults), never ranked together.
"""

from pathlib import Path

from pile_retrieval.evaluation import report
from pile_retrieval.evaluation.planners import load_results, versioned
from pile_retrieval.evaluation.report import interval as _ci

# The fields bench adds to every results line.
SUITE_FIELDS = ("suite", "suite_hash", "split", "code_version")


class MixedResults(ValueError):
    """Results that cannot be ranked together; the message is one line naming the file."""


def check_one_suite(files: list) -> dict:
    """{suite, suite_hash, split} shared by every results line of `files` [(path, results)];
    raises MixedResults naming the file and both hashes (or splits) where they differ, or the
    file whose lines carry no suite hash."""
    first = None
    for path, results in files:
        for r in results:
            if not r.get("suite_hash"):
                raise MixedResults(
                    f"{path}: a result ({r.get('scenario')}, {r.get('planner')}, trial "
                    f"{r.get('trial')}) carries no suite hash: not a benchmark's results"
                )
            this = {k: r.get(k) for k in ("suite", "suite_hash", "split")}
            if first is None:
                first, first_path = this, path
                continue
            if this["suite_hash"] != first["suite_hash"]:
                raise MixedResults(
                    f"{path}: results of suite {this['suite']} hash {this['suite_hash']} "
                    f"cannot be ranked with those of suite {first['suite']} hash "
                    f"{first['suite_hash']} ({first_path})"
                )
            if this["split"] != first["split"]:
                raise MixedResults(
                    f"{path}: results of split {this['split']} cannot be ranked with those of "
                    f"split {first['split']} ({first_path})"
                )
    if first is None:
        raise MixedResults(f"{', '.join(str(p) for p, _ in files)}: no results")
    return first


def load_checked(paths) -> tuple:
    """(the results of every file, {suite, suite_hash, split}); raises MixedResults."""
    files = [(Path(p), load_results(p)) for p in paths]
    for p, results in files:
        if not results:
            raise MixedResults(f"{p}: no results (missing or empty)")
    about = check_one_suite(files)
    results, _ = versioned([r for _, results in files for r in results])
    return results, about


def _decide_ms(results) -> list:
    return [
        d["timing_ms"]["decide_ms"]
        for r in results
        for d in r.get("decisions") or []
        if (d.get("timing_ms") or {}).get("decide_ms") is not None
    ]


def rows(results: list) -> list:
    """One dict per planner, in the leaderboard's order (see the module docstring)."""
    per = report.by_planner(results)
    base = {row["planner"]: row for row in report.planner_rows(results)}
    out = []
    for planner, row in base.items():
        rs = list(per[planner].values())
        tasked = [r for r in rs if r.get("task")]
        task_ok = sum(1 for r in tasked if r.get("task_grasp_success"))
        pr = report.paired(results, planner, "nbo") if planner != "nbo" and "nbo" in per else None
        out.append(
            {
                **row,
                "label": report.planner_label(planner, results),
                "vs_nbo": None if pr is None else pr["actions"],
                "vs_nbo_n": 0 if pr is None else pr["actions_n"],
                "task_n": len(tasked),
                "task_grasps": task_ok,
                "task_wilson": report.wilson(task_ok, len(tasked)),
                "decide_ms": report.bootstrap_ci(_decide_ms(rs), seed=5),
                "decisions": len(_decide_ms(rs)),
                "versions": sorted({str(r.get("code_version") or "unknown") for r in rs}),
            }
        )

    def rank(row):
        actions = row["actions"][0]
        return (
            row["planner"] == "oracle",
            -row["rate"],
            actions if actions == actions else float("inf"),  # NaN: no success
            row["planner"],
        )

    return sorted(out, key=rank)


def _pct(t) -> str:
    return "-" if t[0] != t[0] else f"{100 * t[0]:.1f}-{100 * t[1]:.1f} %"


def markdown(results: list, about: dict) -> str:
    """leaderboard.md: the suite, its hash and split, and one row per planner."""
    piles = {(r["scenario"], int(r["trial"])) for r in results}
    lines = [
        f"# Leaderboard: suite {about['suite']}, split {about['split']}",
        "",
        f"Suite hash `{about['suite_hash']}`; {len(piles)} piles (scenario and trial), "
        f"{len(results)} episodes. Intervals are 95 %: Wilson score for success rates, "
        f"percentile bootstrap ({report.BOOTSTRAP} resamples) for means. Ranked by success, "
        "then by fewer actions; the oracle reads the simulator's truth and is a reference.",
        "",
        "| # | planner | episodes | success | 95 % CI | actions (successes) | regret vs oracle "
        "| actions - NBO (paired) | task-grasp success | ms per decision | errors | code version |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    place, board = 0, rows(results)
    for row in board:
        place += row["planner"] != "oracle"
        vs = "-" if row["vs_nbo"] is None else f"{_ci(row['vs_nbo'])} (n={row['vs_nbo_n']})"
        task = (
            "-"
            if not row["task_n"]
            else f"{row['task_grasps']}/{row['task_n']} ({_pct(row['task_wilson'])})"
        )
        lines.append(
            f"| {'-' if row['planner'] == 'oracle' else place} | {row['label']} | {row['n']} | "
            f"{row['successes']}/{row['n']} ({100 * row['rate']:.1f} %) | "
            f"{_pct(row['wilson'])} | {_ci(row['actions'])} | "
            f"{_ci(row['regret'])} (n={row['regret_n']}) | {vs} | {task} | "
            f"{_ci(row['decide_ms'], 0)} (n={row['decisions']}) | {row['errors']} | "
            f"{', '.join(row['versions'])} |"
        )
    short = [f"{r['label']} ran {r['n']} of {len(piles)}" for r in board if r["n"] < len(piles)]
    if short:
        lines += ["", f"Incomplete (not comparable on every pile): {'; '.join(short)} piles."]
    lines += [
        "",
        "Actions are an episode's actions, over the episodes that retrieved the target. "
        "Regret is actions - the oracle's actions on the piles both retrieved (n counts them); "
        "actions - NBO is the same difference to NBO, pile by pile. Task-grasp success counts "
        "the piles whose target has a task (judged by the simulator: the pads held the task's "
        "part throughout the lift). A time per decision is the render, perception and planning "
        "of one decision.",
    ]
    return "\n".join(lines) + "\n"


def write(results: list, about: dict, out_dir) -> list:
    """Writes out_dir/leaderboard.md and leaderboard.png (report.plots); returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md, png = out / "leaderboard.md", out / "leaderboard.png"
    md.write_text(markdown(results, about))
    report.plots(results, png)
    return [md, png]
