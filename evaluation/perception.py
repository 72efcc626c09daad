"""Scores RGB2D segmentation and TOPADJACENTREGION (systems.perception) against the simulator's
truth (truth/), frame by frame; the library behind scripts/eval_perception.py.

One frame (`render_frame`): the scenario's station (diagrams.station) with the Rgb2dSegmenter
wired to its camera, settled with the arm held at its initial pose and the jaws at their initial
opening; then the camera's images, the segmentation the system outputs, and the truth of that
moment:
  - each bag's BagState from the station's "body_poses" / "body_spatial_velocities" /
    "deformable_positions" (truth.bag_state.layouts_of + bag_states);
  - each bag's visible mask (camera label image) and full silhouette (the convex hulls of its
    cells' corners, truth.bag_state.box_corners), for the visible fraction;
  - the true on-top relation, truth.relations.on_top with the contacts of the station's
    "query_object", over the pairs the camera can judge (visible masks touching).
`score` compares the segmentation with that truth (truth.scoring.score_frame); `frame_row` is
one JSON row, `summarise` the figures over rows and the done-when checks.
"""

import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pile_retrieval.diagrams.perception_config import SegmenterSetup, segmenter_setup
from pile_retrieval.evaluation.report import ratio_ci
from pile_retrieval.systems.camera import intrinsics, project
from pile_retrieval.truth import relations, scoring
from pile_retrieval.truth.bag_state import bag_states, box_corners, layouts_of

# Done-when figures of the perception work.
MIN_MEAN_IOU = 0.90
MIN_ON_TOP_PR = 0.90
MAX_MS = 300.0
# A target counts as visible (it must then be found) with this fraction of its silhouette seen.
TARGET_VISIBLE = 0.20
# Runs of the segmenter per frame for the timing (the fastest counts, see timed_ms).
TIMING_REPEATS = 5
# Footprint overlaps (m^2) at which the on-top figures are also scored, truth's own
# MIN_STACK_AREA among them (on_top_by_min_area): how much of the score hangs on where the
# relation draws the line between a bag lying over the other's edge and one beside it. The
# camera sees neither how far the lower bag reaches under the upper one nor the overlap.
MIN_AREAS = (1e-3, relations.MIN_STACK_AREA, 2.5e-4, 1e-4, 1e-6)

DEFINITIONS = {
    "mean_iou": "per frame: mean over the bags with visible fraction >= 0.2 of the IoU of "
    "the bag's visible mask (label image) with its Hungarian-matched region",
    "over/under": "bags covered (>= 15% of their visible pixels) by >= 2 regions / by a "
    "region that covers another bag too; bags under min_region_pixels "
    "visible pixels are not counted",
    "target_found": "the segmentation's target region is matched (IoU >= 0.3) to the target",
    "target_visible_fraction": "visible pixels / pixels of the bag's silhouette alone",
    "on_top": "true: truth.relations.on_top (bag A lies over B: footprints overlap >= 5 cm^2, "
    "A higher; or A touches B from above), for visible bags whose masks touch; "
    "predicted: Segmentation.on_top mapped through the matching; "
    "precision/recall summed over frames",
    "on_top_errors": "each missed and false pair by its first cause (truth.scoring."
    "on_top_errors): missed for a bag without a matched region, regions never "
    "compared, level within on_top_min_dz, the other way round; false for a "
    "region matched to no bag, truth's pair reversed, a pair the camera cannot "
    "judge, true footprints overlapping under 5 cm^2, not overlapping",
    "on_top_by_min_area": "the on-top precision / recall with truth's footprint overlap "
    "threshold (MIN_STACK_AREA, 5 cm^2) set to each of 10, 5, 2.5, 1 and "
    "0.01 cm^2 (keys, cm^2); the other figures use 5",
    "on_top_band": "the on-top precision / recall with every pair whose true footprint "
    "overlap lies in (0, 5) cm^2 don't-care (truth.scoring.on_top_counts_band): left out of "
    "tp, fp and fn whichever way it is judged; on_top_precision / recall are the strict ones",
    "ms_per_frame": "segmentation + on-top graph wall time, fastest of 5 runs on the frame; "
    "cpu_ms_per_frame: median process CPU time",
}


