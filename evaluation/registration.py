"""Evaluation of target-shape estimation (Algorithm 3, systems/registration.py) against ground
truth: ICP, plain TPS-RPM and the paper's modified TPS-RPM, on synthetic cases (a bent bag
outline occluded by 0-70 %) and on simulator cases (a target bent in the table plane under
0..4 bags). The library behind scripts/eval_registration.py: cases, scores and the report.

Frames: W world (table top z = 0); B a bag's own frame (see systems/registration.py).

Scores: chamfer_mm is the symmetric Chamfer distance between T_e's points (the template's top
surface on a 1 mm grid, SURFACE_SPACING, plus its outline; the registration itself uses only
the 5 mm outline) and the true full target (synthetic: TRUTH_SAMPLES random points of the bent
bag's top; simulator: the target's depth points rendered with the other bags removed).
outline_chamfer_mm is the same between T_e's outline and the true outline (in xy; more
sensitive to the shape's edges). ms is the wall time of one estimate including mapping that
1 mm grid through the warp; the registration alone is timed by scripts/bench_registration.py.
"""

import json
import math
import time
from pathlib import Path

import numpy as np

from pile_retrieval.systems.geometry2d import (
    apply_xy,
    chamfer,
    downsample_xy,
    footprint_on_grid,
    h2,
    in_rotated_rectangle,
    iou,
    rectangle_grid,
)
from pile_retrieval.systems.registration import estimate_from_segmentation
from pile_retrieval.systems.registration_config import TABLE_I_T0, RegistrationConfig
from pile_retrieval.systems.rigid_xy import rigid_register_xy
from pile_retrieval.systems.segmentation_types import Region, Segmentation
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.templates import Template, outline_from_points_xy, template_from_size
from pile_retrieval.systems.tps_rpm import tps_rpm

METHODS = ("icp", "tps_rpm", "modified_tps_rpm")
OCCLUSIONS = (0.0, 0.2, 0.4, 0.6, 0.7)
BAG = (0.16, 0.11, 0.04)
# T_e is scored on a 1 mm surface grid (the registration itself uses only the 5 mm outline):
# a Chamfer distance between two 5 mm grids mostly measures how the grids alias (a grid
# shifted by half its spacing against another scores worse than one shifted by a whole
# spacing), not the shape error. With a 1 mm T_e grid against randomly sampled truth the score
# grows monotonically with the error, from a floor of about a third of a millimetre.
SURFACE_SPACING = 0.001
TRUTH_SAMPLES = 40000

# Simulator piles: the bags dropped on the target (colour name, RGB), at most this many.
SIM_COLORS = [
    ("orange", [0.95, 0.50, 0.05]),
    ("yellow", [0.90, 0.80, 0.10]),
    ("green", [0.10, 0.65, 0.20]),
    ("blue", [0.10, 0.25, 0.80]),
]
MAX_ON_TOP = len(SIM_COLORS)
# In-plane rest bend of the simulated target per hinge, degrees (magnitude; the sign is drawn).
SIM_BEND_DEG = (10.0, 25.0)
# How long a pile settles before the frame is taken, s.
SIM_SETTLE_S = 1.5
# Simulator piles are grouped by their measured occlusion into the synthetic levels, plus 0.9
# for targets almost entirely hidden (beyond the 0-70 % range of the checks).
SIM_LEVELS = OCCLUSIONS + (0.9,)


def run_configs(variants: bool) -> dict:
    """The configurations evaluated: "default" (t0 = 1e-4, Table I otherwise) and, with
    `variants`, "table_I" (t0 = 0.001 as well), "normalise" (default, but unmatched rows get
    the normalised soft mean y_a = sum m_ai x_i / sum m_ai), "ransac_icp" (default, but the
    rigid stage is only what the paper names, Open3D RANSAC on FPFH + ICP, without the grid of
    scored yaw/translation hypotheses; TPS-RPM starts from that ICP) and "paper_y_a" (the
    paper's targets y_a = c - lambda3 n_hat for the rows the d1 > d2 rule zeroes)."""
    out = {"default": RegistrationConfig()}
    if variants:
        out["table_I"] = RegistrationConfig(t0=TABLE_I_T0)
        out["normalise"] = RegistrationConfig(outlier_target="normalise")
        out["ransac_icp"] = RegistrationConfig(yaw_hypotheses=0)
        out["paper_y_a"] = RegistrationConfig(occluded_target="occluder")
    return out


