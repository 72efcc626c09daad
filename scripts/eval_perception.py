"""Scores RGB2D segmentation and TOPADJACENTREGION against the simulator's ground truth.

For every scenario file and trial k: the scenario with trial k's perturbation is built
(diagrams.station), settled with the arm at home, and one camera frame is segmented by the
Rgb2dSegmenter system; the result is scored (systems.ground_truth) and printed as a table per
scenario, written as JSON, and drawn as one PNG per frame with --figures.

    .venv/bin/python scripts/eval_perception.py --scenarios models/scenarios/*.yaml --trials 5 \
        --json runs/perception/eval.json --figures runs/perception/figures
"""

import argparse
import dataclasses
import json
import math
import statistics
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from diagrams.scenario import ScenarioError, load_scenario, perturbed  # noqa: E402
from systems import ground_truth as gt  # noqa: E402
from systems.perception import (Rgb2dSegmenter, SegmenterConfig,  # noqa: E402
                                config_from_scenario, intrinsics, segment_rgbd)

# Done-when figures of the perception issue.
MIN_MEAN_IOU = 0.90
MIN_ON_TOP_PR = 0.90
MAX_MS = 300.0
TARGET_VISIBLE = 0.20
TIMING_REPEATS = 5


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenarios", nargs="+", required=True, help="scenario YAML files")
    p.add_argument("--trials", type=int, default=5, help="perturbed trials per scenario (k = 0..N-1)")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    p.add_argument("--figures", type=Path, default=None, help="write one PNG per frame here")
    p.add_argument("--settle", type=float, default=None,
                   help="settling time in s (default: StationConfig.settle_time)")
    p.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                   help="override SegmenterConfig fields, e.g. depth_step_min=10 (no depth "
                        "refinement)")
    args = p.parse_args(argv)
    if args.trials < 1:
        p.error(f"--trials must be >= 1, got {args.trials}")
    args.overrides = {}
    fields = {f.name: f.type for f in dataclasses.fields(SegmenterConfig)}
    for item in args.set:
        key, _, value = item.partition("=")
        if key not in fields or fields[key] not in (int, float, bool, str):
            p.error(f"--set {item!r}: unknown or non-scalar SegmenterConfig field {key!r}; "
                    f"scalar fields: {', '.join(k for k, t in fields.items() if t in (int, float, bool, str))}")
        tp = fields[key]
        try:
            args.overrides[key] = (value.lower() in ("1", "true", "yes")) if tp is bool else tp(value)
        except ValueError:
            p.error(f"--set {item!r}: {key} must be {tp.__name__}")
    return args


