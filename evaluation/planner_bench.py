"""The planner benchmark behind scripts/bench_planner.py: per-stage wall times of one planning
step on a synthetic 8-bag pile and on a real camera frame of a settled scenario.

The synthetic pile: eight flat 0.14 x 0.085 m bags (the shipped scenarios' size) in three
layers, the target at the bottom covered at both ends and across; the visible regions are what
a top-down camera sees (points at 2 mm, hidden ones removed), the on-top graph is the truth's
(truth.relations.on_top). Each stage is timed over `repeats` runs (median and 90th percentile).
"""

import time

import numpy as np

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.baseline import baseline_plan
from pile_retrieval.systems.geometry2d import in_rotated_rectangle, rectangle_points
from pile_retrieval.systems.grasp_filters import GraspFilterBank
from pile_retrieval.systems.grasping import best_bbox
from pile_retrieval.systems.nbo import branches, build_tree, nbo_plan, target_image
from pile_retrieval.systems.plan_types import PlannerConfig
from pile_retrieval.systems.planner import NextBestOption
from pile_retrieval.systems.registration import estimate_from_segmentation
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.segmentation_types import Region, Segmentation
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.templates import template_from_size
from pile_retrieval.truth import relations
from pile_retrieval.truth.bag_state import flat_bag
from pile_retrieval.truth.oracle import oracle_plan

GRID = TableGrid()
SIZE = (0.14, 0.085, 0.04)
# name, centre x, y (m), yaw (deg), top z (m); the target first.
BAGS = [
    ("red", 0.60, 0.00, 0, 0.04),
    ("orange", 0.52, 0.00, 90, 0.08),
    ("yellow", 0.68, 0.01, 90, 0.08),
    ("green", 0.60, 0.075, 0, 0.12),
    ("blue", 0.45, -0.13, 30, 0.04),
    ("purple", 0.75, -0.13, -20, 0.04),
    ("cyan", 0.60, -0.16, 0, 0.04),
    ("pink", 0.70, 0.17, 60, 0.04),
]
PLANNING_STEP = "planning step (registration + NBO plan)"
PERCEIVE_PLAN = "real frame: perceive + plan (render .. NBO plan)"


def synthetic_pile():
    """(Segmentation of the visible regions, (bags, on-top relation) of the truth)."""
    full = [
        rectangle_points(x, y, SIZE[0], SIZE[1], np.radians(yaw), z) for _, x, y, yaw, z in BAGS
    ]
    visible = []
    for k, (_, _x, _y, _yaw, z) in enumerate(BAGS):
        keep = np.ones(len(full[k]), bool)
        for m, (_, x2, y2, yaw2, z2) in enumerate(BAGS):
            if m != k and z2 > z:
                keep &= ~in_rotated_rectangle(full[k], x2, y2, SIZE[0], SIZE[1], np.radians(yaw2))
        visible.append(full[k][keep])
    bags = {name: flat_bag(name, x, y, np.radians(yaw), z, SIZE) for name, x, y, yaw, z in BAGS}
    rel = relations.on_top(bags, {})
    names = [b[0] for b in BAGS]
    on_top = {
        k: sorted(names.index(a) for a, b in rel if b == name) for k, name in enumerate(names)
    }
    regions = [
        Region(
            id=k,
            mask=np.zeros((1, 1), bool),
            points=visible[k],
            boundary=np.zeros((0, 3)),
            mean_rgb=np.zeros(3),
            color_name=BAGS[k][0],
        )
        for k in range(len(BAGS))
    ]
    return Segmentation(regions=regions, target_index=0, on_top=on_top), (bags, rel)


class Stages:
    """Times named stages: each runs `repeats` times; rows (name, median ms, p90 ms)."""

    def __init__(self, repeats: int):
        self.repeats = repeats
        self.rows = []

    def __call__(self, name, fn):
        out, times = None, []
        for _ in range(self.repeats):
            t = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t)
        self.rows.append((name, 1e3 * np.median(times), 1e3 * np.percentile(times, 90)))
        return out

    def ms(self, name) -> float:
        return dict((r[0], r[1]) for r in self.rows)[name]