@dataclass
class Frame:
    """One settled, rendered and segmented frame with the simulator's truth of that moment."""

    # Camera: (H, W, 4) uint8 color, (H, W, 1) float32 depth (m), (H, W, 1) label image, and
    # the camera pose X_WC (4x4) the robot's systems read (corrected from the table).
    color: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    X_WC: np.ndarray
    # The Rgb2dSegmenter's output for these images.
    seg: object
    # name -> BagState (truth.bag_state).
    bags: dict
    # truth.relations.contact_normals: {(a, b): vertical component of the direction b -> a}.
    contacts: dict
    # name -> (H, W) bool visible mask; name -> pixel count of its full silhouette.
    masks: dict
    full_px: dict
    # truth.relations.on_top over the bag pairs whose visible masks touch.
    true_on_top: set


def _station_with_segmenter(scenario):
    """(diagram, station handles, station subsystem): the station of `scenario` with the
    camera pose corrected (CameraPoseCorrector, exported as "X_WC") and an Rgb2dSegmenter on
    its camera and that pose, the segmentation exported as "segmentation"."""
    from pydrake.systems.framework import DiagramBuilder

    from pile_retrieval.diagrams.station import MakeStation

    h = MakeStation(scenario)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", h.diagram)
    pose, segmenter = segmenter_setup(scenario).add_to(builder, station)
    builder.ExportOutput(segmenter.GetOutputPort("segmentation"), "segmentation")
    builder.ExportOutput(pose.GetOutputPort("X_WC"), "X_WC")
    return builder.Build(), h, station


def render_frame(scenario, settle_time=None) -> Frame:
    """Builds the station of `scenario` with the segmenter, holds the arm at the station's
    initial_iiwa_q and the jaws at initial_opening, settles for `settle_time` seconds (default
    scenario.station.settle_time) and returns the frame with its truth."""
    from pydrake.systems.analysis import Simulator

    from pile_retrieval.diagrams.station import settle

    diagram, h, station = _station_with_segmenter(scenario)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    sc = station.GetMyContextFromRoot(context)
    config = scenario.station
    station.GetInputPort("iiwa.position").FixValue(sc, np.asarray(config.initial_iiwa_q, float))
    station.GetInputPort("gripper.position").FixValue(sc, [config.initial_opening])
    simulator.Initialize()
    settle(simulator, config.settle_time if settle_time is None else settle_time)

    def out(name):
        return station.GetOutputPort(name).Eval(sc)

    seg = diagram.GetOutputPort("segmentation").Eval(context)
    color = out("camera.color_image").data.copy()
    depth = out("camera.depth_image").data.copy()
    label = out("camera.label_image").data.copy()
    X_WC = diagram.GetOutputPort("X_WC").Eval(context).GetAsMatrix4()  # the robot's, corrected
    deformable = out("deformable_positions") if scenario.bag_model == "fem" else None
    bags = bag_states(layouts_of(h), out("body_poses"), out("body_spatial_velocities"), deformable)
    geometry_bag = relations.geometry_bag_map(h)
    contacts = relations.contact_normals(out("query_object"), geometry_bag)
    masks = scoring.bag_masks(label, h.bag_labels)
    # The silhouettes are truth: drawn from the true camera pose, not the robot's estimate.
    X_WC_true = h.X_WC.GetAsMatrix4()
    full_px = {n: int(m.sum()) for n, m in silhouettes(bags, X_WC_true, scenario.camera).items()}
    # The pairs the camera can judge: visible masks touching (score_frame filters again, by size).
    true_on_top = relations.on_top(bags, contacts, pairs=scoring.touching_pairs(masks))
    return Frame(
        color=color,
        depth=depth,
        label=label,
        X_WC=X_WC,
        seg=seg,
        bags=bags,
        contacts=contacts,
        masks=masks,
        full_px=full_px,
        true_on_top=true_on_top,
    )


def silhouettes(bags: dict, X_WC, camera) -> dict:
    """name -> (H, W) bool full silhouette of each bag as if alone in view: the union of the
    image-plane convex hulls of its cells' boxes (BagState.cells)."""
    K = intrinsics(camera.width, camera.height, camera.fov_y_deg)
    return {
        name: scoring.silhouette(
            [box_corners(X, size) for X, size in bag.cells], X_WC, camera.width, camera.height, *K
        )
        for name, bag in bags.items()
    }