def scoring_template() -> Template:
    """The bag's template with its top surface on the SURFACE_SPACING grid (what T_e's points
    are scored on) and the registration's outline spacing."""
    return template_from_size(
        BAG, RegistrationConfig().boundary_spacing, surface_spacing=SURFACE_SPACING
    )


# ---------------------------------------------------------------------------------------------
# Synthetic scenes


def bend_xy(xy: np.ndarray, sag: float, taper: float, half_len: float) -> np.ndarray:
    """A known smooth bending of a bag in its frame B: the long axis bows sideways by `sag`
    (m) at the ends and the width tapers by the factor (1 + taper * x / half_len).
    synthetic_case draws |sag| in 8-20 mm for the 16 cm bag: the centre line's tangent turns by
    atan(2 sag / half_len) = 11-27 deg at each end (23-53 deg end to end), a banana-shaped
    outline; the width changes by up to +-15 % at the ends."""
    x, y = xy[:, 0], xy[:, 1]
    u = x / half_len
    return np.stack([x, y * (1.0 + taper * u) + sag * u**2], axis=1)


def boundary_of(xy: np.ndarray, res: float) -> np.ndarray:
    """B(r) as a segmenter reports it: the region's raster minus its erosion, back in W."""
    import cv2

    if len(xy) == 0:
        return np.zeros((0, 2))
    lo = xy.min(axis=0) - 3 * res
    ij = np.floor((xy - lo) / res).astype(int)
    img = np.zeros(ij.max(axis=0) + 4, np.uint8)
    img[ij[:, 0], ij[:, 1]] = 1
    img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    edge = img & ~cv2.erode(img, np.ones((3, 3), np.uint8))
    ii, jj = np.nonzero(edge)
    return lo + (np.stack([ii, jj], axis=1) + 0.5) * res


def inside_rect(xy: np.ndarray, X_WO: np.ndarray, size_xy) -> np.ndarray:
    """Whether each xy lies inside the rectangle of size_xy centred at the 2D pose X_WO."""
    return in_rotated_rectangle(
        xy, X_WO[0, 2], X_WO[1, 2], size_xy[0], size_xy[1], math.atan2(X_WO[1, 0], X_WO[0, 0])
    )


def make_region(idx: int, pts: np.ndarray, res: float) -> Region:
    """A Region of the points (N, 3) with its boundary as a segmenter at `res` reports it (at
    the points' mean height)."""
    b = boundary_of(pts[:, :2], res)
    return Region(
        id=idx,
        mask=np.zeros((1, 1), bool),
        points=pts,
        boundary=np.column_stack([b, np.full(len(b), pts[:, 2].mean() if len(pts) else 0.0)]),
        mean_rgb=np.zeros(3),
    )


def _place_occluders(obs_xy: np.ndarray, occlusion: float, rng, height: float) -> tuple:
    """Bags lying on the target covering `occlusion` of its observed points obs_xy: one, or at
    high occlusion one or two, each pushed along a random direction from the target's centre
    (bisection on the offset) until the covered fraction reaches its share. Returns (occluder
    top points [(P, 3)], covered (len(obs_xy),) bool)."""
    n_occ = 1 if occlusion < 0.5 or rng.random() < 0.5 else 2
    covered = np.zeros(len(obs_xy), bool)
    occluders = []
    for k in range(n_occ):
        goal = occlusion * (k + 1) / n_occ
        size = (rng.uniform(0.13, 0.18), rng.uniform(0.09, 0.12))
        yaw = rng.uniform(-np.pi, np.pi)
        direction = rng.normal(size=2)
        direction /= np.linalg.norm(direction)
        centre = obs_xy.mean(axis=0)
        lo, hi = 0.0, 0.35
        for _ in range(30):  # bisection on the offset; capped
            mid = 0.5 * (lo + hi)
            cov = np.mean(covered | inside_rect(obs_xy, h2(yaw, centre + mid * direction), size))
            if cov > goal:
                lo = mid
            else:
                hi = mid
        X_WO = h2(yaw, centre + 0.5 * (lo + hi) * direction)
        covered |= inside_rect(obs_xy, X_WO, size)
        o = apply_xy(X_WO, rectangle_grid(size, 0.003))
        occluders.append(np.column_stack([o, np.full(len(o), 2 * height + k * 0.02)]))
    return occluders, covered


