"""The report of a planner sweep (scripts/report.py): what results.jsonl says, with how sure it is.

    success per planner                     with Wilson 95 % score intervals
    actions per planner, regret vs oracle   over the successful episodes, bootstrap 95 % CIs
    paired nbo - baseline per pile          actions where both succeeded, success otherwise
    success and actions vs bag count and vs how hidden the target was (piles.json from
                                            scripts/make_piles.py, when the piles have one)
    failure reasons, counted                the episodes' "reason", with numbers taken out
    time per perceive / plan step           the decisions' decide_ms

The Wilson intervals come from scipy.stats.binomtest, the bootstrap from numpy's seeded
generator, so a rerun on the same results gives the same report.
"""

import json
import math
import re
from pathlib import Path

import numpy as np
from scipy import stats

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


def planner_rows(results: list) -> list:
    """One row per planner: n, successes, rate and its Wilson interval, actions and regret
    (against the oracle on the piles both succeeded on) with bootstrap intervals."""
    per = by_planner(results)
    oracle = per.get("oracle", {})
    rows = []
    for planner in sorted(
        per,
        key=lambda p: (
            ("baseline", "nbo", "oracle").index(p) if p in ("baseline", "nbo", "oracle") else 9
        ),
    ):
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
    """(scenario name) -> {"bags", "target_hidden"} from each results line's piles.json (beside
    its scenario file), when there is one."""
    out, read = {}, set()
    for r in results:
        d = Path(r.get("scenario_path", "")).parent
        if d in read or not (d / "piles.json").exists():
            continue
        read.add(d)
        for row in json.loads((d / "piles.json").read_text()):
            name = (d / row["file"]).stem
            out[f"pile_{row['seed']}_{row['index']:03d}"] = row
            out[name] = row
    return out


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


def _f(v, d=2):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{d}f}"


def _ci(t, d=2):
    return f"{_f(t[0], d)} [{_f(t[1], d)}, {_f(t[2], d)}]"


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
            f"| {r['planner']} | {r['n']} | {r['successes']}/{r['n']} "
            f"({100 * r['rate']:.1f} %) | {100 * r['wilson'][0]:.1f}-"
            f"{100 * r['wilson'][1]:.1f} % | {_ci(r['actions'])} | "
            f"{_ci(r['regret'])} (n={r['regret_n']}) | {r['errors']} |"
        )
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
    return "\n".join(lines) + "\n"


def plots(results: list, path) -> None:
    """One figure of four panels: success with Wilson intervals, actions and regret with
    bootstrap intervals, the paired nbo - baseline differences, and success by target cover."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = planner_rows(results)
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.8))
    names = [r["planner"] for r in rows]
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