def score(frame: Frame, scenario, cfg, true_on_top=None) -> scoring.FrameScore:
    """The frame's segmentation scored against its truth (or another on-top relation over the
    same pairs); bag pairs and over/under-segmented bags count only with >=
    cfg.min_region_pixels visible pixels (what the segmenter can keep)."""
    return scoring.score_frame(
        frame.seg,
        frame.masks,
        frame.full_px,
        scenario.target,
        frame.true_on_top if true_on_top is None else true_on_top,
        min_visible_fraction=TARGET_VISIBLE,
        min_pair_px=cfg.min_region_pixels,
    )


def on_top_by_min_area(frame: Frame, scenario, cfg) -> dict:
    """{overlap in cm^2 (str): [tp, fp, fn]}: the frame's on-top graph scored against
    truth.relations.on_top with each of MIN_AREAS as its MIN_STACK_AREA, over the pairs the
    camera can judge."""
    pairs = scoring.touching_pairs(frame.masks)
    out = {}
    for area in MIN_AREAS:
        s = score(
            frame,
            scenario,
            cfg,
            relations.on_top(frame.bags, frame.contacts, pairs=pairs, min_area=area),
        )
        out[f"{area * 1e4:g}"] = [s.tp, s.fp, s.fn]
    return out


def timed_ms(frame: Frame, setup: SegmenterSetup, repeats: int = TIMING_REPEATS) -> tuple:
    """(wall, cpu) milliseconds of segmentation + on-top graph: the fastest of the system's own
    evaluation and repeats - 1 more runs on the same frame (as timeit does: the slower runs
    measure the other jobs sharing the machine), and the median CPU time of this process over
    those runs (the system's own evaluation alone without repeats)."""
    wall = [frame.seg.elapsed_ms]
    cpu = []
    for _ in range(repeats - 1):
        c0 = time.process_time()
        wall.append(setup.segment(frame.color, frame.depth, frame.X_WC).elapsed_ms)
        cpu.append(1e3 * (time.process_time() - c0))
    return min(wall), (statistics.median(cpu) if cpu else frame.seg.elapsed_ms)


def adjacent_pairs(frame: Frame, score_: scoring.FrameScore) -> list:
    """Every adjacent region pair TOPADJACENTREGION compared, as [bag i, bag k, z_i - z_k of the
    compared points, truth says i on k, truth says k on i, the bags touch] (bags by the
    matching, None for an unmatched region)."""
    bag_of = {r: n for n, r in score_.match.items() if r is not None}
    out = []
    for (i, k), (pi, pk) in frame.seg.compared_points.items():
        if i < k:
            a, b = bag_of.get(i), bag_of.get(k)
            out.append(
                [
                    a,
                    b,
                    round(float(pi[:, 2].mean() - pk[:, 2].mean()), 4),
                    (a, b) in frame.true_on_top,
                    (b, a) in frame.true_on_top,
                    (a, b) in frame.contacts,
                ]
            )
    return out


def frame_row(
    name: str, trial: int, frame: Frame, s: scoring.FrameScore, ms: tuple, by_min_area=None
) -> dict:
    """One JSON row: the table's columns, then the extras the summary and a reader need
    (by_min_area: on_top_by_min_area's, left out when None)."""
    wall_ms, cpu_ms = ms
    row = {
        "name": name,
        "trial": trial,
        "mean_iou": s.mean_iou,
        "over": s.over,
        "under": s.under,
        "target_found": bool(s.target_found),
        "target_visible_fraction": round(s.target_visible_fraction, 4),
        "on_top_precision": s.pair_precision,
        "on_top_recall": s.pair_recall,
        "ms_per_frame": round(wall_ms, 2),
        "cpu_ms_per_frame": round(cpu_ms, 2),
        "target_wrong": bool(s.target_wrong),
        "on_top_tp": s.tp,
        "on_top_fp": s.fp,
        "on_top_fn": s.fn,
        "regions": len(frame.seg.regions),
        "bag_iou": {n: round(v, 4) for n, v in s.iou.items()},
        "bag_visible_fraction": {n: round(v, 4) for n, v in s.visible_fraction.items()},
        "true_on_top": [list(p) for p in s.true_on_top],
        "predicted_on_top": [list(p) for p in s.predicted_on_top],
        "adjacent_pairs": adjacent_pairs(frame, s),
        "on_top_errors": scoring.on_top_errors(s, frame.seg.compared_points, frame.bags),
        "on_top_band": scoring.on_top_counts_band(s, frame.bags),
    }
    if by_min_area is not None:
        row["on_top_by_min_area"] = by_min_area
    return row