def synthetic_case(occlusion: float, seed: int, template: Template) -> tuple:
    """A bent target bag at a random pose and occluders (bags lying on it) covering
    `occlusion` of its area. Returns (segmentation, true points (N, 3), true outline (M, 2),
    measured occluded fraction)."""
    rng = np.random.default_rng(seed)
    L, W, H = BAG
    sag = rng.uniform(0.008, 0.02) * rng.choice([-1, 1])
    taper = rng.uniform(-0.15, 0.15)
    X_WB = h2(rng.uniform(-np.pi, np.pi), [rng.uniform(0.5, 0.7), rng.uniform(-0.1, 0.1)])

    def warp(xy):
        return apply_xy(X_WB, bend_xy(xy, sag, taper, 0.5 * L))

    # The true top surface: TRUTH_SAMPLES uniform random points of the bent bag (independent
    # of any grid, so that a grid-sampled T_e is not scored by how its grid aliases with the
    # truth's; a separate generator, so the case itself does not depend on it).
    u = np.random.default_rng(seed + 7919).uniform(-0.5, 0.5, size=(TRUTH_SAMPLES, 2)) * [L, W]
    true_pts = np.column_stack([warp(u), np.full(len(u), H)])
    true_outline = warp(template.outline)
    # Dense observation of the target's top (what the camera would see unoccluded), 2.5 mm.
    dense = rectangle_grid((L, W), 0.0025)
    obs = np.column_stack([warp(dense), np.full(len(dense), H)])
    occluders, covered = [], np.zeros(len(obs), bool)
    if occlusion > 0:
        occluders, covered = _place_occluders(obs[:, :2], occlusion, rng, H)
    visible = ~covered
    vis = obs[visible] + rng.normal(0, 0.001, size=(visible.sum(), 3))
    # The occluders are kept whole: where two overlap, both stay in the segmentation (only the
    # target's occlusion is being measured).
    regions = [make_region(0, vis, 0.0025)]
    regions += [make_region(k + 1, o, 0.003) for k, o in enumerate(occluders)]
    seg = Segmentation(regions=regions, target_index=0, on_top={0: list(range(1, len(regions)))})
    return seg, true_pts, true_outline, 1.0 - visible.mean()


def dense_outline(outline: np.ndarray, per_edge: int = 5) -> np.ndarray:
    """A closed outline (M, 2) with `per_edge` evenly spaced points on each edge, so that the
    outline Chamfer measures the distance to the curve, not to its vertices."""
    return np.vstack(
        [
            outline[k]
            + np.linspace(0, 1, per_edge, endpoint=False)[:, None]
            * (outline[(k + 1) % len(outline)] - outline[k])
            for k in range(len(outline))
        ]
    )


# ---------------------------------------------------------------------------------------------
# Simulator scenes: the station's lumped bags settle on the target; perception segments the
# rendered frame; the truth is the target rendered alone (the other bags moved out of view in a
# copy of the context: evaluation only, the simulation itself is untouched).


