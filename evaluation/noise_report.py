"""Figures against the camera's noise level: the same piles, planners and trials run at several
levels of one sensor preset (camera.noise.level, diagrams/sensor_model.scaled_model: 0 is the
ideal camera, 1 the preset, 2 twice its noise), each level in its own folder.

    OUT/level_<k>/results.jsonl     the planners' episodes (evaluation.planners.sweep)
    OUT/level_<k>/perception.json   the segmentation's scores (evaluation.perception)
    OUT/report.md, OUT/noise.png    every figure against the level

The figures: success with Wilson intervals, actions and regret against the oracle with
bootstrap intervals, the paired NBO - baseline actions (evaluation.report), the perception's
mean IoU (bootstrap over frames), on-top precision and recall strictly and with the pairs of a
true overlap in (0, 5) cm^2 don't-care (cluster bootstrap over frames).
"""

import json
from pathlib import Path

import numpy as np

from pile_retrieval.evaluation import planners as sweeps
from pile_retrieval.evaluation import report
from pile_retrieval.evaluation.perception import summary_of
from pile_retrieval.evaluation.report import interval as _ci

__all__ = [
    "level_dir",
    "level_overrides",
    "level_figures",
    "collect",
    "markdown",
    "plot",
]


def level_dir(out_dir, level: float) -> Path:
    """The folder of one level: level_0, level_0.5, level_1, level_2."""
    return Path(out_dir) / f"level_{level:g}"


def level_overrides(preset: str, level: float) -> list:
    """The scenario overrides (as --set takes them) that put the camera at `level` of `preset`."""
    return [f"camera.noise.preset={preset}", f"camera.noise.level={level:g}"]


def _perception_figures(rows: list) -> dict:
    """Mean IoU and the on-top figures, strict and banded, each (value, low, high)."""
    s = summary_of(rows)
    ious = [r["mean_iou"] for r in rows if r["mean_iou"] is not None]
    tp = [r["on_top_tp"] for r in rows]
    band = [r.get("on_top_band", [0, 0, 0]) for r in rows]
    return {
        "frames": s["frames"],
        "iou": report.bootstrap_ci(ious),
        "precision": report.ratio_ci(tp, [r["on_top_tp"] + r["on_top_fp"] for r in rows]),
        "recall": report.ratio_ci(tp, [r["on_top_tp"] + r["on_top_fn"] for r in rows]),
        "precision_band": report.ratio_ci([b[0] for b in band], [b[0] + b[1] for b in band]),
        "recall_band": report.ratio_ci([b[0] for b in band], [b[0] + b[2] for b in band]),
        "target_found": (s["target_found_when_visible_20pct"], s["frames_target_visible_20pct"]),
    }


def level_figures(results: list, perception_rows: list | None) -> dict:
    """The figures of one level: {"planners": report.planner_rows, "paired": NBO - baseline,
    "perception": the segmentation's, or None without rows}."""
    return {
        "planners": report.planner_rows(results) if results else [],
        "paired": report.paired(results) if results else None,
        "perception": _perception_figures(perception_rows) if perception_rows else None,
    }


def collect(out_dir, levels) -> dict:
    """{level: level_figures} of every level whose folder holds results or perception rows;
    a results file's unusable lines are skipped as sweeps skip them."""
    out = {}
    for level in levels:
        d = level_dir(out_dir, level)
        results = sweeps.load_results(d / "results.jsonl")
        rows = None
        if (d / "perception.json").exists():
            rows = json.loads((d / "perception.json").read_text())["scenarios"]
        if results or rows:
            out[level] = level_figures(results, rows)
    return out