def evaluate_frame(scenario, name: str, trial: int, settle_time=None) -> tuple:
    """(row, frame, score) of one scenario (already perturbed for `trial`)."""
    frame = render_frame(scenario, settle_time)
    setup = segmenter_setup(scenario)
    cfg = setup.config
    s = score(frame, scenario, cfg)
    row = frame_row(
        name, trial, frame, s, timed_ms(frame, setup), on_top_by_min_area(frame, scenario, cfg)
    )
    return row, frame, s


def summarise(rows: list) -> dict:
    """Figures over rows (frames) and the done-when checks."""
    ious = [r["mean_iou"] for r in rows if r["mean_iou"] is not None]
    vis_rows = [r for r in rows if r["target_visible_fraction"] >= TARGET_VISIBLE]
    tp, fp, fn = (sum(r[k] for r in rows) for k in ("on_top_tp", "on_top_fp", "on_top_fn"))
    prec = tp / (tp + fp) if tp + fp else None
    rec = tp / (tp + fn) if tp + fn else None
    tps = [r["on_top_tp"] for r in rows]
    errors = {}
    for r in rows:
        for cause, n in r.get("on_top_errors", {}).items():
            errors[cause] = errors.get(cause, 0) + n
    by_area = {}
    for r in rows:
        for area, counts in r.get("on_top_by_min_area", {}).items():
            by_area[area] = [t + c for t, c in zip(by_area.get(area, (0, 0, 0)), counts)]
    band = [r["on_top_band"] for r in rows if "on_top_band" in r]
    btp, bfp, bfn = (sum(c[i] for c in band) for i in range(3))
    ms = [r["ms_per_frame"] for r in rows]
    cpu = [r["cpu_ms_per_frame"] for r in rows]
    found = sum(r["target_found"] for r in vis_rows)
    s = {
        "frames": len(rows),
        "mean_iou": float(np.mean(ious)) if ious else None,
        "min_iou": float(np.min(ious)) if ious else None,
        "over": int(sum(r["over"] for r in rows)),
        "under": int(sum(r["under"] for r in rows)),
        "frames_target_visible_20pct": len(vis_rows),
        "target_found_when_visible_20pct": int(found),
        "target_wrong": int(sum(r["target_wrong"] for r in rows)),
        "on_top_tp": tp,
        "on_top_fp": fp,
        "on_top_fn": fn,
        "on_top_precision": prec,
        "on_top_recall": rec,
        # Bootstrap 95 % intervals over frames (evaluation.report.ratio_ci); None as above.
        "on_top_precision_ci": None
        if prec is None
        else ratio_ci(tps, [r["on_top_tp"] + r["on_top_fp"] for r in rows])[1:],
        "on_top_recall_ci": None
        if rec is None
        else ratio_ci(tps, [r["on_top_tp"] + r["on_top_fn"] for r in rows])[1:],
        "on_top_errors": errors,
        # {overlap cm^2: {"precision", "recall"}} against truth with that MIN_STACK_AREA.
        "on_top_by_min_area": {
            a: {
                "precision": t / (t + f) if t + f else None,
                "recall": t / (t + n) if t + n else None,
            }
            for a, (t, f, n) in by_area.items()
        },
        # The same with the pairs of a true overlap in (0, 5) cm^2 don't-care, with intervals.
        "on_top_band": {
            "precision": btp / (btp + bfp) if btp + bfp else None,
            "recall": btp / (btp + bfn) if btp + bfn else None,
            "precision_ci": ratio_ci([c[0] for c in band], [c[0] + c[1] for c in band])[1:]
            if btp + bfp
            else None,
            "recall_ci": ratio_ci([c[0] for c in band], [c[0] + c[2] for c in band])[1:]
            if btp + bfn
            else None,
        },
        "ms_per_frame_mean": float(np.mean(ms)),
        "ms_per_frame_max": float(np.max(ms)),
        "cpu_ms_per_frame_mean": float(np.mean(cpu)),
        "cpu_ms_per_frame_max": float(np.max(cpu)),
    }
    s["done_when"] = {
        "mean_iou>=0.90": s["mean_iou"] is not None and s["mean_iou"] >= MIN_MEAN_IOU,
        "target_found_whenever_20pct_visible": found == len(vis_rows),
        "on_top_precision>=0.90": prec is None or prec >= MIN_ON_TOP_PR,
        "on_top_recall>=0.90": rec is None or rec >= MIN_ON_TOP_PR,
        "ms_per_frame<=300": s["ms_per_frame_max"] <= MAX_MS,
    }
    return s


