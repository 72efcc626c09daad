"""Two sweeps of the same piles side by side (A and B: lumped and FEM bags, an ideal and a noisy
camera, two versions of a planner): where their outcomes agree and where they differ.

Episodes are paired by (scenario, planner, trial). Per planner: success in each with Wilson
intervals and how often the two agree; actions on the episodes both retrieved, each sweep's
mean and the paired B - A difference with its bootstrap interval; wall time per episode. Then
the paired NBO - baseline actions within each sweep, and whether the two sweeps agree on its
sign. Every episode whose success or action count differs is listed.
"""

import numpy as np

from pile_retrieval.evaluation import report
from pile_retrieval.evaluation.planners import key_of
from pile_retrieval.evaluation.report import interval as _ci

__all__ = ["paired_episodes", "planner_rows", "planner_difference", "differing", "markdown"]


def paired_episodes(a: list, b: list) -> dict:
    """{(scenario, planner, trial): (result in a, result in b)} of the episodes in both."""
    by_a = {key_of(r): r for r in a}
    return {key_of(r): (by_a[key_of(r)], r) for r in b if key_of(r) in by_a}


def _ok(r) -> bool:
    return bool(r.get("success"))


def planner_rows(pairs: dict) -> list:
    """One row per planner over its paired episodes."""
    rows = []
    for planner in sorted({k[1] for k in pairs}):
        ps = [v for k, v in pairs.items() if k[1] == planner]
        both = [(ra, rb) for ra, rb in ps if _ok(ra) and _ok(rb)]
        sa, sb = sum(_ok(ra) for ra, _ in ps), sum(_ok(rb) for _, rb in ps)
        rows.append(
            {
                "planner": planner,
                "n": len(ps),
                "success": (sa, sb),
                "wilson": (report.wilson(sa, len(ps)), report.wilson(sb, len(ps))),
                "success_agree": sum(_ok(ra) == _ok(rb) for ra, rb in ps),
                "both": len(both),
                "actions": (
                    report.bootstrap_ci([ra["actions"] for ra, _ in both]),
                    report.bootstrap_ci([rb["actions"] for _, rb in both]),
                ),
                "actions_b_minus_a": report.bootstrap_ci(
                    [rb["actions"] - ra["actions"] for ra, rb in both], seed=3
                ),
                "actions_same": sum(ra["actions"] == rb["actions"] for ra, rb in both),
                "wall_s": tuple(
                    float(np.mean([r[i].get("wall_time_s", np.nan) for r in ps])) if ps else np.nan
                    for i in (0, 1)
                ),
            }
        )
    return rows


def planner_difference(pairs: dict, a: str = "nbo", b: str = "baseline") -> dict:
    """report.paired(a, b) within each sweep over the piles paired in both sweeps."""
    keep = {(k[0], k[2]) for k in pairs if k[1] == a} & {(k[0], k[2]) for k in pairs if k[1] == b}
    side = [[v[i] for k, v in pairs.items() if (k[0], k[2]) in keep] for i in (0, 1)]
    return {"A": report.paired(side[0], a, b), "B": report.paired(side[1], a, b)}


def differing(pairs: dict) -> list:
    """[(key, result a, result b)] of the episodes whose success or action count differs."""
    return [
        (k, ra, rb)
        for k, (ra, rb) in sorted(pairs.items())
        if _ok(ra) != _ok(rb) or ra.get("actions") != rb.get("actions")
    ]


def _pct(w) -> str:
    return f"{100 * w[0]:.0f}-{100 * w[1]:.0f} %"


def markdown(a: list, b: list, labels=("A", "B"), title: str = "Two sweeps compared") -> str:
    la, lb = labels
    pairs = paired_episodes(a, b)
    lines = [
        f"# {title}",
        "",
        f"A = {la}, B = {lb}: {len(pairs)} episodes in both ({len(a)} in A, {len(b)} in B), "
        f"{len({(k[0], k[2]) for k in pairs})} piles. Intervals are 95 %: Wilson for success, "
        "bootstrap otherwise.",
        "",
        f"| planner | paired | success {la} | success {lb} | success agrees | actions {la} | "
        f"actions {lb} | {lb} - {la} (paired) | same actions | wall s/episode {la} / {lb} |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in planner_rows(pairs):
        (sa, sb), (wa, wb), (aa, ab) = r["success"], r["wilson"], r["actions"]
        lines.append(
            f"| {r['planner']} | {r['n']} | {sa}/{r['n']} ({_pct(wa)}) | {sb}/{r['n']} "
            f"({_pct(wb)}) | {r['success_agree']}/{r['n']} | {_ci(aa)} | {_ci(ab)} | "
            f"{_ci(r['actions_b_minus_a'])} (n={r['both']}) | {r['actions_same']}/{r['both']} | "
            f"{r['wall_s'][0]:.0f} / {r['wall_s'][1]:.0f} |"
        )
    d = planner_difference(pairs)
    if d["A"]["actions_n"] or d["B"]["actions_n"]:
        da, db = d["A"]["actions"], d["B"]["actions"]
        signs = [np.sign(t[0]) if t[1] * t[2] > 0 else 0 for t in (da, db)]
        lines += [
            "",
            "NBO - baseline actions, on the piles both retrieved, within each sweep:",
            "",
            f"- {la}: {_ci(da)} (n={d['A']['actions_n']})",
            f"- {lb}: {_ci(db)} (n={d['B']['actions_n']})",
            "- the two agree"
            + (
                " (both intervals on the same side of 0, or both across it)"
                if signs[0] == signs[1]
                else " NOT: one interval excludes 0 and the other does not, or they lie on "
                "opposite sides"
            ),
        ]
    diff = differing(pairs)
    lines += ["", f"## Episodes that differ ({len(diff)})", ""]
    if diff:
        lines += [f"| scenario | planner | trial | {la} | {lb} |", "|---|---|---|---|---|"]
        for (scen, planner, trial), ra, rb in diff:
            lines.append(f"| {scen} | {planner} | {trial} | {_episode(ra)} | {_episode(rb)} |")
    return "\n".join(lines) + "\n"


def _episode(r: dict) -> str:
    what = f"{r.get('actions')} actions" if _ok(r) else f"failed: {r.get('reason', '?')}"
    return what.replace("|", "/")