def pile_scenario(n_over: int, seed: int):
    """The red target on the table, bent in plane, and `n_over` bags dropped partly over it
    (random offsets and yaws, stacked in spawn order); the pile settles SIM_SETTLE_S.

    The target's rest bend per hinge is drawn from +-(SIM_BEND_DEG): with the 3 cells that is
    20-50 deg end to end, the range of the synthetic cases' banana shapes (23-53 deg)."""
    from pile_retrieval.diagrams.scenario import BagSpec, Scenario
    from pile_retrieval.diagrams.scenario_checks import validate_scenario

    rng = np.random.default_rng(seed)
    L, W, H = BAG
    yaw_t = float(rng.uniform(-30, 30))
    bend = float(rng.uniform(*SIM_BEND_DEG) * rng.choice([-1, 1]))
    bags = [
        BagSpec(
            name="red",
            color=[0.8, 0.1, 0.1],
            size=list(BAG),
            mass=0.15,
            xyz=[0.6 + rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 0.5 * H + 0.001],
            rpy_deg=[0, 0, yaw_t],
            bend_deg=bend,
        )
    ]
    for k in range(n_over):
        ang = rng.uniform(-np.pi, np.pi)
        r = rng.uniform(0.035, 0.085)
        x, y = bags[0].xyz[0] + r * np.cos(ang), bags[0].xyz[1] + r * np.sin(ang)
        bags.append(
            BagSpec(
                name=SIM_COLORS[k][0],
                color=SIM_COLORS[k][1],
                size=list(BAG),
                mass=0.15,
                xyz=[float(x), float(y), 1.5 * H + 0.005 + k * (H + 0.006)],
                rpy_deg=[0, 0, float(rng.uniform(-90, 90))],
            )
        )
    s = Scenario(
        name=f"pile_{n_over}_{seed}", bag_model="lumped", seed=seed, target="red", bags=bags
    )
    s.station.settle_time = SIM_SETTLE_S
    # Nothing is grasped in these scenes; the gripper only has to be wide enough for the
    # scenario's check that the target could be.
    s.station.gripper.max_opening = BAG[1] + 2 * s.planner.config.grasp.clearance
    validate_scenario(s)
    return s


def _camera_frame(diagram, context) -> tuple:
    """(rgb, depth, label (H, W)) images of the station's camera."""
    rgb = diagram.GetOutputPort("camera.color_image").Eval(context).data
    depth = diagram.GetOutputPort("camera.depth_image").Eval(context).data
    label = diagram.GetOutputPort("camera.label_image").Eval(context).data[:, :, 0]
    return rgb, depth, label