def summary_of(rows: list) -> dict:
    """The summary over all rows, with one per scenario and the definitions of the figures."""
    by_scenario = {}
    for r in rows:
        by_scenario.setdefault(r["name"], []).append(r)
    out = summarise(rows)
    out["per_scenario"] = {n: summarise(rs) for n, rs in by_scenario.items()}
    out["definitions"] = dict(DEFINITIONS)
    return out


# ---------------------------------------------------------------------------------------------
# Text and figures.

TABLE_COLUMNS = (
    ("trial", "trial"),
    ("mean_iou", "IoU"),
    ("over", "over"),
    ("under", "under"),
    ("target_found", "target"),
    ("target_visible_fraction", "tgt vis"),
    ("on_top_precision", "on-top P"),
    ("on_top_recall", "on-top R"),
    ("ms_per_frame", "ms"),
    ("cpu_ms_per_frame", "cpu ms"),
)


def fmt(v, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def table(name: str, rows: list) -> str:
    """The per-trial table of one scenario."""
    head = "  ".join(f"{h:>9}" for _, h in TABLE_COLUMNS)
    lines = [f"\n{name}", head, "-" * len(head)]
    for r in rows:
        lines.append("  ".join(f"{fmt(r[c], 1 if 'ms' in c else 3):>9}" for c, _ in TABLE_COLUMNS))
    return "\n".join(lines)


def scenario_line(sm: dict) -> str:
    """One scenario's summary in one line."""
    return (
        f"  mean IoU {fmt(sm['mean_iou'])}, target found "
        f"{sm['target_found_when_visible_20pct']}/{sm['frames_target_visible_20pct']} frames "
        f"with >= 20% visible, on-top P {fmt(sm['on_top_precision'])} R "
        f"{fmt(sm['on_top_recall'])} (tp {sm['on_top_tp']} fp {sm['on_top_fp']} fn "
        f"{sm['on_top_fn']}), ms mean {sm['ms_per_frame_mean']:.1f} max "
        f"{sm['ms_per_frame_max']:.1f} (cpu mean {sm['cpu_ms_per_frame_mean']:.1f} max "
        f"{sm['cpu_ms_per_frame_max']:.1f})"
    )


# Summary entries printed on lines of their own, or not at all.
NOT_IN_ALL_LINE = (
    "done_when",
    "per_scenario",
    "definitions",
    "on_top_precision_ci",
    "on_top_recall_ci",
    "on_top_errors",
    "on_top_by_min_area",
    "on_top_band",
)


def report(rows: list, summary: dict) -> str:
    """Tables per scenario, then the "ALL:" and "done when:" lines."""
    parts = []
    for name, sm in summary["per_scenario"].items():
        parts += [table(name, [r for r in rows if r["name"] == name]), scenario_line(sm)]
    parts.append(
        "\nALL: "
        + ", ".join(f"{k} {fmt(v)}" for k, v in summary.items() if k not in NOT_IN_ALL_LINE)
    )
    ci = {k: summary.get(f"on_top_{k}_ci") for k in ("precision", "recall")}
    if all(v is not None for v in ci.values()):
        parts.append(
            "on-top 95 % intervals (bootstrap over frames): "
            + ", ".join(
                f"{k} {fmt(summary[f'on_top_{k}'])} [{fmt(v[0])}, {fmt(v[1])}]"
                for k, v in ci.items()
            )
        )
    band = summary.get("on_top_band") or {}
    if band.get("precision_ci") and band.get("recall_ci"):
        parts.append(
            "on-top with pairs of a true overlap in (0, 5) cm^2 don't-care: "
            + ", ".join(
                f"{k} {fmt(band[k])} [{fmt(band[k + '_ci'][0])}, {fmt(band[k + '_ci'][1])}]"
                for k in ("precision", "recall")
            )
        )
    if summary.get("on_top_errors"):
        parts.append(
            "on-top errors by cause: "
            + "; ".join(f"{k} {v}" for k, v in summary["on_top_errors"].items())
        )
    if summary.get("on_top_by_min_area"):
        parts.append(
            "on-top against truth's footprint overlap threshold (cm^2; truth uses "
            f"{relations.MIN_STACK_AREA * 1e4:g}): "
            + "; ".join(
                f"{a}: precision {fmt(v['precision'])} recall {fmt(v['recall'])}"
                for a, v in summary["on_top_by_min_area"].items()
            )
        )
    parts.append(
        "done when: "
        + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in summary["done_when"].items())
    )
    return "\n".join(parts)


