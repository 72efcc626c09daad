"""The report of a planner sweep (scripts/report.py): what results.jsonl says, with how sure it is.

    success per planner                     with Wilson 95 % score intervals
    actions per planner, regret vs oracle   over the successful episodes, bootstrap 95 % CIs
    paired nbo - baseline per pile          actions where both succeeded, success otherwise
    success and actions vs bag count and vs how hidden the target was (piles.json from
                                            scripts/make_piles.py, when the piles have one)
    failure reasons, counted                the episodes' "reason", with numbers taken out
    time per perceive / plan step           the decisions' decide_ms
    pushes and yielding grasps per planner  (results with "pushes"): per episode, bootstrap CIs;
                                            the push outcomes; predicted against measured push
                                            displacement (the push records)
    stuck episodes                          the failed ones whose reason says no region has a
                                            valid grasp

The Wilson intervals come from scipy.stats.binomtest, the bootstrap from numpy's seeded
generator, so a rerun on the same results gives the same report.
"""

import math
import re
from pathlib import Path

import numpy as np
from scipy import stats

from pile_retrieval.diagrams.plugins import short_name
from pile_retrieval.evaluation.results_file import read_piles_json

BOOTSTRAP = 10000


def wilson(successes: int, n: int) -> tuple:
    """Wilson score 95 % interval of a binomial proportion (scipy.stats.binomtest): (low, high)."""
    if n == 0:
        return (float("nan"), float("nan"))
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def bootstrap_ci(values, seed: int = 0, n: int = BOOTSTRAP) -> tuple:
    """(mean, low, high): the mean and the percentile bootstrap 95 % interval of the mean."""
    v = np.asarray(values, float)
    if len(v) == 0:
        return (float("nan"),) * 3
    if len(v) == 1:
        return (float(v[0]),) * 3
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), size=(n, len(v)))].mean(axis=1)
    return (float(v.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


def ratio_ci(numerators, denominators, seed: int = 0, n: int = BOOTSTRAP) -> tuple:
    """(ratio, low, high): sum(numerators) / sum(denominators) and its percentile bootstrap 95 %
    interval, resampling the (numerator, denominator) pairs (one per frame or pile: a cluster
    bootstrap of a pooled rate such as precision); NaN without a denominator."""
    num, den = np.asarray(numerators, float), np.asarray(denominators, float)
    if den.sum() <= 0:
        return (float("nan"),) * 3
    idx = np.random.default_rng(seed).integers(0, len(den), size=(n, len(den)))
    d = den[idx].sum(axis=1)
    r = num[idx].sum(axis=1)[d > 0] / d[d > 0]
    return (
        float(num.sum() / den.sum()),
        float(np.percentile(r, 2.5)),
        float(np.percentile(r, 97.5)),
    )


def by_planner(results: list) -> dict:
    """planner -> {pile key (scenario, trial): result}."""
    out = {}
    for r in results:
        out.setdefault(r["planner"], {})[(r["scenario"], int(r["trial"]))] = r
    return out


def _ok(r) -> bool:
    return bool(r.get("success")) and r.get("actions") is not None


def _ordered(per: dict) -> list:
    """The planners of by_planner's dict: baseline, nbo, oracle, then the others by name."""
    known = ("baseline", "nbo", "oracle")
    return sorted(per, key=lambda p: (known.index(p) if p in known else 9, p))


def planner_rows(results: list) -> list:
    """One row per planner: n, successes, rate and its Wilson interval, actions and regret
    (against the oracle on the piles both succeeded on) with bootstrap intervals."""
    per = by_planner(results)
    oracle = per.get("oracle", {})
    rows = []
    for planner in _ordered(per):
        rs = per[planner]
        ok = {k: r for k, r in rs.items() if _ok(r)}
        regret = [
            r["actions"] - oracle[k]["actions"]
            for k, r in ok.items()
            if k in oracle and _ok(oracle[k])
        ]
        rows.append(
            {
                "planner": planner,
                "n": len(rs),
                "successes": len(ok),
                "rate": len(ok) / len(rs) if rs else float("nan"),
                "wilson": wilson(len(ok), len(rs)),
                "actions": bootstrap_ci([r["actions"] for r in ok.values()]),
                "regret": bootstrap_ci(regret),
                "regret_n": len(regret),
                "errors": sum(1 for r in rs.values() if r.get("error")),
            }
        )
    return rows


def paired(results: list, a: str = "nbo", b: str = "baseline") -> dict:
    """a - b on the same piles: actions where both succeeded (bootstrap CI), success (the
    difference of the paired indicators, bootstrap CI), and how often a did better."""
    per = by_planner(results)
    A, B = per.get(a, {}), per.get(b, {})
    both = [k for k in A if k in B]
    acts = [A[k]["actions"] - B[k]["actions"] for k in both if _ok(A[k]) and _ok(B[k])]
    succ = [float(_ok(A[k])) - float(_ok(B[k])) for k in both]
    return {
        "a": a,
        "b": b,
        "piles": len(both),
        "actions_n": len(acts),
        "actions": bootstrap_ci(acts, seed=1),
        "success": bootstrap_ci(succ, seed=2),
        "fewer": sum(d < 0 for d in acts),
        "more": sum(d > 0 for d in acts),
        "same": sum(d == 0 for d in acts),
    }


def reason_class(reason: str) -> str:
    """The episode's reason with its particulars (numbers, names in quotes) taken out."""
    r = re.sub(r"\(.*?\)", "(..)", str(reason))
    r = re.sub(r"'[^']*'|\[[^\]]*\]", "..", r)
    return re.sub(r"\d+(\.\d+)?", "N", r)[:90]


def failure_reasons(results: list) -> dict:
    """planner -> {reason class: count} over the episodes that did not succeed."""
    out = {}
    for r in results:
        if not _ok(r):
            c = out.setdefault(r["planner"], {})
            key = reason_class(r.get("reason", ""))
            c[key] = c.get(key, 0) + 1
    return out


def step_times(results: list) -> dict:
    """planner -> (median, 90th percentile, n) of decide_ms over all decisions, ms."""
    out = {}
    for planner, rs in by_planner(results).items():
        ms = [
            d["timing_ms"]["decide_ms"]
            for r in rs.values()
            for d in r.get("decisions", [])
            if (d.get("timing_ms") or {}).get("decide_ms") is not None
        ]
        if ms:
            out[planner] = (float(np.median(ms)), float(np.percentile(ms, 90)), len(ms))
    return out


def pile_info(results: list) -> dict:
    """(scenario name) -> {"bags", "target_hidden"[, "kind"]} from each results line's
    piles.json (beside its scenario file), when there is one."""
    out, read = {}, set()
    for r in results:
        d = Path(r.get("scenario_path", "")).parent
        if d in read or not (d / "piles.json").exists():
            continue
        read.add(d)
        for row in read_piles_json(d / "piles.json"):
            name = (d / row["file"]).stem
            out[f"pile_{row['seed']}_{row['index']:03d}"] = row
            if "kind" in row:  # a packed pile's scenario name carries its kind
                out[f"pile_{row['kind']}_{row['seed']}_{row['index']:03d}"] = row
            out[name] = row
    return out


def by_kind(results: list, info: dict) -> dict:
    """planner -> {packed layout kind: (piles, successes, mean actions over successes)}."""
    out: dict = {}
    for planner, rs in by_planner(results).items():
        kinds: dict = {}
        for (scen, _), r in rs.items():
            kind = info.get(scen, {}).get("kind")
            if kind is not None:
                kinds.setdefault(kind, []).append(r)
        out[planner] = {
            k: (len(v), sum(map(_ok, v)), np.mean([r["actions"] for r in v if _ok(r)] or [np.nan]))
            for k, v in sorted(kinds.items())
        }
    return {p: v for p, v in out.items() if v}


def layout_markdown(results: list, info: dict) -> list:
    """The "By layout" section (packed piles: piles.json names each pile's kind), or none."""
    rows = by_kind(results, info)
    if not rows:
        return []
    lines = ["", "## By layout", "", "| planner | layout | piles | success | actions |"]
    lines.append("|---|---|---|---|---|")
    for planner, kinds in sorted(rows.items()):
        for kind, (n, ok, acts) in kinds.items():
            lines.append(f"| {planner} | {kind} | {n} | {ok}/{n} | {_f(acts, 1)} |")
    return lines


def binned(results: list, info: dict, key: str, edges) -> dict:
    """planner -> [(lo, hi, n, success rate, mean actions over successes)] by info[key]."""
    out = {}
    for planner, rs in by_planner(results).items():
        rows = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = [
                r
                for (scen, _), r in rs.items()
                if scen in info and lo <= info[scen].get(key, -1) < hi
            ]
            ok = [r for r in sel if _ok(r)]
            rows.append(
                (
                    lo,
                    hi,
                    len(sel),
                    len(ok) / len(sel) if sel else float("nan"),
                    float(np.mean([r["actions"] for r in ok])) if ok else float("nan"),
                )
            )
        out[planner] = rows
    return out


# ---------------------------------------------------------------------------------------------
# Pushes and yielding grasps (episode.json's "pushes", "yielding_grasps" and push records).

# The reason of an episode that ended with no grasp left to try (systems/baseline.py, nbo).
STUCK = "no region has a valid grasp"
# The oracle's label when it made no push: it retrieves by grasps alone.
ORACLE_BOUND = "oracle (grasp-only bound: it does not push)"
# Pushes predicted to move less than this along their direction (blocked ones: 0) are left out
# of the measured / predicted ratio, m.
RATIO_MIN_PREDICTED = 0.002
PUSH_OUTCOMES = ("done", "blocked", "unreachable")


def has_pushes(results: list) -> bool:
    """Whether any result comes from episodes that could push (has "pushes" or
    "yielding_grasps"); older results have neither and get the report they always had."""
    return any("pushes" in r or "yielding_grasps" in r for r in results)


def _push_records(r: dict) -> list:
    return [a for a in r.get("records") or [] if a.get("kind") == "push"]


def push_rows(results: list) -> list:
    """One row per planner (planner_rows' order): pushes and yielding grasps per episode (a
    result without the keys counts 0) with bootstrap 95 % intervals over all its episodes,
    their totals, and the push records' outcomes counted."""
    per = by_planner(results)
    rows = []
    for planner in _ordered(per):
        rs = list(per[planner].values())
        pushes = [int(r.get("pushes") or 0) for r in rs]
        yielding = [int(r.get("yielding_grasps") or 0) for r in rs]
        outcomes = dict.fromkeys(PUSH_OUTCOMES, 0)
        for a in (a for r in rs for a in _push_records(r)):
            outcomes[a.get("outcome")] = outcomes.get(a.get("outcome"), 0) + 1
        rows.append(
            {
                "planner": planner,
                "n": len(rs),
                "pushes": bootstrap_ci(pushes, seed=3),
                "pushes_total": sum(pushes),
                "outcomes": outcomes,
                "yielding": bootstrap_ci(yielding, seed=4),
                "yielding_total": sum(yielding),
            }
        )
    return rows


def planner_label(planner: str, results: list) -> str:
    """The planner's name in the tables (a plug-in's file without its folder); ORACLE_BOUND for
    an oracle that made no push among results that could push."""
    if planner != "oracle" or not has_pushes(results):
        return short_name(planner)
    made = sum(int(r.get("pushes") or 0) for r in results if r["planner"] == "oracle")
    return ORACLE_BOUND if made == 0 else planner


def push_displacements(results: list) -> dict:
    """planner -> (N, 3, 2) array of the push records with both displacements: the predicted
    displacement, the measured one (m, W's xy) and the push's unit direction."""
    out = {}
    for r in results:
        for a in _push_records(r):
            p = a.get("push") or {}
            pred, meas = p.get("predicted_displacement"), p.get("measured_displacement")
            d = np.asarray(p.get("direction") or (0.0, 0.0), float)
            if pred is None or meas is None or np.linalg.norm(d) == 0:
                continue
            out.setdefault(r["planner"], []).append([pred, meas, d / np.linalg.norm(d)])
    return {k: np.asarray(v, float).reshape(-1, 3, 2) for k, v in out.items()}


def displacement_stats(rows: np.ndarray) -> dict:
    """Of push_displacements' rows: n; the mean and the 90th percentile of |measured -
    predicted| (cm); the mean of measured / predicted along the direction over the ratio_n
    pushes predicted to move at least RATIO_MIN_PREDICTED along it."""
    rows = np.asarray(rows, float).reshape(-1, 3, 2)
    if not len(rows):
        nan = float("nan")
        return {"n": 0, "mean_cm": nan, "p90_cm": nan, "ratio": nan, "ratio_n": 0}
    err = 100 * np.linalg.norm(rows[:, 1] - rows[:, 0], axis=1)
    pred, meas = (np.einsum("ij,ij->i", rows[:, m], rows[:, 2]) for m in (0, 1))
    keep = pred >= RATIO_MIN_PREDICTED
    return {
        "n": len(rows),
        "mean_cm": float(err.mean()),
        "p90_cm": float(np.percentile(err, 90)),
        "ratio": float(np.mean(meas[keep] / pred[keep])) if keep.any() else float("nan"),
        "ratio_n": int(keep.sum()),
    }


def stuck_episodes(results: list) -> dict:
    """planner -> (stuck, failed, episodes): the failed episodes (the target not at its place,
    so bags remained) whose reason contains STUCK."""
    out = {}
    for planner, rs in by_planner(results).items():
        failed = [r for r in rs.values() if not _ok(r)]
        stuck = sum(STUCK in str(r.get("reason", "")) for r in failed)
        out[planner] = (stuck, len(failed), len(rs))
    return out


def push_markdown(results: list) -> list:
    """The report's lines on pushes and yielding grasps (only for results that could push)."""
    lines = [
        "",
        "## Pushes and yielding grasps, per episode",
        "",
        "| planner | episodes | pushes / episode | push outcomes done / blocked / unreachable "
        "| yielding grasps / episode |",
        "|---|---|---|---|---|",
    ]
    for r in push_rows(results):
        o = r["outcomes"]
        lines.append(
            f"| {planner_label(r['planner'], results)} | {r['n']} | {_ci(r['pushes'])} "
            f"(total {r['pushes_total']}) | {' / '.join(str(o[k]) for k in PUSH_OUTCOMES)} | "
            f"{_ci(r['yielding'])} (total {r['yielding_total']}) |"
        )
    lines += [
        "",
        "## Push displacement, predicted against measured",
        "",
        "The pushed region's centroid shift in the next image against the 2-D prediction, over "
        "the pushes that have both; the ratio along the push direction leaves out pushes "
        f"predicted to move less than {100 * RATIO_MIN_PREDICTED:g} cm (blocked ones).",
        "",
        "| planner | pushes | abs(measured - predicted) mean cm | p90 cm | "
        "measured / predicted along the push |",
        "|---|---|---|---|---|",
    ]
    for planner, rows in sorted(push_displacements(results).items()):
        s = displacement_stats(rows)
        lines.append(
            f"| {planner_label(planner, results)} | {s['n']} | {_f(s['mean_cm'])} | "
            f"{_f(s['p90_cm'])} | {_f(s['ratio'])} (n={s['ratio_n']}) |"
        )
    return lines


def _f(v, d=2):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{d}f}"


def _ci(t, d=2):
    return f"{_f(t[0], d)} [{_f(t[1], d)}, {_f(t[2], d)}]"


def interval(t, digits: int = 2) -> str:
    """'mean [low, high]' of a (mean, low, high) triple (bootstrap_ci, ratio_ci); '-' for a
    missing or NaN mean."""
    if t is None or t[0] is None or t[0] != t[0]:
        return "-"
    return f"{t[0]:.{digits}f} [{t[1]:.{digits}f}, {t[2]:.{digits}f}]"


def markdown(results: list, title: str) -> str:
    rows = planner_rows(results)
    lines = [
        f"# {title}",
        "",
        f"{len(results)} episodes, "
        f"{len({(r['scenario'], int(r['trial'])) for r in results})} piles. "
        "Intervals are 95 %: Wilson score for success, percentile bootstrap "
        f"({BOOTSTRAP} resamples) for means.",
        "",
        "| planner | episodes | success | 95 % CI | actions (successes) | regret vs oracle | "
        "errors |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {planner_label(r['planner'], results)} | {r['n']} | {r['successes']}/{r['n']} "
            f"({100 * r['rate']:.1f} %) | {100 * r['wilson'][0]:.1f}-"
            f"{100 * r['wilson'][1]:.1f} % | {_ci(r['actions'])} | "
            f"{_ci(r['regret'])} (n={r['regret_n']}) | {r['errors']} |"
        )
    lines += [
        "",
        "Regret vs oracle is computed only on the piles where the oracle succeeded (and the "
        "planner too): n counts them.",
    ]
    pr = paired(results)
    lines += [
        "",
        "## Paired nbo - baseline, pile by pile",
        "",
        f"- actions, on the {pr['actions_n']} piles both retrieved: mean "
        f"{_ci(pr['actions'])}; NBO fewer on {pr['fewer']}, the same on {pr['same']}, "
        f"more on {pr['more']}",
        f"- success, on {pr['piles']} piles: mean difference {_ci(pr['success'], 3)}",
    ]
    lines += ["", "## Failure reasons", ""]
    for planner, c in sorted(failure_reasons(results).items()):
        lines.append(
            f"- {planner}: "
            + "; ".join(f"{v} x {k}" for k, v in sorted(c.items(), key=lambda kv: -kv[1]))
        )
    lines += [
        "",
        "## Time per perceive-and-plan step (render, perception, planning)",
        "",
        "| planner | median ms | p90 ms | decisions |",
        "|---|---|---|---|",
    ]
    for planner, (med, p90, n) in sorted(step_times(results).items()):
        lines.append(f"| {planner} | {med:.0f} | {p90:.0f} | {n} |")
    info = pile_info(results)
    if info:
        for key, edges, label in (
            ("bags", (0, 7, 9, 11, 13, 100), "bag count"),
            ("target_hidden", (0.0, 0.2, 0.5, 0.8, 0.95, 1.01), "fraction of the target hidden"),
        ):
            lines += [
                "",
                f"## By {label}",
                "",
                "| planner | bin | piles | success | actions |",
                "|---|---|---|---|---|",
            ]
            for planner, bins in sorted(binned(results, info, key, edges).items()):
                for lo, hi, n, rate, acts in bins:
                    if n:
                        b = (
                            f"{lo}-{hi - 1}"
                            if key == "bags"
                            else f"[{lo:g}, {min(hi, 1.0):g}" + ("]" if hi > 1 else ")")
                        )
                        lines.append(
                            f"| {planner} | {b} | {n} | {100 * rate:.0f} % | {_f(acts, 1)} |"
                        )
    lines += layout_markdown(results, info)
    lines += [
        "",
        f'## Stuck: failed episodes ending on "{STUCK}" while bags remained',
        "",
    ]
    for planner, (stuck, failed, n) in sorted(stuck_episodes(results).items()):
        lines.append(f"- {planner}: {stuck} of {n} episodes ({failed} failed)")
    if has_pushes(results):
        lines += push_markdown(results)
    return "\n".join(lines) + "\n"


def plots(results: list, path) -> None:
    """One figure of four panels: success with Wilson intervals, actions and regret with
    bootstrap intervals, the paired nbo - baseline differences, and success by target cover."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = planner_rows(results)
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.8))
    names = [short_name(r["planner"]) for r in rows]
    x = np.arange(len(rows))
    rate = np.array([r["rate"] for r in rows])
    lo = rate - np.array([r["wilson"][0] for r in rows])
    hi = np.array([r["wilson"][1] for r in rows]) - rate
    ax[0].bar(x, 100 * rate, yerr=100 * np.array([lo, hi]), capsize=4)
    ax[0].set(
        xticks=x,
        xticklabels=names,
        ylabel="success (%)",
        ylim=(0, 105),
        title="success, Wilson 95 %",
    )
    for k, key in enumerate(("actions", "regret")):
        m = np.array([r[key][0] for r in rows])
        err = np.array([m - [r[key][1] for r in rows], [r[key][2] for r in rows] - m])
        ax[1].errorbar(x + 0.15 * (2 * k - 1), m, yerr=err, fmt="o", capsize=4, label=key)
    ax[1].set(xticks=x, xticklabels=names, title="actions / regret vs oracle, bootstrap 95 %")
    ax[1].legend(fontsize=8)
    per = by_planner(results)
    A, B = per.get("nbo", {}), per.get("baseline", {})
    d = [A[k]["actions"] - B[k]["actions"] for k in A if k in B and _ok(A[k]) and _ok(B[k])]
    if d:
        ax[2].hist(d, bins=np.arange(min(d) - 0.5, max(d) + 1.5), rwidth=0.8)
    ax[2].set(xlabel="nbo - baseline actions, per pile", ylabel="piles", title="paired difference")
    info = pile_info(results)
    for planner, bins in sorted(
        binned(results, info, "target_hidden", (0.0, 0.2, 0.5, 0.8, 0.95, 1.01)).items()
    ):
        pts = [(0.5 * (lo + min(hi, 1.0)), rate) for lo, hi, n, rate, _ in bins if n]
        if pts:
            ax[3].plot(*zip(*pts), "o-", label=planner)
    ax[3].set(
        xlabel="fraction of the target hidden",
        ylabel="success rate",
        title="success by target cover",
        ylim=(0, 1.05),
    )
    ax[3].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def push_plot(results: list, path) -> bool:
    """The pushes' measured against predicted displacement along the push direction (cm), one
    color per planner, with the line y = x; written to `path` only when some push has both
    (returns whether it was)."""
    data = push_displacements(results)
    if not data:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 4.4))
    seen = [0.0]
    for planner, rows in sorted(data.items()):
        pred, meas = (100 * np.einsum("ij,ij->i", rows[:, m], rows[:, 2]) for m in (0, 1))
        ax.plot(pred, meas, "o", ms=4, alpha=0.7, label=f"{planner} ({len(rows)})")
        seen += [*pred, *meas]
    pad = 0.1 * max(max(seen) - min(seen), 1.0)
    lim = (min(seen) - pad, max(seen) + pad)
    ax.plot(lim, lim, "k--", lw=1, label="y = x")
    ax.set(
        xlabel="predicted along the push (cm)",
        ylabel="measured along the push (cm)",
        title="push displacement",
        xlim=lim,
        ylim=lim,
        aspect="equal",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True