def _target_alone(handles, context, X_WC) -> np.ndarray:
    """The target's points (N, 3) as the camera sees it with every other bag moved 5 m away:
    in a clone of `context`, each other bag's floating cell is moved (its pose read from the
    station's "body_poses" through truth.bag_state's layouts); the rest of the chain follows."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.tree import BodyIndex

    from pile_retrieval.systems.camera import depth_to_points, intrinsics
    from pile_retrieval.truth.bag_state import layouts_of

    sc, plant, d = handles.scenario, handles.plant, handles.diagram
    ctx2 = context.Clone()
    pc2 = plant.GetMyMutableContextFromRoot(ctx2)
    poses = d.GetOutputPort("body_poses").Eval(ctx2)
    floating = set(plant.GetFloatingBaseBodies())
    for lay in layouts_of(handles):
        if lay.name == sc.target:
            continue
        for i in lay.bodies:
            if BodyIndex(i) in floating:
                X = poses[i]
                plant.SetFreeBodyPose(
                    pc2,
                    plant.get_body(BodyIndex(i)),
                    RigidTransform(X.rotation(), X.translation() + [5.0, 0, 0]),
                )
    _, depth2, label2 = _camera_frame(d, ctx2)
    dd = np.asarray(depth2, dtype=np.float32)[:, :, 0]
    fx, fy, cx, cy = intrinsics(dd.shape[1], dd.shape[0], sc.camera.fov_y_deg)
    pts, pix = depth_to_points(dd, fx, fy, cx, cy, X_WC, sc.camera.depth_range)
    return pts[label2[pix[:, 0], pix[:, 1]] == handles.bag_labels[sc.target]]


def simulator_case(n_over: int, seed: int) -> tuple:
    """The pile of pile_scenario settled with the arm held at the station's start (its
    initial_iiwa_q and initial_opening), one camera frame segmented. Returns (segmentation or
    None when perception does not find the target, true target points (N, 3), occluded
    fraction of the target's pixels)."""
    from pydrake.systems.analysis import Simulator

    from pile_retrieval.diagrams.perception_config import segmenter_setup
    from pile_retrieval.diagrams.station import MakeStation, settle

    sc = pile_scenario(n_over, seed)
    h = MakeStation(sc)
    d = h.diagram
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    d.GetInputPort("iiwa.position").FixValue(ctx, np.array(sc.station.initial_iiwa_q))
    d.GetInputPort("gripper.position").FixValue(ctx, [sc.station.initial_opening])
    sim.Initialize()
    settle(sim, sc.station.settle_time)
    X_WC = d.GetOutputPort("camera.X_WC").Eval(ctx)
    rgb, depth, label = _camera_frame(d, ctx)
    seg = segmenter_setup(sc).segment(rgb, depth, X_WC)
    n_vis = int((label == h.bag_labels[sc.target]).sum())
    true_pts = _target_alone(h, ctx, h.X_WC)  # back-projected from the true camera pose
    occ = 1.0 - n_vis / max(len(true_pts), 1)
    return (None if seg.target_index is None else seg), true_pts, occ


# ---------------------------------------------------------------------------------------------
# Scores


def evaluate_case(seg, true_pts, true_fp, template, cfg, grid, true_outline=None) -> list:
    """The three methods on one case: Chamfer (mm) of T_e to the true target's points, IoU of
    the footprints on the TableGrid, wall time (ms); and the Chamfer (mm, xy) of T_e's outline
    to the true outline (by default the outline of the true points)."""
    if true_outline is None:
        true_outline = outline_from_points_xy(true_pts[:, :2], 0.002, 0.0025)
    rows = []
    for m in METHODS:
        t0 = time.perf_counter()
        est = estimate_from_segmentation(template, seg, cfg, m, grid)
        ms = 1e3 * (time.perf_counter() - t0)
        if est.method == "none":
            cd, fi, co = float("nan"), 0.0, float("nan")
        else:
            cd = 1e3 * chamfer(est.points, true_pts)
            fi = iou(est.footprint, true_fp)
            co = 1e3 * chamfer(est.outline[:, :2], true_outline)
        rows.append(
            dict(
                method=m,
                ran=est.method,
                chamfer_mm=cd,
                footprint_iou=fi,
                ms=ms,
                outline_chamfer_mm=co,
                n_fixed=est.n_fixed,
                n_occluded=est.n_occluded,
            )
        )
    return rows


def shape_floor(template, true_pts, true_outline, cfg) -> tuple:
    """How far the true target's outline is from any rigid pose of the template, and from a
    TPS warp of it, with nothing hidden (mm, outline Chamfer): the rigid stage on the true
    outline, then plain TPS-RPM from there. Their difference is all that a non-rigid
    registration can gain over a rigid one on this case, whatever the occlusion."""
    b = downsample_xy(true_outline, cfg.boundary_spacing)
    X_WB, _ = rigid_register_xy(template, b, true_pts[:, :2], true_pts[:, :2], cfg)
    V = apply_xy(X_WB, template.outline)
    rigid = 1e3 * chamfer(V, true_outline)
    warped = 1e3 * chamfer(tps_rpm(V, b, cfg).fV, true_outline)
    return rigid, warped


def _progress(jobs: list, desc: str, show: bool):
    if not show:
        return jobs
    from tqdm import tqdm

    return tqdm(jobs, desc=desc)


def synthetic_cases(
    configs: dict, trials: int, template: Template, grid: TableGrid, progress: bool = True
) -> list:
    """Rows (one per case, config and method) of `trials` synthetic cases per OCCLUSIONS
    level; trial t at level occ has the seed 1000 t + 100 occ."""
    cases = []
    jobs = [(occ, t) for occ in OCCLUSIONS for t in range(trials)]
    for occ, t in _progress(jobs, "synthetic", progress):
        seg, tp, to, real = synthetic_case(occ, 1000 * t + int(100 * occ), template)
        dense = dense_outline(to)
        floor = shape_floor(template, tp, dense, RegistrationConfig())
        for cname, cfg in configs.items():
            for r in evaluate_case(
                seg, tp, footprint_on_grid(to, grid), template, cfg, grid, dense
            ):
                cases.append(
                    dict(
                        source="synthetic",
                        config=cname,
                        occlusion=occ,
                        real_occlusion=real,
                        trial=t,
                        rigid_floor_mm=floor[0],
                        tps_floor_mm=floor[1],
                        **r,
                    )
                )
    return cases


def simulator_cases(
    configs: dict,
    seeds: int,
    template: Template,
    grid: TableGrid,
    max_on_top: int = MAX_ON_TOP,
    progress: bool = True,
    log=print,
) -> list:
    """Rows (one per pile, config and method) of `seeds` simulator piles for each number of
    bags on top, 0..max_on_top; grouped by measured occlusion (sim_bin). A pile where
    perception does not find the target is left out (and said through `log`)."""
    cases = []
    jobs = [(k, s) for k in range(max_on_top + 1) for s in range(seeds)]
    for k, sd in _progress(jobs, "simulator", progress):
        seg, tp, occ = simulator_case(k, sd)
        if seg is None:
            log(f"simulator pile {k} bags seed {sd}: perception did not find the target")
            continue
        true_fp = grid.occupancy(tp, dilate_px=1)
        floor = shape_floor(
            template, tp, outline_from_points_xy(tp[:, :2], 0.002, 0.0025), RegistrationConfig()
        )
        for cname, cfg in configs.items():
            for r in evaluate_case(seg, tp, true_fp, template, cfg, grid):
                cases.append(
                    dict(
                        source="simulator",
                        config=cname,
                        occlusion=sim_bin(occ),
                        real_occlusion=occ,
                        bags_on_top=k,
                        trial=sd,
                        rigid_floor_mm=floor[0],
                        tps_floor_mm=floor[1],
                        **r,
                    )
                )
    return cases


def sim_bin(occ: float) -> float:
    """The level of SIM_LEVELS nearest a measured occluded fraction."""
    return float(SIM_LEVELS[int(np.argmin(np.abs(np.array(SIM_LEVELS) - occ)))])


def paired(sel: list, a: str, b: str, key: str) -> tuple:
    """Paired difference of `key` between methods a and b over the same cases: (mean, standard
    error, cases where a is lower, number of cases)."""
    by = {}
    for c in sel:
        k = (c["trial"], c["occlusion"], c.get("bags_on_top"), c["real_occlusion"])
        by.setdefault(k, {})[c["method"]] = c[key]
    d = np.array(
        [
            v[a] - v[b]
            for v in by.values()
            if a in v and b in v and np.isfinite(v[a]) and np.isfinite(v[b])
        ]
    )
    if len(d) < 2:
        return float("nan"), float("nan"), 0, len(d)
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d))), int((d < 0).sum()), len(d)