def _segmentation_panel(ax, frame: Frame, s: scoring.FrameScore, cmap) -> None:
    seg = frame.seg
    rgb = frame.color[:, :, :3]
    over = rgb.astype(float) / 255 * 0.35
    for r in seg.regions:
        over[r.mask] = 0.35 * over[r.mask] + 0.65 * np.array(cmap(r.id % 10)[:3])
    ax.imshow(over)
    bag_of = {v: k for k, v in s.match.items() if v is not None}
    for r in seg.regions:
        rows, cols = np.nonzero(r.mask)
        tag = f"r{r.id}" + (" target" if r.id == seg.target_index else "")
        tag += (
            f"\n= {bag_of[r.id]} IoU {s.iou[bag_of[r.id]]:.2f}" if r.id in bag_of else "\nunmatched"
        )
        ax.text(
            cols.mean(),
            rows.mean(),
            tag,
            color="white",
            fontsize=7,
            ha="center",
            va="center",
            bbox=dict(facecolor="black", alpha=0.5, pad=1),
        )
        if r.id == seg.target_index:
            ax.contour(r.mask, levels=[0.5], colors="yellow", linewidths=1.5)
    ax.set_title(
        f"segmentation: {len(seg.regions)} regions, mean IoU {fmt(s.mean_iou)}"
        f"\nover-segmented {s.over}, under-segmented {s.under}",
        fontsize=9,
    )


def _stacking_panel(ax, frame: Frame, s: scoring.FrameScore, K: tuple) -> None:
    import textwrap

    seg = frame.seg
    ax.imshow(frame.color[:, :, :3].astype(float) / 255 * 0.5 + 0.5)
    for (i, k), (pi, pk) in seg.compared_points.items():
        if i < k:
            for pts in (pi, pk):
                uv = project(pts, frame.X_WC, *K)
                ax.plot(uv[:, 0], uv[:, 1], ",", color="green", alpha=0.3)
    centroid = {r.id: np.argwhere(r.mask).mean(axis=0) for r in seg.regions}
    for lower, uppers in seg.on_top.items():
        for upper in uppers:
            (r0, c0), (r1, c1) = centroid[lower], centroid[upper]
            ax.annotate(
                "",
                xy=(c1, r1),
                xytext=(c0, r0),
                arrowprops=dict(arrowstyle="->", color="red", lw=2),
            )
    for r in seg.regions:
        ax.text(
            centroid[r.id][1],
            centroid[r.id][0],
            str(r.id),
            color="black",
            fontsize=9,
            ha="center",
            va="center",
            bbox=dict(facecolor="white", alpha=0.7, pad=1),
        )
    truth = ", ".join(f"{a} on {b}" for a, b in s.true_on_top) or "none"
    ax.set_title(
        textwrap.fill(
            f"on top (arrow lower -> upper), compared points green; P "
            f"{fmt(s.pair_precision, 2)} R {fmt(s.pair_recall, 2)}; true: {truth}",
            80,
        ),
        fontsize=8,
    )