def synthetic_stages(stage: Stages, config: PlannerConfig, bank: GraspFilterBank) -> list:
    """Times the planning stages on the synthetic pile; returns lines to print."""
    seg, truth = synthetic_pile()
    template = template_from_size(SIZE)
    te = estimate_from_segmentation(template, seg, grid=GRID)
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
    stage(
        "tree (BFS, branches, unions)",
        lambda: [
            float((scene.union(b[1:]) * te_img).sum())
            for b in branches(build_tree(scene.on_top, 0))
        ],
    )
    warm = Scene.from_segmentation(seg, bank)
    nbo_plan(warm, 0, te, config)
    stage("NBO plan on warm grasp caches", lambda: nbo_plan(warm, 0, te, config))
    d = stage("NBO plan", lambda: nbo_plan(Scene.from_segmentation(seg, bank), 0, te, config))
    stage(
        PLANNING_STEP,
        lambda: nbo_plan(
            Scene.from_segmentation(seg, bank),
            0,
            estimate_from_segmentation(template, seg, grid=GRID),
            config,
        ),
    )
    db = stage("baseline plan", lambda: baseline_plan(Scene.from_segmentation(seg, bank), 0))
    do = stage("oracle plan (truth)", lambda: oracle_plan(*truth, "red", bank, seg, config))
    system = NextBestOption(config, GRIPPER, GRID)

    def system_eval():
        ctx = system.CreateDefaultContext()
        system.GetInputPort("segmentation").FixValue(ctx, seg)
        system.GetInputPort("target_estimate").FixValue(ctx, te)
        return system.GetOutputPort("decision").Eval(ctx)

    stage("NBO system Eval (decision port)", system_eval)
    names = [b[0] for b in BAGS]
    return [
        f"synthetic pile: {len(BAGS)} regions, target {names[0]!r}, on_top "
        f"{ {names[i]: [names[k] for k in v] for i, v in seg.on_top.items() if v} }",
        f"registration method: {te.method}; filter bank: {len(bank)} filters "
        f"({len(bank.thetas)} angles x {len(bank.widths)} widths, "
        f"{2 * bank.radius_px + 1} px square)",
        f"graspable now: {[nm for nm, g in zip(names, graspable) if g]}",
        f"NBO: {d.bag_name} ({d.reason}); baseline: {db.bag_name}; oracle: {do.bag_name}, "
        f"min removals {do.truth.min_removals} {do.truth.removals}",
    ]


def real_frame_stages(stage: Stages, scenario, config: PlannerConfig, bank: GraspFilterBank) -> str:
    """Times render, segmentation, registration and NBO on one camera frame of the settled
    scenario; returns a line to print."""
    from pydrake.systems.analysis import Simulator

    from pile_retrieval.diagrams.perception_config import segmenter_setup
    from pile_retrieval.diagrams.station import MakeStation, settle

    c = scenario.station
    handles = MakeStation(scenario)
    diagram = handles.diagram
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    diagram.GetInputPort("iiwa.position").FixValue(context, c.initial_iiwa_q)
    diagram.GetInputPort("gripper.position").FixValue(context, [c.initial_opening])
    settle(simulator, c.settle_time)
    color_port = diagram.GetOutputPort("camera.color_image")
    depth_port = diagram.GetOutputPort("camera.depth_image")
    X_WC = diagram.GetOutputPort("camera.X_WC").Eval(context)
    segmenter = segmenter_setup(scenario)
    template = template_from_size(scenario.target_bag.size)

    def render():
        # One physics step invalidates the camera's cache, so the images are rendered anew.
        simulator.AdvanceTo(context.get_time() + c.time_step)
        return (
            color_port.Eval(context).data[:, :, :3].copy(),
            depth_port.Eval(context).data[:, :, 0].copy(),
        )

    def perceive(images):
        return segmenter.segment(images[0], images[1], X_WC)

    def plan(seg):
        te = estimate_from_segmentation(template, seg, grid=GRID)
        return nbo_plan(Scene.from_segmentation(seg, bank), seg.target_index, te, config)

    images = stage(
        f"real frame: render color + depth (one {c.time_step * 1e3:.0f} ms step)", render
    )
    seg = stage("real frame: RGB2D + on-top graph", lambda: perceive(images))
    stage("real frame: registration", lambda: estimate_from_segmentation(template, seg, grid=GRID))
    decision = stage("real frame: registration + NBO plan", lambda: plan(seg))
    stage(PERCEIVE_PLAN, lambda: plan(perceive(render())))
    return (
        f"real frame: {scenario.name}, {len(seg.regions)} regions, target region "
        f"{seg.target_index}; NBO picks {decision.bag_name} ({decision.reason})"
    )


def markdown_rows(rows) -> list:
    w = max(len(r[0]) for r in rows)
    return [
        f"| {'stage':<{w}} | median ms | p90 ms |",
        f"|{'-' * (w + 2)}|-----------|--------|",
    ] + [f"| {name:<{w}} | {med:9.1f} | {p90:6.1f} |" for name, med, p90 in rows]