# ---------------------------------------------------------------------------------------------
# Report


def summary_lines(cases: list, label: str) -> list:
    """The table of one config: per source, occlusion level and method the number of cases,
    mean Chamfer, mean IoU, median time, the fraction that ran a TPS method, mean outline
    Chamfer."""
    lines = [
        "",
        label,
        f"{'source':10s} {'occl':>5s} {'method':18s} {'n':>3s} {'chamfer_mm':>11s} "
        f"{'IoU':>6s} {'ms med':>7s} {'ran TPS':>7s} {'outline_mm':>10s}",
    ]
    keys = sorted({(c["source"], c["occlusion"]) for c in cases})
    for src, occ in keys:
        for m in METHODS:
            sel = [
                c
                for c in cases
                if c["source"] == src and c["occlusion"] == occ and c["method"] == m
            ]
            if not sel:
                continue
            cd = np.array([c["chamfer_mm"] for c in sel])
            lines.append(
                f"{src:10s} {occ:5.2f} {m:18s} {len(sel):3d} {np.nanmean(cd):11.2f} "
                f"{np.mean([c['footprint_iou'] for c in sel]):6.3f} "
                f"{np.median([c['ms'] for c in sel]):7.1f} "
                f"{np.mean([c['ran'] != 'icp' for c in sel]):7.2f} "
                f"{np.nanmean([c['outline_chamfer_mm'] for c in sel]):10.2f}"
            )
    return lines


