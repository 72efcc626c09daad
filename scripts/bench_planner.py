"""Benchmark: per-stage wall time of one planning step on a synthetic 8-bag pile.

The pile: eight flat 0.14 x 0.085 m bags (the shipped scenarios' size) in three layers, the
target at the bottom covered at both ends and across; the visible regions are what a top-down
camera sees (points at 2 mm, hidden ones removed), the on-top graph is the ground truth's. The
stages (medians over --repeats runs, each on fresh caches):

    registration           Algorithm 3 on the target (systems.registration)
    reduce to image        REDUCETOIMAGE of all regions (Scene.from_segmentation)
    grasp search           VALIDGRASPOBST of every region (8 x FFT filter bank + obstacle dots)
    *BBox                  Eq. 2-3 on T_e
    tree                   the NBO tree (BFS), its branches and their unions
    NBO plan, warm         Algorithm 1 with every region's grasp check cached (*BBox, tree,
                           Eq. 1)
    NBO plan               Algorithm 1 end to end (images, grasp checks, *BBox, tree)
    planning step          registration + NBO plan   (target <= 0.5 s)
    baseline plan          Algorithm 6 end to end
    oracle plan            BFS over removal sets on the ground truth
    NBO system Eval        the LeafSystem's "decision" output with FixValue inputs

Then the same on a real frame of a settled shipped scenario (--scenario, default
hierarchical_line): the camera's render, RGB2D segmentation with the on-top graph,
registration, the NBO plan, and the whole perceive-plus-plan step (target <= 1.0 s).

    .venv/bin/python scripts/bench_planner.py [--repeats 15] [--scenario PATH]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from models.robot import GRIPPER
from systems.grasping import GraspFilterBank, best_bbox, rectangle_points
from systems.perception import Region, Segmentation
from systems.planner import (NextBestOption, PlannerConfig, Scene, baseline_plan, branches,
                             build_tree, nbo_plan, target_image)
from systems.registration import estimate_from_segmentation, template_from_size
from systems.table_grid import TableGrid
from truth import relations
from truth.bag_state import flat_bag
from truth.oracle import oracle_plan

GRID = TableGrid()
SIZE = (0.14, 0.085, 0.04)
# name, centre x, y (m), yaw (deg), top z (m); the target first.
BAGS = [("red", 0.60, 0.00, 0, 0.04),
        ("orange", 0.52, 0.00, 90, 0.08),
        ("yellow", 0.68, 0.01, 90, 0.08),
        ("green", 0.60, 0.075, 0, 0.12),
        ("blue", 0.45, -0.13, 30, 0.04),
        ("purple", 0.75, -0.13, -20, 0.04),
        ("cyan", 0.60, -0.16, 0, 0.04),
        ("pink", 0.70, 0.17, 60, 0.04)]


def inside(pts, cx, cy, yaw_deg, L, W):
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    dx, dy = pts[:, 0] - cx, pts[:, 1] - cy
    u, v = dx * c + dy * s, -dx * s + dy * c
    return (np.abs(u) <= L / 2) & (np.abs(v) <= W / 2)


def synthetic_pile():
    full = [rectangle_points(x, y, SIZE[0], SIZE[1], np.radians(yaw), z)
            for _, x, y, yaw, z in BAGS]
    visible = []
    for k, (_, x, y, yaw, z) in enumerate(BAGS):
        keep = np.ones(len(full[k]), bool)
        for m, (_, x2, y2, yaw2, z2) in enumerate(BAGS):
            if m != k and z2 > z:
                keep &= ~inside(full[k], x2, y2, yaw2, SIZE[0], SIZE[1])
        visible.append(full[k][keep])
    bags = {name: flat_bag(name, x, y, np.radians(yaw), z, SIZE) for name, x, y, yaw, z in BAGS}
    rel = relations.on_top(bags, {})
    names = [b[0] for b in BAGS]
    on_top = {k: sorted(names.index(a) for a, b in rel if b == name)
              for k, name in enumerate(names)}
    regions = [Region(id=k, mask=np.zeros((1, 1), bool), points=visible[k],
                      boundary=np.zeros((0, 3)), mean_rgb=np.zeros(3), color_name=BAGS[k][0])
               for k in range(len(BAGS))]
    seg = Segmentation(regions=regions, target_index=0, on_top=on_top)
    return seg, (bags, rel)


def timeit(fn, repeats):
    out = None
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return np.array(times), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15, help="runs per stage (default 15)")
    ap.add_argument("--scenario", default=str(Path(__file__).resolve().parents[1] / "models" /
                                          "scenarios" / "hierarchical_line.yaml"),
                    help="scenario for the real-frame stages (default hierarchical_line)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")

    t0 = time.perf_counter()
    config = PlannerConfig()
    bank = GraspFilterBank(GRID, config.grasp, GRIPPER)
    t_bank = time.perf_counter() - t0
    seg, truth = synthetic_pile()
    template = template_from_size(SIZE)
    te = estimate_from_segmentation(template, seg, grid=GRID)
    n = args.repeats
    rows = []

    def stage(name, fn):
        times, out = timeit(fn, n)
        rows.append((name, 1e3 * np.median(times), 1e3 * np.percentile(times, 90)))
        return out

    stage("registration", lambda: estimate_from_segmentation(template, seg, grid=GRID))
    stage("reduce to image (8 regions)", lambda: Scene.from_segmentation(seg, bank))

    def grasp_search():
        scene = Scene.from_segmentation(seg, bank)
        return [scene.graspable(i) is not None for i in range(len(scene))]
    graspable = stage("grasp search (VALIDGRASPOBST x 8)", grasp_search)
    scene = Scene.from_segmentation(seg, bank)
    te_img = target_image(scene, 0, te)
    others = scene.union([k for k in range(1, len(scene)) if k not in scene.below[0]])
    stage("*BBox (Eq. 2-3)", lambda: best_bbox(bank, te_img, others))

    def tree():
        nodes = build_tree(scene.on_top, 0)
        return [float((scene.union(b[1:]) * te_img).sum()) for b in branches(nodes)]
    stage("tree (BFS, branches, unions)", tree)
    warm = Scene.from_segmentation(seg, bank)
    nbo_plan(warm, 0, te, config)
    stage("NBO plan on warm grasp caches", lambda: nbo_plan(warm, 0, te, config))
    d = stage("NBO plan", lambda: nbo_plan(Scene.from_segmentation(seg, bank), 0, te, config))

    def step():
        e = estimate_from_segmentation(template, seg, grid=GRID)
        return nbo_plan(Scene.from_segmentation(seg, bank), 0, e, config)
    stage("planning step (registration + NBO plan)", step)
    db = stage("baseline plan", lambda: baseline_plan(Scene.from_segmentation(seg, bank), 0))
    do = stage("oracle plan (ground truth)",
               lambda: oracle_plan(*truth, "red", bank, seg, config))

    system = NextBestOption(config, GRIPPER, GRID)

    def system_eval():
        ctx = system.CreateDefaultContext()
        system.GetInputPort("segmentation").FixValue(ctx, seg)
        system.GetInputPort("target_estimate").FixValue(ctx, te)
        return system.GetOutputPort("decision").Eval(ctx)
    stage("NBO system Eval (decision port)", system_eval)

    frame_rows, frame_info = real_frame_stages(args.scenario, n, config, bank)
    rows += frame_rows

    names = [b[0] for b in BAGS]
    print(frame_info)
    print(f"synthetic pile: {len(BAGS)} regions, target {names[0]!r}, on_top "
          f"{ {names[i]: [names[k] for k in v] for i, v in seg.on_top.items() if v} }")
    print(f"registration method: {te.method}; filter bank: {len(bank)} filters "
          f"({len(bank.thetas)} angles x {len(bank.widths)} widths, "
          f"{2 * bank.radius_px + 1} px square), built in {1e3 * t_bank:.0f} ms")
    print(f"graspable now: {[nm for nm, g in zip(names, graspable) if g]}")
    print(f"NBO: {d.bag_name} ({d.reason}); baseline: {db.bag_name}; oracle: {do.bag_name}, "
          f"min removals {do.min_removals} {do.removals}")
    print()
    w = max(len(r[0]) for r in rows)
    print(f"| {'stage':<{w}} | median ms | p90 ms |")
    print(f"|{'-' * (w + 2)}|-----------|--------|")
    for name, med, p90 in rows:
        print(f"| {name:<{w}} | {med:9.1f} | {p90:6.1f} |")
    step_ms = dict((r[0], r[1]) for r in rows)["planning step (registration + NBO plan)"]
    print()
    print(f"planning step median {step_ms:.0f} ms: "
          f"{'within' if step_ms <= 500 else 'OVER'} the 500 ms target "
          f"({n} repeats, {time.strftime('%H:%M:%S')})")
    whole_ms = dict((r[0], r[1]) for r in rows)[PERCEIVE_PLAN]
    print(f"perceive-plus-plan step median {whole_ms:.0f} ms on the real frame: "
          f"{'within' if whole_ms <= 1000 else 'OVER'} the 1000 ms target")


PERCEIVE_PLAN = "real frame: perceive + plan (render .. NBO plan)"


def real_frame_stages(scenario_path, repeats, config, bank):
    """Stage timings on one camera frame of the settled scenario: (rows, a line to print)."""
    from pydrake.systems.analysis import Simulator

    from diagrams.scenario import ScenarioError, load_scenario
    from diagrams.station import MakeStation, settle
    from models.robot import IIWA_HOME_Q
    from systems.perception import config_from_scenario, segment_rgbd

    try:
        scenario = load_scenario(scenario_path)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    station_config = scenario.station
    handles = MakeStation(scenario)
    diagram = handles.diagram
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("iiwa.position").FixValue(context, IIWA_HOME_Q)
    diagram.GetInputPort("gripper.position").FixValue(context, [station_config.initial_opening])
    settle(simulator, station_config.settle_time)
    color_port = diagram.GetOutputPort("camera.color_image")
    depth_port = diagram.GetOutputPort("camera.depth_image")
    X_WC = diagram.GetOutputPort("camera.X_WC").Eval(context)
    seg_config = config_from_scenario(scenario)
    template = template_from_size(scenario.target_bag.size)

    def render():
        # One physics step invalidates the camera's cache, so the images are rendered anew.
        simulator.AdvanceTo(context.get_time() + station_config.time_step)
        return (color_port.Eval(context).data[:, :, :3].copy(),
                depth_port.Eval(context).data[:, :, 0].copy())

    def perceive(images):
        return segment_rgbd(images[0], images[1], X_WC, seg_config)

    def plan(seg):
        te = estimate_from_segmentation(template, seg, grid=GRID)
        return nbo_plan(Scene.from_segmentation(seg, bank), seg.target_index, te, config)

    rows = []

    def stage(name, fn):
        times, out = timeit(fn, repeats)
        rows.append((name, 1e3 * np.median(times), 1e3 * np.percentile(times, 90)))
        return out

    images = stage("real frame: render color + depth (one 3 ms step)", render)
    seg = stage("real frame: RGB2D + on-top graph", lambda: perceive(images))
    stage("real frame: registration", lambda: estimate_from_segmentation(template, seg,
                                                                         grid=GRID))
    decision = stage("real frame: registration + NBO plan", lambda: plan(seg))
    stage(PERCEIVE_PLAN, lambda: plan(perceive(render())))
    info = (f"real frame: {scenario.name}, {len(seg.regions)} regions, target region "
            f"{seg.target_index}; NBO picks {decision.bag_name} ({decision.reason})")
    return rows, info


if __name__ == "__main__":
    main()