def run_frame(scenario, settle_time=None, overrides=None):
    """Builds and settles the station with the segmenter wired to its camera; returns the frame
    (images, X_WC, segmentation, ground truth inputs)."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from diagrams.station import MakeStation, StationConfig, settle
    from models import robot

    config = StationConfig()
    h = MakeStation(scenario, config)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", h.diagram)
    segmenter = builder.AddNamedSystem(
        "segmenter", Rgb2dSegmenter(config_from_scenario(scenario, **(overrides or {}))))
    for port in ("color_image", "depth_image", "X_WC"):
        builder.Connect(station.GetOutputPort(f"camera.{port}"), segmenter.GetInputPort(port))
    builder.ExportOutput(segmenter.GetOutputPort("segmentation"), "segmentation")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station_context = station.GetMyContextFromRoot(context)
    station.GetInputPort("iiwa.position").FixValue(station_context, np.array(robot.IIWA_HOME_Q))
    station.GetInputPort("gripper.position").FixValue(station_context,
                                                      [config.initial_gripper_opening])
    simulator.Initialize()
    settle(simulator, config.settle_time if settle_time is None else settle_time)
    seg = diagram.GetOutputPort("segmentation").Eval(context)
    color = station.GetOutputPort("camera.color_image").Eval(station_context).data.copy()
    depth = station.GetOutputPort("camera.depth_image").Eval(station_context).data.copy()
    label = station.GetOutputPort("camera.label_image").Eval(station_context).data.copy()
    X_WC = station.GetOutputPort("camera.X_WC").Eval(station_context).GetAsMatrix4()
    plant_context = h.plant.GetMyContextFromRoot(context)
    query_object = station.GetOutputPort("query_object").Eval(station_context)
    geometry_bag = gt.geometry_bag_map(h.plant, h.scene_graph.model_inspector(), h.bag_instances)
    contacts = gt.contact_normals(query_object, geometry_bag)
    # Full silhouette of each bag alone: the convex hull of each visual box (lumped cells, one
    # box of length L / cells each) or of the mesh vertices (FEM).
    cam = scenario.camera
    K = intrinsics(cam.width, cam.height, cam.fov_y_deg)
    silhouettes, bag_cells = {}, {}
    for b in scenario.bags:
        cells = h.bag_cells.get(b.name) or []
        if cells:
            size = [b.size[0] / len(cells), b.size[1], b.size[2]]
            bag_cells[b.name] = [(c.EvalPoseInWorld(plant_context).GetAsMatrix4(), size)
                                 for c in cells]
        else:  # FEM: the best-fit pose of the mesh and the bag's size
            from diagrams.station import bag_poses
            bag_cells[b.name] = [(bag_poses(h.plant, plant_context)[b.name].GetAsMatrix4(),
                                  list(b.size))]
        hulls = [gt.box_corners(X, size) for X, size in bag_cells[b.name]]
        silhouettes[b.name] = gt.silhouette(hulls, X_WC, cam.width, cam.height, *K)
    masks = gt.bag_masks(label, h.bag_labels)
    full_px = {n: int(m.sum()) for n, m in silhouettes.items()}
    # Judge the pairs the camera can: visible masks touching (score_frame filters again).
    pairs = gt.touching_pairs(masks)
    truth = gt.on_top_truth(bag_cells, contacts, pairs=pairs)
    return dict(color=color, depth=depth, label=label, X_WC=X_WC, seg=seg, contacts=contacts,
                truth=truth, masks=masks, full_px=full_px)


def timed_ms(frame, cfg) -> tuple:
    """(wall, cpu) milliseconds of segmentation + on-top graph: the fastest of the system's own
    evaluation and a few repeats of the same frame (as timeit does: the slower runs measure the
    other jobs sharing this 2-core machine), and the median CPU time of this process."""
    wall = [frame["seg"].elapsed_ms]
    cpu = []
    for _ in range(TIMING_REPEATS - 1):
        c0 = time.process_time()
        wall.append(segment_rgbd(frame["color"], frame["depth"], frame["X_WC"], cfg).elapsed_ms)
        cpu.append(1e3 * (time.process_time() - c0))
    return min(wall), statistics.median(cpu)


def adjacent_pairs(seg, score, truth, contacts) -> list:
    bag_of = {r: n for n, r in score.match.items() if r is not None}
    out = []
    for (i, k), (pi, pk) in seg.compared_points.items():
        if i < k:
            a, b = bag_of.get(i), bag_of.get(k)
            out.append([a, b, round(float(pi[:, 2].mean() - pk[:, 2].mean()), 4),
                        (a, b) in truth, (b, a) in truth, (a, b) in contacts])
    return out


def figure(path: Path, frame, score, scenario, trial):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seg = frame["seg"]
    rgb = frame["color"][:, :, :3]
    h, w = rgb.shape[:2]
    K = intrinsics(w, h, scenario.camera.fov_y_deg)
    fig, axes = plt.subplots(1, 3, figsize=(18, 6))
    axes[0].imshow(rgb)
    axes[0].set_title(f"{scenario.name} trial {trial}: camera image")
    cmap = plt.get_cmap("tab10")
    over = rgb.astype(float) / 255 * 0.35
    ri = seg.region_image
    for r in seg.regions:
        over[r.mask] = 0.35 * over[r.mask] + 0.65 * np.array(cmap(r.id % 10)[:3])
    axes[1].imshow(over)
    bag_of = {v: k for k, v in score.match.items() if v is not None}
    for r in seg.regions:
        rows, cols = np.nonzero(r.mask)
        tag = f"r{r.id}" + (" target" if r.id == seg.target_index else "")
        tag += (f"\n= {bag_of[r.id]} IoU {score.iou[bag_of[r.id]]:.2f}" if r.id in bag_of
                else "\nunmatched")
        axes[1].text(cols.mean(), rows.mean(), tag, color="white", fontsize=7, ha="center",
                     va="center", bbox=dict(facecolor="black", alpha=0.5, pad=1))
        if r.id == seg.target_index:
            axes[1].contour(r.mask, levels=[0.5], colors="yellow", linewidths=1.5)
    axes[1].set_title(f"segmentation: {len(seg.regions)} regions, mean IoU "
                      f"{score.mean_iou if score.mean_iou is None else round(score.mean_iou, 3)}"
                      f"\nover-segmented {score.over}, under-segmented {score.under}", fontsize=9)
    axes[2].imshow(rgb.astype(float) / 255 * 0.5 + 0.5)
    for (i, k), (pi, pk) in seg.compared_points.items():
        if i < k:
            for pts in (pi, pk):
                uv = gt.project(pts, frame["X_WC"], *K)
                axes[2].plot(uv[:, 0], uv[:, 1], ",", color="green", alpha=0.3)
    centroid = {r.id: np.argwhere(r.mask).mean(axis=0) for r in seg.regions}
    for lower, uppers in seg.on_top.items():
        for upper in uppers:
            (r0, c0), (r1, c1) = centroid[lower], centroid[upper]
            axes[2].annotate("", xy=(c1, r1), xytext=(c0, r0),
                             arrowprops=dict(arrowstyle="->", color="red", lw=2))
    for r in seg.regions:
        axes[2].text(centroid[r.id][1], centroid[r.id][0], str(r.id), color="black", fontsize=9,
                     ha="center", va="center", bbox=dict(facecolor="white", alpha=0.7, pad=1))
    pr = (f"P {score.on_top_precision if score.on_top_precision is None else round(score.on_top_precision, 2)} "
          f"R {score.on_top_recall if score.on_top_recall is None else round(score.on_top_recall, 2)}")
    truth = ", ".join(f"{a} on {b}" for a, b in score.true_on_top) or "none"
    axes[2].set_title(textwrap.fill(f"on top (arrow lower -> upper), compared points green; "
                                    f"{pr}; true: {truth}", 80), fontsize=8)
    for ax in axes:
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def fmt(v, nd=3):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def print_table(name, rows):
    cols = ["trial", "mean_iou", "over", "under", "target_found", "target_visible_fraction",
            "on_top_precision", "on_top_recall", "ms_per_frame", "cpu_ms_per_frame"]
    heads = ["trial", "IoU", "over", "under", "target", "tgt vis", "on-top P", "on-top R", "ms",
             "cpu ms"]
    print(f"\n{name}")
    line = "  ".join(f"{hd:>9}" for hd in heads)
    print(line)
    print("-" * len(line))
    for r in rows:
        print("  ".join(f"{fmt(r[c], 1 if 'ms' in c else 3):>9}" for c in cols))


def summarise(rows):
    ious = [r["mean_iou"] for r in rows if r["mean_iou"] is not None]
    vis_rows = [r for r in rows if r["target_visible_fraction"] >= TARGET_VISIBLE]
    tp, fp, fn = (sum(r[k] for r in rows) for k in ("on_top_tp", "on_top_fp", "on_top_fn"))
    prec = tp / (tp + fp) if tp + fp else None
    rec = tp / (tp + fn) if tp + fn else None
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
        "on_top_tp": tp, "on_top_fp": fp, "on_top_fn": fn,
        "on_top_precision": prec, "on_top_recall": rec,
        "ms_per_frame_mean": float(np.mean(ms)), "ms_per_frame_max": float(np.max(ms)),
        "cpu_ms_per_frame_mean": float(np.mean(cpu)), "cpu_ms_per_frame_max": float(np.max(cpu)),
    }
    s["done_when"] = {
        "mean_iou>=0.90": s["mean_iou"] is not None and s["mean_iou"] >= MIN_MEAN_IOU,
        "target_found_whenever_20pct_visible": found == len(vis_rows),
        "on_top_precision>=0.90": prec is None or prec >= MIN_ON_TOP_PR,
        "on_top_recall>=0.90": rec is None or rec >= MIN_ON_TOP_PR,
        "ms_per_frame<=300": s["ms_per_frame_max"] <= MAX_MS,
    }
    return s


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        scenarios = [load_scenario(p) for p in args.scenarios]
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    rows = []
    by_scenario = {}
    jobs = [(s, k) for s in scenarios for k in range(args.trials)]
    for base, k in tqdm(jobs, desc="frames", unit="frame"):
        s = perturbed(base, k)
        frame = run_frame(s, args.settle, args.overrides)
        cfg = config_from_scenario(s, **args.overrides)
        masks = frame["masks"]
        truth = frame["truth"]
        score = gt.score_frame(frame["seg"], masks, frame["full_px"], s.target, truth,
                               min_visible_fraction=TARGET_VISIBLE,
                               min_pair_px=cfg.min_region_pixels)
        wall_ms, cpu_ms = timed_ms(frame, cfg)
        row = {
            "name": base.name, "trial": k, "mean_iou": score.mean_iou, "over": score.over,
            "under": score.under, "target_found": bool(score.target_found),
            "target_visible_fraction": round(score.target_visible_fraction, 4),
            "on_top_precision": score.on_top_precision, "on_top_recall": score.on_top_recall,
            "ms_per_frame": round(wall_ms, 2),
            "cpu_ms_per_frame": round(cpu_ms, 2),
            # Extras for the summary and for reading a frame's result.
            "target_wrong": bool(score.target_wrong),
            "on_top_tp": score.tp, "on_top_fp": score.fp, "on_top_fn": score.fn,
            "regions": len(frame["seg"].regions),
            "bag_iou": {n: round(v, 4) for n, v in score.iou.items()},
            "bag_visible_fraction": {n: round(v, 4) for n, v in score.visible_fraction.items()},
            "true_on_top": [list(p) for p in score.true_on_top],
            "predicted_on_top": [list(p) for p in score.predicted_on_top],
            # Every adjacent pair TOPADJACENTREGION compared: [bag i, bag k, z_i - z_k of the
            # compared points, truth says i on k, truth says k on i, the bags touch] (for reading).
            "adjacent_pairs": adjacent_pairs(frame["seg"], score, truth, frame["contacts"]),
        }
        rows.append(row)
        by_scenario.setdefault(base.name, []).append(row)
        if args.figures:
            figure(args.figures / f"{base.name}_trial{k}.png", frame, score, s, k)
    for name, rs in by_scenario.items():
        print_table(name, rs)
        sm = summarise(rs)
        print(f"  mean IoU {fmt(sm['mean_iou'])}, target found {sm['target_found_when_visible_20pct']}"
              f"/{sm['frames_target_visible_20pct']} frames with >= 20% visible, on-top P "
              f"{fmt(sm['on_top_precision'])} R {fmt(sm['on_top_recall'])} "
              f"(tp {sm['on_top_tp']} fp {sm['on_top_fp']} fn {sm['on_top_fn']}), "
              f"ms mean {sm['ms_per_frame_mean']:.1f} max {sm['ms_per_frame_max']:.1f} "
              f"(cpu mean {sm['cpu_ms_per_frame_mean']:.1f} max {sm['cpu_ms_per_frame_max']:.1f})")
    summary = summarise(rows)
    summary["per_scenario"] = {n: summarise(rs) for n, rs in by_scenario.items()}
    summary["definitions"] = {
        "mean_iou": "per frame: mean over the bags with visible fraction >= 0.2 of the IoU of "
                    "the bag's visible mask (label image) with its Hungarian-matched region",
        "over/under": "bags covered (>= 15% of their visible pixels) by >= 2 regions / by a "
                      "region that covers another bag too; bags under min_region_pixels "
                      "visible pixels are not counted",
        "target_found": "the segmentation's target region is matched (IoU >= 0.3) to the target",
        "target_visible_fraction": "visible pixels / pixels of the bag's silhouette alone",
        "on_top": "true: bag A lies over B (footprints overlap >= 5 cm^2, A higher) or touches "
                  "B from above (systems.ground_truth.on_top_truth), for visible bags whose "
                  "masks touch; predicted: Segmentation.on_top mapped through the matching; "
                  "precision/recall summed over frames",
        "ms_per_frame": "segmentation + on-top graph wall time, fastest of 5 runs on the frame; "
                        "cpu_ms_per_frame: median process CPU time",
    }
    print("\nALL: " + ", ".join(f"{k} {fmt(v)}" for k, v in summary.items()
                                 if k not in ("done_when", "per_scenario", "definitions")))
    print("done when: " + ", ".join(f"{k} {'PASS' if v else 'FAIL'}"
                                    for k, v in summary["done_when"].items()))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"scenarios": rows, "summary": summary}, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