def figure(path, frame: Frame, s: scoring.FrameScore, scenario, trial: int) -> None:
    """One PNG: the camera image, the segmentation with its matching, the on-top graph."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = frame.color.shape[:2]
    fig, axes = plt.subplots(1, 3, figsize=(18, 6))
    axes[0].imshow(frame.color[:, :, :3])
    axes[0].set_title(f"{scenario.name} trial {trial}: camera image")
    _segmentation_panel(axes[1], frame, s, plt.get_cmap("tab10"))
    _stacking_panel(axes[2], frame, s, intrinsics(w, h, scenario.camera.fov_y_deg))
    for ax in axes:
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.axis("off")
    _save(fig, path)


def _save(fig, path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def summary_plot(path, rows: list, summary: dict) -> None:
    """One PNG over all frames: the on-top errors by cause; on-top precision / recall against
    the number of bags in the frame with bootstrap 95 % intervals over its frames
    (evaluation.report.ratio_ci); and against truth's footprint overlap threshold when the
    rows have on_top_by_min_area."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_area = summary.get("on_top_by_min_area") or {}
    fig, axes = plt.subplots(1, 3 if by_area else 2, figsize=(21 if by_area else 14, 5))
    ax0, ax1 = axes[:2]
    errors = summary.get("on_top_errors") or {}
    causes = list(errors)
    ax0.barh(
        range(len(causes)),
        [errors[c] for c in causes],
        color=["tab:orange" if c.startswith("missed") else "tab:red" for c in causes],
    )
    ax0.set_yticks(range(len(causes)), causes, fontsize=8)
    ax0.invert_yaxis()
    ax0.set(
        xlabel="pairs",
        title=f"on-top errors by cause ({summary['on_top_fn']} missed, "
        f"{summary['on_top_fp']} false, {summary['on_top_tp']} right)",
    )
    by_bags = {}
    for r in rows:
        by_bags.setdefault(len(r.get("bag_iou", {})), []).append(r)
    counts = sorted(by_bags)
    for k, (name, other, color) in enumerate(
        (("precision", "on_top_fp", "tab:blue"), ("recall", "on_top_fn", "tab:green"))
    ):
        x, y, lo, hi = [], [], [], []
        for n in counts:
            rs = by_bags[n]
            tp = [r["on_top_tp"] for r in rs]
            v, a, b = ratio_ci(tp, [t + r[other] for t, r in zip(tp, rs)])
            if np.isfinite(v):
                x.append(n + (k - 0.5) * 0.2)
                y.append(v)
                lo.append(v - a)
                hi.append(b - v)
        ax1.errorbar(x, y, yerr=[lo, hi], fmt="o", color=color, capsize=3, label=name)
    ax1.axhline(MIN_ON_TOP_PR, color="gray", ls="--", lw=1)
    ax1.set(
        xlabel="bags in the frame",
        ylabel="on-top rate",
        ylim=(0, 1.05),
        title="on-top precision / recall by bag count (95 % bootstrap)",
    )
    ax1.set_xticks(counts, [f"{n}\n({len(by_bags[n])})" for n in counts])
    ax1.legend()
    if by_area:
        ax2 = axes[2]
        areas = list(by_area)
        for name, color in (("precision", "tab:blue"), ("recall", "tab:green")):
            ax2.plot(
                range(len(areas)), [by_area[a][name] for a in areas], "o-", color=color, label=name
            )
        ax2.axhline(MIN_ON_TOP_PR, color="gray", ls="--", lw=1)
        ax2.set_xticks(range(len(areas)), areas)
        ax2.set(
            xlabel="truth's footprint overlap threshold, cm^2 (truth uses "
            f"{relations.MIN_STACK_AREA * 1e4:g})",
            ylabel="on-top rate",
            ylim=(0, 1.05),
            title="on-top precision / recall against truth's overlap",
        )
        ax2.legend()
    _save(fig, path)