def _mean_by_method(sel: list, key: str, keep, skip_nan: bool = True) -> dict:
    """method -> mean of `key` over the cases whose occlusion level passes `keep`, without the
    cases lacking an estimate (nan) unless skip_nan is off; nan where there are none."""
    out = {}
    for m in METHODS:
        v = np.array([c[key] for c in sel if c["method"] == m and keep(c["occlusion"])], float)
        if not len(v) or (skip_nan and np.all(np.isnan(v))):
            out[m] = float("nan")
        else:
            out[m] = float(np.nanmean(v) if skip_nan else np.mean(v))
    return out


def _check_line(cname: str, src: str, sel: list) -> str:
    """The strict checks on the means: at 40-70 % the modified TPS-RPM below plain TPS-RPM and
    ICP; at 0 % within 10 % of the best; with the outline means and (not a check) > 70 %."""
    hi = _mean_by_method(sel, "chamfer_mm", lambda o: 0.4 <= o <= 0.7)
    vh = _mean_by_method(sel, "chamfer_mm", lambda o: o > 0.7, skip_nan=False)
    lo = _mean_by_method(sel, "chamfer_mm", lambda o: o == 0.0)
    ol = _mean_by_method(sel, "outline_chamfer_mm", lambda o: 0.4 <= o <= 0.7)
    ok_hi = hi["modified_tps_rpm"] < min(hi["icp"], hi["tps_rpm"])
    ok_lo = lo["modified_tps_rpm"] <= 1.1 * min(lo.values())

    def fmt(d, digits):
        return ", ".join(f"{m} {v:.{digits}f}" for m, v in d.items())

    return (
        f"{cname:10s} {src:10s} 40-70%: {fmt(hi, 3)} -> {'PASS' if ok_hi else 'FAIL'};  "
        f"0%: {fmt(lo, 3)} -> {'PASS' if ok_lo else 'FAIL'}; outline 40-70%: {fmt(ol, 2)}"
        + ("" if np.isnan(vh["icp"]) else f"; >70% (not a check): {fmt(vh, 2)}")
    )


def _paired_line(src: str, sel: list) -> str:
    """The paired differences at 40-70 %, modified TPS-RPM minus each other method, of the
    surface and of the outline Chamfer: "lower" / "higher" when the mean is more than two
    standard errors from 0, else "tie"."""
    hsel = [c for c in sel if 0.4 <= c["occlusion"] <= 0.7]
    parts = []
    for key in ("chamfer_mm", "outline_chamfer_mm"):
        for other in ("icp", "tps_rpm"):
            mu, se, wins, n = paired(hsel, "modified_tps_rpm", other, key)
            verdict = "tie" if not abs(mu) > 2 * se else ("lower" if mu < 0 else "higher")
            parts.append(
                f"{'surface' if key == 'chamfer_mm' else 'outline'} mod-{other} "
                f"{mu:+.3f} +- {se:.3f} ({wins}/{n} lower: {verdict})"
            )
    return f"{'':10s} {src:10s} paired 40-70%: " + "; ".join(parts)