def markdown(figures: dict, preset: str, title: str = "Figures against the noise level") -> str:
    """The report: one planner table and one perception table, one row per level."""
    lines = [
        f"# {title}",
        "",
        f"Camera: `{preset}` at each level (camera.noise.level: 0 is the ideal camera, 1 the "
        "preset, 2 twice its noise). Intervals are 95 %: Wilson for success, bootstrap "
        "otherwise.",
        "",
        "## Planners",
        "",
        "| level | planner | episodes | success | 95 % CI | actions | regret vs oracle |",
        "|---|---|---|---|---|---|---|",
    ]
    for level, f in figures.items():
        for r in f["planners"]:
            lo, hi = r["wilson"]
            lines.append(
                f"| {level:g} | {r['planner']} | {r['n']} | {r['successes']}/{r['n']} | "
                f"{100 * lo:.1f}-{100 * hi:.1f} % | {_ci(r['actions'])} | "
                f"{_ci(r['regret'])} (n={r['regret_n']}) |"
            )
    lines += ["", "Paired NBO - baseline actions, on the piles both retrieved:", ""]
    for level, f in figures.items():
        p = f["paired"]
        if p and p["actions_n"]:
            lines.append(f"- level {level:g}: {_ci(p['actions'])} (n={p['actions_n']})")
    lines += [
        "",
        "## Perception",
        "",
        "| level | frames | mean IoU | on-top P | on-top R | P, (0, 5) cm^2 don't-care | "
        "R, (0, 5) cm^2 don't-care | target found (>= 20 % visible) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for level, f in figures.items():
        p = f["perception"]
        if p:
            found, vis = p["target_found"]
            lines.append(
                f"| {level:g} | {p['frames']} | {_ci(p['iou'], 3)} | {_ci(p['precision'], 3)} "
                f"| {_ci(p['recall'], 3)} | {_ci(p['precision_band'], 3)} | "
                f"{_ci(p['recall_band'], 3)} | {found}/{vis} |"
            )
    return "\n".join(lines) + "\n"


# The plot's panels, by their titles.
PLANNER_PANELS = ("success (Wilson 95 %)", "actions (successes)", "regret vs oracle")
PERCEPTION_PANELS = ("perception: mean IoU", "perception: on-top graph")


def plot(figures: dict, path) -> tuple:
    """Every figure against the level with its interval: success, actions, regret per planner;
    IoU, on-top precision and recall (strict and banded). Only the panels of what was run:
    `--what perception` draws no planner panel. Returns the panels' titles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = sorted(figures)
    planners = sorted({r["planner"] for f in figures.values() for r in f["planners"]})
    xs_per = [lv for lv in levels if figures[lv]["perception"]]
    titles = (PLANNER_PANELS if planners else ()) + (PERCEPTION_PANELS if xs_per else ())
    fig, axes = plt.subplots(1, max(len(titles), 1), figsize=(4.4 * max(len(titles), 1), 4.2))
    ax = dict(zip(titles, np.atleast_1d(axes)))

    def line(a, xs, ts, label, style="-o"):
        ts = np.array(ts, float)
        if len(xs) and np.isfinite(ts[:, 0]).any():
            a.errorbar(
                xs,
                ts[:, 0],
                yerr=[ts[:, 0] - ts[:, 1], ts[:, 2] - ts[:, 0]],
                fmt=style,
                capsize=3,
                label=label,
            )

    # Planners side by side at each level, so that equal figures do not hide each other.
    step = 0.015 * (max(levels) - min(levels) or 1.0)
    success, actions, regret = PLANNER_PANELS
    for j, name in enumerate(planners):
        shift = (j - (len(planners) - 1) / 2) * step
        xs, succ, acts, reg = [], [], [], []
        for level in levels:
            row = next((r for r in figures[level]["planners"] if r["planner"] == name), None)
            if row:
                xs.append(level + shift)
                succ.append((row["rate"], *row["wilson"]))
                acts.append(row["actions"])
                reg.append(row["regret"])
        line(ax[success], xs, succ, name)
        line(ax[actions], xs, acts, name)
        if name != "oracle":
            line(ax[regret], xs, reg, name)
    if xs_per:
        iou, graph = PERCEPTION_PANELS
        per = [figures[lv]["perception"] for lv in xs_per]
        line(ax[iou], xs_per, [p["iou"] for p in per], "mean IoU")
        for key, style in (("precision", "-o"), ("recall", "-s")):
            line(ax[graph], xs_per, [p[key] for p in per], f"{key}, strict", style)
            line(
                ax[graph],
                xs_per,
                [p[f"{key}_band"] for p in per],
                f"{key}, (0, 5) cm^2 don't-care",
                "--" + style[1],
            )
    for t, a in ax.items():
        a.set(title=t, xlabel="noise level (x the preset)")
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return titles