def criteria_lines(cases: list, config_names: list) -> list:
    """The done-when checks, per config and source: at the >= 40 % levels (0.4, 0.6, 0.7) the
    modified TPS-RPM's mean Chamfer below plain TPS-RPM's and ICP's; at 0 % within 10 % of the
    best method. Besides that strict comparison of the means (PASS/FAIL), the paired
    difference per case says whether a difference is beyond noise (_paired_line)."""
    lines = ["", "done-when checks (mean Chamfer, mm)"]
    for cname in config_names:
        for src in ("synthetic", "simulator"):
            sel = [c for c in cases if c["config"] == cname and c["source"] == src]
            if sel:
                lines += [_check_line(cname, src, sel), _paired_line(src, sel)]
    return lines


def deformation_lines(cases: list) -> list:
    """How far the true targets are from rigid: per source the mean outline Chamfer of the
    best rigid template pose and of its TPS-RPM warp with nothing hidden, and their
    difference (what non-rigid registration can gain)."""
    lines = [
        "",
        "in-plane deformation of the true targets (outline Chamfer, mm, nothing hidden:"
        " best rigid template pose / TPS-RPM warp of it; the difference bounds what"
        " non-rigid registration can gain)",
    ]
    for src in ("synthetic", "simulator"):
        sel = [
            c
            for c in cases
            if c["source"] == src and c["config"] == "default" and c["method"] == "icp"
        ]
        if not sel:
            continue
        r = np.array([c["rigid_floor_mm"] for c in sel])
        w = np.array([c["tps_floor_mm"] for c in sel])
        se = np.std(r - w, ddof=1) / np.sqrt(len(r)) if len(r) > 1 else float("nan")
        lines.append(
            f"{src:10s} rigid {r.mean():.2f}, TPS {w.mean():.2f}, gain "
            f"{np.mean(r - w):.2f} +- {se:.2f} over {len(r)} cases"
        )
    return lines


def report_lines(cases: list, config_names: list) -> list:
    """The whole printed report: a table per config, the checks, the targets' deformation."""
    lines = []
    for cname in config_names:
        lines += summary_lines([c for c in cases if c["config"] == cname], f"config {cname}")
    return lines + criteria_lines(cases, config_names) + deformation_lines(cases)


def plot(cases: list, path) -> None:
    """Chamfer against the measured occluded fraction, one panel per source and config: every
    case, and the mean per occlusion bin of each method (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sources = sorted({c["source"] for c in cases})
    cnames = list(dict.fromkeys(c["config"] for c in cases))
    fig, axs = plt.subplots(
        len(sources), len(cnames), squeeze=False, figsize=(5.5 * len(cnames), 4.2 * len(sources))
    )
    bins = np.array([0.0, 0.1, 0.3, 0.5, 0.65, 1.01])
    for ax, (src, cname) in zip(axs.ravel(), [(s, c) for s in sources for c in cnames]):
        for m, col in zip(METHODS, ("tab:blue", "tab:orange", "tab:green")):
            sel = [
                c for c in cases if c["source"] == src and c["config"] == cname and c["method"] == m
            ]
            occ = np.array([c["real_occlusion"] for c in sel])
            cd = np.array([c["chamfer_mm"] for c in sel])
            ax.scatter(occ, cd, s=8, alpha=0.35, color=col)
            b = np.digitize(occ, bins) - 1
            ks = [k for k in range(len(bins) - 1) if np.any(b == k)]
            ax.plot(
                [occ[b == k].mean() for k in ks],
                [np.nanmean(cd[b == k]) for k in ks],
                "-o",
                color=col,
                label=m,
            )
        ax.set_xlabel("occluded fraction of the target (measured)")
        ax.set_ylabel("Chamfer distance to the true target (mm)")
        ax.set_title(f"{src}, config {cname}: mean per occlusion bin")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_results(cases: list, json_path, png_path=None) -> tuple:
    """Writes {"cases": [...]} to json_path and the plot to png_path (default: the JSON path
    with .png); returns both paths."""
    out = Path(json_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cases": cases}, indent=1))
    png = Path(png_path) if png_path else out.with_suffix(".png")
    png.parent.mkdir(parents=True, exist_ok=True)
    plot(cases, png)
    return out, png
