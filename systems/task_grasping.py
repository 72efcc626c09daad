"""Task-oriented grasps of a household object target: candidates, their geometry, the threshold
of "suitable", and the system that proposes them to the grasp metric.

One view of the target gives one cloud; on it:
  1. `task_cloud`: what the metric sees of the target, in W: the points of its shape estimate
     (the mesh at the estimated pose, systems/object_pose.py: the hidden part too, e.g. a
     handle under a bag; with `metric_from_model` off, or no posed mesh, the camera's points of
     the target region as well) and the table the camera sees around it (the metric's
     isolation removes a support plane, as in the demonstrations' scene clouds); the sampler
     and the geometry checks use the region's points with the estimate's (object_cloud);
  2. `sample_candidates`: parallel-jaw grasps on the object's points (the antipodal sampler,
     systems/antipodal.py) with approaches drawn from a set of directions over the upper
     hemisphere (side grasps too, not only against the surface normal), the contact point on
     the cloud, the fingertips `grasp_depth` past it: the demonstrations' convention;
  3. `gripper_boxes` / `boxes_contain`: the gripper's fingers and palm at a grasp and along its
     approach, as oriented boxes, and which points lie in them: a candidate is valid (Eq. 3:
     assuming no obstacles) when neither the table nor the target itself is in the way; the
     other regions' points whose columns (a seen surface and what is under it) meet the swept
     boxes are the obstacles that *BBox overlaps.
  4. `fit_to_part`: with the task's part box (the object spec's, at the estimated pose), each
     candidate is slid back along its approach until its fingertips stop short of the part's
     far face (a part taken from above, a rim band, is then held deeper while the contact
     stays in it: `part_tip_overreach`), and kept only where the pads' predicted contact (the
     middle of the object's surface each pad will press) lies inside the part with a margin
     and the pads still overlap the object: the patch the pads hold runs from where the
     object meets them down to their tips, so tips reaching past the part put its middle
     below the part (a mug's rim band) or the jaws on the body behind a handle;
  5. `suitability_threshold`: how high m_suit may be for a grasp to count as task-suitable: a
     quantile of the demonstrations' own leave-one-out m_suit (each demonstration scored
     against the others) times a margin, so the threshold follows each demonstration set's
     spread rather than a number tuned to one object.

Frames: W world (table top z = 0); C camera; G gripper (models/robot.py: +z_G approach, +y_G
closing, origin at the pad centre); O the object's mesh frame.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F
from scipy.spatial import cKDTree

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems import checks
from pile_retrieval.systems.antipodal import sample_antipodal_grasps
from pile_retrieval.systems.camera import as_matrix, depth_to_points, intrinsics
from pile_retrieval.systems.grasp_metric import METRIC_KEYS, demo_m_suit
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.part_sampler import sample_on_part
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.task_grasp_metric_system import CandidateGrasp


@dataclass
class TaskGraspConfig:
    # Candidates proposed per view (the grasp metric scores each), drawn in batches of that
    # many raw samples, at most max_batches.
    candidates: int = 50
    max_batches: int = 20
    # Approach directions: elevations below the horizontal (deg; 90 = straight down) and
    # azimuths per elevation (evenly spaced); each sample adds a jitter (deg).
    approach_elevations_deg: list[float] = field(default_factory=lambda: [0.0, 30.0, 60.0, 90.0])
    approach_azimuths: int = 12
    approach_jitter_deg: float = 8.0
    # Fraction of the raw samples whose contact is drawn within demonstrated_radius (m) of a
    # demonstrated contact carried to the target's estimated pose, approaching as that
    # demonstration did (jittered): the sampler also looks where the demonstrator grasped (a
    # handle is a few per cent of a mug's surface); the metric scores every candidate alike.
    demonstrated_fraction: float = 0.5
    demonstrated_radius: float = 0.015
    # The fingertips reach this far past the contact point (the demonstrations' grasp_depth).
    grasp_depth: float = 0.03
    # Gap between the object and each pad before closing, m; at least min_clearance where the
    # object is nearly as wide as the jaws open (a mug taken across its rim): the widest object
    # is max_opening - 2 min_clearance.
    clearance: float = 0.01
    min_clearance: float = 0.004
    # Table: the gripper's boxes must stay this far above the table top, m.
    table_clearance: float = 0.004
    # The approach is checked over this length behind the grasp (the pre-grasp line), m, in
    # steps of sweep_step.
    sweep: float = 0.12
    sweep_step: float = 0.02
    # Boxes are grown by this margin when testing points against them, m.
    margin: float = 0.004
    # At most this many of the target's own points may lie in the fingers or the palm.
    max_self_points: int = 8
    # Obstacle points (of other regions) in the swept boxes up to this count are none.
    max_obstacle_points: int = 5
    # With the task's part known (TaskPart): the fingertips stop part_tip_margin short of the
    # part's far face along the part's approach; the pads' predicted contact lies at least
    # part_margin inside the part box (at most a quarter of its size on each axis); each pad
    # overlaps the object at least min_pad_overlap along the approach. An approach further
    # than part_max_angle_deg from the part's own is slid no further (only its contact checked).
    fit_part: bool = True
    part_tip_margin: float = 0.002
    # Where the part is taken from above (a rim band), the fingertips may then reach up to
    # part_tip_overreach (m) past its far face, as deep as the pads' predicted contact stays
    # part_margin inside the part and the fingers meet nothing of the object: pads on a 2 cm
    # rim band hold its top edge alone (the mug tilts in the pads and slips out on the lift);
    # the contact still lies in the band. 0: they stop at the far face.
    part_tip_overreach: float = 0.01
    part_margin: float = 0.004
    min_pad_overlap: float = 0.01
    part_max_angle_deg: float = 60.0
    # When the arm reaches none of the candidates (a handle turned away from it: the task's
    # approach then points back at the robot), the most suitable valid ones (at most
    # turn_candidates) are turned about their closing axis, through the pads' centre, toward
    # straight down, in steps of turn_step_deg up to turn_max_deg: the pads keep pinching the
    # same part while the approach comes from above, where the arm reaches. 0 turns: none.
    turn_candidates: int = 10
    turn_step_deg: float = 15.0
    turn_max_deg: float = 60.0
    # With the task's part and the target's pose known, part_candidates of the candidates are
    # drawn on the posed mesh's part itself (systems/part_sampler.py: contacts on the part's
    # surface, approaches within part_cone_deg of the part's, half of them within
    # approach_jitter_deg of it), each placed by fit_to_part and
    # checked against the observed object cloud as any candidate is; the cloud sampler draws
    # the rest. A handle half hidden or thin in the cloud still gets candidates. 0: none.
    part_candidates: int = 10
    part_cone_deg: float = 45.0
    # When the arm reaches none of the suitable valid candidates (nor any turned one), the
    # target is pushed along the table where a predicted push brings one in reach
    # (systems/task_push.py), at most target_pushes times since the last successful pick (0:
    # never); the closed fingertips push target_push_height (m) above the table, at most at
    # the region's mid-height; target_push_grasps of the most suitable are checked per push.
    target_pushes: int = 2
    target_push_height: float = 0.02
    target_push_grasps: int = 4
    # The arm's links from link 2 to the flange (robot.iiwa_link_shapes, as capsules) must stay
    # this far above the table (m) at the pre-grasp, the grasp and the place for a grasp to
    # count as reachable: a low side grasp otherwise lays the wrist on the table, which stops
    # the pads short of the part and the jaws close on nothing. < 0: not checked.
    arm_table_clearance: float = 0.005
    # For a grasp that would pick the target at once (nothing in its gripper's way), nor may
    # those links come within arm_scene_clearance (m) of what the camera sees of the other
    # regions (each seen point and what lies under it, systems/arm_clearance.py) at those
    # poses, beyond max_obstacle_points points: a side grasp past a bag otherwise rests the
    # wrist on the bag, which stops the pads short of the part (the jaws close on nothing).
    # < 0: not checked.
    arm_scene_clearance: float = 0.005
    # With the target's mesh posed, the posed mesh is a rigid obstacle to every other
    # region's grasp (Scene.make_solid): the fingers of a bag's grasp stop above it and may
    # not land on it even where the camera missed it (a mug's thin rim lost at a depth edge,
    # a handle under the bag). false: the target as seen, an obstacle like any bag. On the
    # dev trials (0-4), paired with it off: d435, the six pour piles, 30 episodes: task grasps
    # 20 -> 24, retrieved 28 -> 24 (one gained, five lost: three after a carry of the target
    # left it off its place, two after its handle grasps missed again and again); ideal, the
    # 12 task piles, 60: task grasps 58 -> 59, retrieved 58 -> 58.
    solid_target: bool = True
    # With the target's pose estimated (its mesh posed on the region), the region's points
    # farther than model_distance (m) from the posed mesh are not the object: the segmenter's
    # region may run onto a neighbour of a like color (a white mug's onto a pale bag's top),
    # and those points would stand between the pads. 0: keep every region point.
    model_distance: float = 0.015
    # With the target's mesh posed, the metric's cloud is the posed mesh's points and the seen
    # table, without the region's own points: the demonstrations' clouds are the mesh's
    # surface, and a stereo camera's noise lies on the region's points. On the dev trials
    # (0-4) with d435, pour piles, 15 episodes paired: 11 -> 12 task grasps, 12 -> 15
    # retrieved; ideal, 60: 58 -> 58. One captured decision scored again offline gave other
    # scores, and another threshold, in each new process (cause not found), so one decision's
    # scores are no evidence either way. false: the region's points too.
    metric_from_model: bool = True
    # Table points around the target kept for the metric's cloud (radius, m), and the height
    # below which a background point is table.
    scene_radius: float = 0.22
    table_z: float = 0.006
    # Task-suitable: m_suit <= quantile(demonstrations' leave-one-out m_suit) * margin (by
    # default: as close to the demonstrations as the median demonstration is to the others),
    # and in any case the min_suitable most suitable scorable candidates (0: none; a grasp is
    # then suitable on its own merit or not at all).
    suitable_quantile: float = 0.5
    suitable_margin: float = 1.0
    min_suitable: int = 0
    seed: int = 0


def check_task_grasp_config(c: TaskGraspConfig) -> None:
    checks.require(c.candidates >= 1, "candidates", c.candidates, "an integer >= 1")
    checks.require(c.max_batches >= 1, "max_batches", c.max_batches, "an integer >= 1")
    checks.require(
        c.approach_azimuths >= 1, "approach_azimuths", c.approach_azimuths, "an integer >= 1"
    )
    checks.require(
        len(c.approach_elevations_deg) >= 1
        and all(0.0 <= e <= 90.0 for e in c.approach_elevations_deg),
        "approach_elevations_deg",
        c.approach_elevations_deg,
        "a non-empty list of angles in [0, 90] degrees",
    )
    checks.at_least(
        c, ("grasp_depth", "sweep_step", "scene_radius", "suitable_margin"), 0.0, strict=True
    )
    checks.at_least(
        c,
        (
            "approach_jitter_deg",
            "clearance",
            "min_clearance",
            "table_clearance",
            "sweep",
            "margin",
            "max_self_points",
            "max_obstacle_points",
            "table_z",
            "part_tip_margin",
            "part_tip_overreach",
            "part_margin",
            "model_distance",
            "turn_candidates",
            "turn_max_deg",
            "part_candidates",
            "target_pushes",
            "target_push_grasps",
            "seed",
        ),
        0.0,
    )
    checks.in_range(c, "suitable_quantile", 0.0, 1.0)
    checks.in_range(c, "demonstrated_fraction", 0.0, 1.0)
    checks.at_least(c, ("demonstrated_radius", "min_pad_overlap"), 0.0, strict=True)
    checks.in_range(c, "part_max_angle_deg", 0.0, 90.0)
    checks.in_range(c, "part_cone_deg", 0.0, 90.0)
    checks.at_least(c, ("turn_step_deg", "target_push_height"), 0.0, strict=True)
    checks.require(c.min_suitable >= 0, "min_suitable", c.min_suitable, "an integer >= 0")


# ---------------------------------------------------------------------------------------------
# Clouds and candidates.


def approach_directions(cfg: TaskGraspConfig) -> np.ndarray:
    """(K, 3) unit approach directions in W: for each elevation e below the horizontal, the
    azimuths k 2 pi / n (one direction, straight down, at e = 90)."""
    out = []
    for e in np.radians(cfg.approach_elevations_deg):
        n = 1 if abs(e - np.pi / 2) < 1e-9 else cfg.approach_azimuths
        for k in range(n):
            a = 2 * np.pi * k / n
            out.append([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), -np.sin(e)])
    return np.asarray(out)


def object_cloud(
    seg: Segmentation, te: TargetEstimate | None, model_distance: float = 0.0
) -> np.ndarray:
    """The target region's points with the shape estimate's, W (module docstring, 1). With a
    pose estimate (te.X_WO: the object's mesh posed, its points te.points) and model_distance
    > 0, only the region's points within model_distance of the posed mesh."""
    t = seg.target_index
    region = np.asarray(seg.regions[t].points, float).reshape(-1, 3) if t is not None else None
    model = (
        np.asarray(te.points, float).reshape(-1, 3)
        if te is not None and te.points is not None and len(te.points)
        else None
    )
    if region is not None and len(region) and model is not None and model_distance > 0:
        if te is not None and te.X_WO is not None:
            d, _ = cKDTree(model).query(region, distance_upper_bound=model_distance)
            region = region[np.isfinite(d)]
    obj = [c for c in (region, model) if c is not None]
    return np.vstack(obj) if obj else np.zeros((0, 3))


def task_cloud(
    seg: Segmentation,
    te: TargetEstimate | None,
    depth: np.ndarray,
    X_WC,
    camera: tuple,
    cfg: TaskGraspConfig,
) -> tuple:
    """(object points W, table points W): object_cloud (with cfg.metric_from_model and a
    posed mesh, the mesh's points alone), and the camera's table points within scene_radius of
    them."""
    mesh = te.points if te is not None and te.X_WO is not None else None
    if cfg.metric_from_model and mesh is not None and len(mesh):
        obj = np.asarray(mesh, float).reshape(-1, 3)
    else:
        obj = object_cloud(seg, te, cfg.model_distance)
    if not len(obj):
        return obj, np.zeros((0, 3))
    fx, fy, cx, cy = camera
    P, pix = depth_to_points(depth, fx, fy, cx, cy, as_matrix(X_WC))
    c = obj.mean(axis=0)
    near = np.hypot(P[:, 0] - c[0], P[:, 1] - c[1]) <= cfg.scene_radius
    background = (
        seg.region_image[pix[:, 0], pix[:, 1]] < 0
        if seg.region_image is not None
        else np.ones(len(P), bool)
    )
    return obj, P[near & background & (P[:, 2] <= cfg.table_z)]


def demonstrated_grasps(records) -> tuple:
    """(contacts (n, 3), approaches (n, 3)) of demonstration records (GraspRecord with X_CO) in
    their object's frame O."""
    recs = [r for r in records if r.X_CO is not None]
    p = np.array([np.linalg.solve(r.X_CO, np.append(r.p_C, 1.0))[:3] for r in recs]).reshape(-1, 3)
    a = np.array([np.asarray(r.X_CO)[:3, :3].T @ np.asarray(r.X_CG)[:3, 2] for r in recs]).reshape(
        -1, 3
    )
    return p, a


def sample_candidates(
    object_W: np.ndarray,
    X_WC,
    gripper: GripperGeometry,
    cfg: TaskGraspConfig,
    rng,
    seeds_W=None,
    fit: Callable[[np.ndarray], np.ndarray | None] | None = None,
) -> list:
    """Up to cfg.candidates grasps (X_WG 4x4, contact p_W) on the object's points: the antipodal
    sampler run in the camera frame (its normals face the camera) with the approaches of
    `approach_directions` (rotated into C), and a fraction cfg.demonstrated_fraction seeded by
    seeds_W (contacts, approaches in W: demonstrated grasps at the estimated pose), if any.
    fit: X_WG -> the grasp placed on the task's part, or None where it cannot be
    (fit_to_part); when it places none, the samples as drawn."""
    X_WC = as_matrix(X_WC)
    X_CW = np.linalg.inv(X_WC)
    P_C = object_W @ X_CW[:3, :3].T + X_CW[:3, 3]
    dirs_C = approach_directions(cfg) @ X_CW[:3, :3].T
    seeds = None
    if seeds_W is not None and len(seeds_W[0]):
        seeds = (
            np.asarray(seeds_W[0]) @ X_CW[:3, :3].T + X_CW[:3, 3],
            np.asarray(seeds_W[1]) @ X_CW[:3, :3].T,
        )
    out: list = []
    unfit: list = []
    # Most raw samples cannot be grasped (the bottom, across a body wider than the jaws open):
    # draw in batches until enough pass or max_batches are spent.
    for _ in range(cfg.max_batches):
        for X_CG, p_C in sample_antipodal_grasps(
            P_C,
            cfg.candidates,
            rng,
            gripper,
            approach_jitter_deg=cfg.approach_jitter_deg,
            grasp_depth=cfg.grasp_depth,
            clearance=2 * cfg.min_clearance,
            approaches=dirs_C,
            seeds=seeds,
            seed_fraction=cfg.demonstrated_fraction,
            seed_radius=cfg.demonstrated_radius,
        ):
            X_WG, p_W = X_WC @ X_CG, X_WC[:3, :3] @ p_C + X_WC[:3, 3]
            if fit is not None:
                X_fit = fit(X_WG)
                if X_fit is None:
                    if len(unfit) < cfg.candidates:
                        unfit.append((X_WG, p_W))
                    continue
                X_WG = X_fit
            # the sampler measures the width on a thin slab at the contact; the pads span more
            if not geometry_problem(X_WG, object_W, gripper, cfg):
                out.append((X_WG, p_W))
                if len(out) == cfg.candidates:
                    return out
    if not out:
        out = [(X, p) for X, p in unfit if not geometry_problem(X, object_W, gripper, cfg)]
    return out


# ---------------------------------------------------------------------------------------------
# The gripper as boxes.


def gripper_boxes(X_WG: np.ndarray, opening: float, g: GripperGeometry) -> list:
    """[(centre W, R_WB, half-extents)] of the two fingers and the palm at X_WG (4x4) with
    the jaws `opening` apart."""
    R, p = X_WG[:3, :3], X_WG[:3, 3]
    fx, fy, fz = g.finger_size
    px, py, pz = g.palm_size
    out = []
    for sign in (1.0, -1.0):
        c = np.array([0.0, sign * (0.5 * opening + 0.5 * fy), 0.0])
        out.append((p + R @ c, R, 0.5 * np.array([fx, fy, fz])))
    c = np.array([0.0, 0.0, -0.5 * g.pad_height - 0.5 * pz])
    out.append((p + R @ c, R, 0.5 * np.array([px, py, pz])))
    return out


def swept_boxes(
    X_WG: np.ndarray, opening: float, g: GripperGeometry, sweep: float, step: float
) -> list:
    """The gripper's boxes at the grasp and at every `step` back along the approach, up to
    `sweep` (the pre-grasp line). The approach z_G is an axis of every box, so where a box is
    at least `step` long along it its copies overlap into one box that long plus the sweep:
    that one box stands for them (the same points inside)."""
    shifts = np.arange(0.0, sweep + 1e-9, step)
    z = X_WG[:3, 2]
    out = []
    for c, R, h in gripper_boxes(X_WG, opening, g):
        if step <= 2 * h[2] + 1e-12:
            out.append((c - 0.5 * shifts[-1] * z, R, h + [0.0, 0.0, 0.5 * shifts[-1]]))
        else:
            out += [(c - s * z, R, h) for s in shifts]
    return out


def boxes_contain(points: np.ndarray, boxes: list, margin: float = 0.0) -> np.ndarray:
    """Bool mask of the points inside any of the boxes (grown by margin)."""
    inside = np.zeros(len(points), bool)
    for c, R, h in boxes:
        local = (points - c) @ R
        inside |= np.all(np.abs(local) <= h + margin, axis=1)
    return inside


def boxes_meet_columns(points: np.ndarray, boxes: list, margin: float = 0.0) -> np.ndarray:
    """Bool mask of the points whose column (from the table up to the point: what a camera
    above knows of a surface it sees, 2.5-D) meets any of the boxes (grown by margin): the
    vertical segment clipped against each box's slabs. Columns are vertical, so each box
    clips only the points within its xy bounds; all (box, point) pairs in one batch."""
    points = np.asarray(points, float).reshape(-1, 3)
    hit = np.zeros(len(points), bool)
    if not len(points) or not boxes:
        return hit
    c = np.array([b[0] for b in boxes], float)
    R = np.array([b[1] for b in boxes], float)
    h = np.array([b[2] for b in boxes], float) + margin
    reach = np.einsum("bij,bj->bi", np.abs(R[:, :2, :]), h)  # xy half-extents
    box, idx = np.nonzero(
        np.all(np.abs(points[None, :, :2] - c[:, None, :2]) <= reach[:, None, :], axis=2)
    )
    if not len(idx):
        return hit
    top, Rb, hb = points[idx], R[box], h[box]
    a = np.einsum("ni,nij->nj", top * [1.0, 1.0, 0.0] - c[box], Rb)  # segment a + t d, t in [0, 1]
    d = top[:, 2:3] * Rb[:, 2, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-hb - a) / d
        t2 = (hb - a) / d
    par = np.abs(d) < 1e-12
    inside = np.abs(a) <= hb
    t_in = np.where(par, np.where(inside, 0.0, 2.0), np.minimum(t1, t2))
    t_out = np.where(par, np.where(inside, 1.0, -1.0), np.maximum(t1, t2))
    met = np.maximum(t_in.max(axis=1), 0.0) <= np.minimum(t_out.min(axis=1), 1.0)
    hit[idx[met]] = True
    return hit


def lowest_box_z(boxes: list) -> float:
    """Lowest z of any corner of the boxes."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return float(min(((signs * h) @ R.T + c)[:, 2].min() for c, R, h in boxes))


def closing_width(
    X_WG: np.ndarray, object_W: np.ndarray, g: GripperGeometry, cfg: TaskGraspConfig
) -> tuple:
    """(object width between the pads, opening before closing) of a grasp: the extent along
    y_G of the object's points in the pads' slab."""
    local = (object_W - X_WG[:3, 3]) @ X_WG[:3, :3]
    slab = (np.abs(local[:, 0]) <= 0.5 * g.pad_width) & (np.abs(local[:, 2]) <= 0.5 * g.pad_height)
    if not slab.any():
        return 0.0, g.max_opening
    ys = local[slab, 1]
    w = float(2 * np.max(np.abs(ys)))
    return w, float(min(w + 2 * cfg.clearance, g.max_opening))


def contact_width(
    X_WG: np.ndarray,
    object_W: np.ndarray,
    g: GripperGeometry,
    cfg: TaskGraspConfig,
    band: float = 0.01,
) -> float:
    """Width along y_G of the object's points within `band` of the contact point along the
    approach: grasp_depth short of the fingertips, or where the pads first meet the object
    when that is nearer the tips (a grasp slid back onto its part, fit_to_part)."""
    local = (object_W - X_WG[:3, 3]) @ X_WG[:3, :3]
    pad = np.abs(local[:, 0]) <= 0.5 * g.pad_width
    slab = pad & (np.abs(local[:, 2]) <= 0.5 * g.pad_height)
    z_p = g.tip_offset - cfg.grasp_depth
    if slab.any():
        z_p = max(z_p, float(local[slab, 2].min()))
    near = pad & (np.abs(local[:, 2] - z_p) <= band)
    return float(2 * np.max(np.abs(local[near, 1]))) if near.any() else 0.0


# ---------------------------------------------------------------------------------------------
# The task's part: where the pads will hold the object.


@dataclass
class TaskPart:
    """The task's part box and approach in the object's frame O (models/household.TaskSpec as
    arrays) and the object's surface points in O, which predict where the pads touch it."""

    center: np.ndarray
    size: np.ndarray
    axis: np.ndarray  # the task's approach in O, unit
    surface_O: np.ndarray  # (N, 3)
    normals_O: np.ndarray | None = None  # (N, 3) outward unit normals, None: not known

    @staticmethod
    def of(task_spec, surface_O: np.ndarray, normals_O=None) -> "TaskPart":
        a = np.asarray(task_spec.approach.axis, float)
        return TaskPart(
            np.asarray(task_spec.part.center, float),
            np.asarray(task_spec.part.size, float),
            a / np.linalg.norm(a),
            np.asarray(surface_O, float).reshape(-1, 3),
            None if normals_O is None else np.asarray(normals_O, float).reshape(-1, 3),
        )

    def far_depth(self) -> float:
        """The part box's far face along the approach: the largest p . axis over its corners."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return float(((self.center + 0.5 * signs * self.size) @ self.axis).max())

    def contains(self, p_O: np.ndarray, margin: float) -> bool:
        """Whether p_O lies in the box shrunk by margin (at most a quarter of each edge)."""
        m = np.minimum(margin, 0.25 * self.size)
        return bool(np.all(np.abs(np.asarray(p_O) - self.center) <= 0.5 * self.size - m))


def pad_contacts(
    X_OG: np.ndarray,
    surface_O: np.ndarray,
    g: GripperGeometry,
    touch: float = 0.003,
    normals_O: np.ndarray | None = None,
    face_deg: float = 30.0,
) -> tuple:
    """(predicted contact p_O or None, overlap): where closing jaws at X_OG (in O) press the
    object: on each side of the closing axis the surface points in the pads' slab within
    `touch` of the outermost one along y_G (what that pad meets); the contact is the mean of
    the two sides' centroids, the overlap the smaller of the two sides' extents along the
    approach. With normals_O, only points whose surface faces the pad within face_deg count
    (a pad closing on a curved wall's edge slides along it): a side with none is no contact
    (None)."""
    local = (np.asarray(surface_O, float) - X_OG[:3, 3]) @ X_OG[:3, :3]
    h = 0.5 * g.pad_height
    slab = (np.abs(local[:, 0]) <= 0.5 * g.pad_width) & (np.abs(local[:, 2]) <= h)
    if not slab.any():
        return None, 0.0
    pts, y = local[slab], local[slab, 1]
    masks = [y >= y.max() - touch, y <= y.min() + touch]
    if normals_O is not None:
        ny = (np.asarray(normals_O, float)[slab] @ X_OG[:3, :3])[:, 1]
        cos_f = np.cos(np.radians(face_deg))
        masks = [masks[0] & (ny >= cos_f), masks[1] & (ny <= -cos_f)]
        if not (masks[0].any() and masks[1].any()):
            return None, 0.0
    sides = [pts[m] for m in masks]
    c_G = 0.5 * (sides[0].mean(axis=0) + sides[1].mean(axis=0))
    overlap = min(float(s[:, 2].max() - s[:, 2].min()) for s in sides)
    return X_OG[:3, :3] @ c_G + X_OG[:3, 3], overlap


def fingertip_points(X_OG: np.ndarray, width: float, g: GripperGeometry) -> np.ndarray:
    """(4, 3) ends of the two pads' tip edges in O with the jaws `width` apart."""
    c = np.array(
        [
            [sx * 0.5 * g.pad_width, sy * 0.5 * width, g.tip_offset]
            for sx in (-1, 1)
            for sy in (-1, 1)
        ]
    )
    return c @ X_OG[:3, :3].T + X_OG[:3, 3]


def fit_to_part(
    X_WG: np.ndarray, X_WO: np.ndarray, part: TaskPart, g: GripperGeometry, cfg: TaskGraspConfig
) -> np.ndarray | None:
    """The candidate X_WG slid back along its approach so that its fingertips stop
    cfg.part_tip_margin short of the part's far face (along the part's approach; not for an
    approach further than cfg.part_max_angle_deg from it) and its jaws centred again on the
    object between them, or None when the pads' predicted
    contact then lies outside the part (by cfg.part_margin), a pad overlaps the object less
    than cfg.min_pad_overlap, or (with the part's normals) a pad meets no surface facing it."""
    X_OW = np.linalg.inv(X_WO)
    X_OG = X_OW @ X_WG
    z = X_OG[:3, 2]
    along = float(z @ part.axis)
    local = (part.surface_O - X_OG[:3, 3]) @ X_OG[:3, :3]
    slab = (np.abs(local[:, 0]) <= 0.5 * g.pad_width) & (np.abs(local[:, 2]) <= 0.5 * g.pad_height)
    width = float(2 * np.abs(local[slab, 1]).max()) if slab.any() else 0.0
    if along >= np.cos(np.radians(cfg.part_max_angle_deg)):
        deepest = float((fingertip_points(X_OG, width, g) @ part.axis).max())
        excess = deepest - (part.far_depth() - cfg.part_tip_margin)
        if excess > 0.0:
            X_OG = X_OG.copy()
            X_OG[:3, 3] -= (excess / along) * z
            # a tilted approach slid back moves the jaws sideways: centre them again on what
            # lies between them
            local = (part.surface_O - X_OG[:3, 3]) @ X_OG[:3, :3]
            h = 0.5 * g.pad_height
            slab = (np.abs(local[:, 0]) <= 0.5 * g.pad_width) & (np.abs(local[:, 2]) <= h)
            if slab.any():
                X_OG[:3, 3] += 0.5 * (local[slab, 1].max() + local[slab, 1].min()) * X_OG[:3, 1]
            X_OG = _deepest_on_part(X_OG, part, along, g, cfg)
    p_O, overlap = pad_contacts(X_OG, part.surface_O, g, normals_O=part.normals_O)
    if p_O is None or overlap < cfg.min_pad_overlap or not part.contains(p_O, cfg.part_margin):
        return None
    return X_WO @ X_OG


def _deepest_on_part(
    X_OG: np.ndarray, part: TaskPart, along: float, g: GripperGeometry, cfg
) -> np.ndarray:
    """X_OG (its fingertips at the part's far face, less the margin; `along`: its approach's
    cosine to the part's) moved on along its approach, when the part is taken from above (its
    approach within 45 deg of -z_O: the object hangs from the pads), its fingertips past that
    face by the largest of cfg.part_tip_overreach and 3 even steps down to a quarter of it at
    which the fingers, closed on what the pads hold at X_OG, meet none of the object's surface
    over their new length and cfg.part_tip_margin beyond (a handle's far face is the body), and
    the pads' predicted contact still lies cfg.part_margin inside the part; X_OG itself when
    none does."""
    if cfg.part_tip_overreach <= 0.0 or part.axis[2] > -math.cos(math.radians(45.0)):
        return X_OG
    local = (part.surface_O - X_OG[:3, 3]) @ X_OG[:3, :3]
    across = np.abs(local[:, 0]) <= 0.5 * g.pad_width
    held = across & (np.abs(local[:, 2]) <= 0.5 * g.pad_height)
    if not held.any():
        return X_OG
    half = float(np.abs(local[held, 1]).max())  # half the jaws' closed width
    y, z = np.abs(local[:, 1]), local[:, 2]
    fingers = across & (y >= half + 0.002) & (y <= half + g.finger_thickness)
    for past in np.linspace(cfg.part_tip_overreach, 0.0, 5)[:-1]:
        travel = (past + cfg.part_tip_margin) / along
        tip = g.tip_offset  # the tips' z in G, before the move
        if np.any(fingers & (z > tip) & (z <= tip + travel + cfg.part_tip_margin)):
            continue
        X = X_OG.copy()
        X[:3, 3] += travel * X_OG[:3, 2]
        p_O, overlap = pad_contacts(X, part.surface_O, g, normals_O=part.normals_O)
        if (
            p_O is not None
            and overlap >= cfg.min_pad_overlap
            and part.contains(p_O, cfg.part_margin)
        ):
            return X
    return X_OG


def turned_toward_above(X_WG: np.ndarray, angle_deg: float) -> np.ndarray:
    """The grasp X_WG (4x4) turned by angle_deg about its closing axis y_G through the pads'
    centre, in the sense that brings its approach z_G toward straight down (-z_W), no further
    than the most downward approach of that turn: the pads pinch the same place, the gripper
    comes from higher up. A grasp whose turn cannot lower its approach (z_G already the most
    downward of its plane) is returned as it is."""
    x, z = X_WG[:3, 0], X_WG[:3, 2]
    # z(phi) = cos(phi) z + sin(phi) x (a turn about y_G); its downward part -z_W . z(phi)
    # is largest at phi* = atan2(-x_z, -z_z)
    best = math.degrees(math.atan2(-x[2], -z[2]))
    phi = math.radians(float(np.clip(angle_deg, 0.0, abs(best))) * (1.0 if best >= 0 else -1.0))
    out = X_WG.copy()
    out[:3, 2] = math.cos(phi) * z + math.sin(phi) * x
    out[:3, 0] = math.cos(phi) * x - math.sin(phi) * z
    return out


def part_fitter(
    part: "TaskPart | None", te: TargetEstimate | None, g: GripperGeometry, cfg: TaskGraspConfig
) -> Callable[[np.ndarray], np.ndarray | None] | None:
    """X_WG -> the grasp placed on the task's part at the target's estimated pose (fit_to_part),
    or None without a part, a pose, or cfg.fit_part."""
    if part is None or not cfg.fit_part or te is None or te.X_WO is None:
        return None
    X_WO = np.asarray(te.X_WO, float)
    return lambda X_WG: fit_to_part(X_WG, X_WO, part, g, cfg)


def model_part_candidates(
    part: "TaskPart | None",
    te: TargetEstimate | None,
    object_W: np.ndarray,
    fit: Callable[[np.ndarray], np.ndarray | None] | None,
    g: GripperGeometry,
    cfg: TaskGraspConfig,
) -> list:
    """Up to cfg.part_candidates grasps [(X_WG, p_W)] drawn on the posed mesh's part
    (part_sampler.sample_on_part, seeded by cfg.seed + 1: the cloud sampler's draws stay as
    they were), each placed by `fit` and free of geometry_problem against object_W; none
    without a part, a pose or a fitter."""
    if part is None or fit is None or te is None or te.X_WO is None or cfg.part_candidates <= 0:
        return []
    return sample_on_part(
        part,
        np.asarray(te.X_WO, float),
        g,
        cfg.part_candidates,
        np.random.default_rng(cfg.seed + 1),
        fit,
        accept=lambda X: not geometry_problem(X, object_W, g, cfg),
        cone_deg=cfg.part_cone_deg,
        jitter_deg=cfg.approach_jitter_deg,
        grasp_depth=cfg.grasp_depth,
    )


@dataclass
class TaskCandidate:
    """One candidate grasp of the target, in W, with what the planner knows of it."""

    X_WG: np.ndarray
    p_W: np.ndarray
    opening: float = 0.0
    object_width: float = 0.0
    # The grasp metric's m_suit (lower = more suitable; inf: unscorable) and its verdict.
    m_suit: float = float("inf")
    suitable: bool = False
    # Eq. 3 without obstacles: the table and the target itself leave room for the gripper.
    valid: bool = False
    why_invalid: str = ""
    # Other regions' points in the gripper's swept boxes: {region index: count}.
    obstacles: dict = field(default_factory=dict)
    # Whether the arm reaches the grasp and its pre-grasp (None: not asked), and whether it
    # does so with its links clear of the bags the camera sees (None: not asked).
    reachable: bool | None = None
    arm_clear: bool | None = None

    @property
    def n_obstacle_points(self) -> int:
        return int(sum(self.obstacles.values()))


def geometry_problem(
    X_WG: np.ndarray, object_W: np.ndarray, g: GripperGeometry, cfg: TaskGraspConfig
) -> str:
    """Why the gripper cannot take the object at X_WG whatever else lies around ("" if it
    can): too wide between the pads; wider between them than at the contact (the jaws would
    meet another part first: a mug's body behind its handle); approach from below; the
    gripper (or its approach) in the table; the fingers or the palm on the object itself."""
    width, opening = closing_width(X_WG, object_W, g, cfg)
    if width > g.max_opening - 2 * cfg.min_clearance:
        return f"object {width:.3f} m wide between the pads"
    near = contact_width(X_WG, object_W, g, cfg)
    if width > near + 2 * cfg.clearance:
        return (
            f"the jaws would close on another part first ({width:.3f} m wide between the "
            f"pads, {near:.3f} m at the contact)"
        )
    if X_WG[2, 2] > 0.2:
        return "approach from below"
    if lowest_box_z(swept_boxes(X_WG, opening, g, cfg.sweep, cfg.sweep_step)) < cfg.table_clearance:
        return "the gripper would reach into the table"
    n = int(boxes_contain(object_W, gripper_boxes(X_WG, opening, g), -cfg.margin).sum())
    if n > cfg.max_self_points:
        return f"the fingers or palm would hit the target ({n} points)"
    return ""


def assess_candidate(
    c: TaskCandidate,
    seg: Segmentation,
    object_W: np.ndarray,
    g: GripperGeometry,
    cfg: TaskGraspConfig,
) -> TaskCandidate:
    """Fills opening, validity and obstacles of a candidate (module docstring, 3)."""
    X = c.X_WG
    c.object_width, c.opening = closing_width(X, object_W, g, cfg)
    c.why_invalid = geometry_problem(X, object_W, g, cfg)
    if c.why_invalid:
        return c
    sweep = swept_boxes(X, c.opening, g, cfg.sweep, cfg.sweep_step)
    c.valid = True
    t = seg.target_index
    for k, r in enumerate(seg.regions):
        if k == t or not len(r.points):
            continue
        n = int(boxes_meet_columns(np.asarray(r.points, float), sweep, cfg.margin).sum())
        if n:
            c.obstacles[k] = n
    return c


def gripper_footprint(
    X_WG: np.ndarray, opening: float, g: GripperGeometry, cfg: TaskGraspConfig, grid
) -> np.ndarray:
    """Grid image (bool) of the swept gripper's boxes seen from above: *BBox of a 6-DoF grasp."""
    xs, ys = grid.pixel_centers()
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1)
    out = np.zeros(xs.size, bool)
    for c, R, h in swept_boxes(X_WG, opening, g, cfg.sweep, cfg.sweep_step):
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        xy = (corners @ R.T + c)[:, :2]
        import cv2

        hull = cv2.convexHull(xy.astype(np.float32)).reshape(-1, 2).astype(float)
        # inside the convex polygon: same side of every edge
        e0, e1 = hull, np.roll(hull, -1, axis=0)
        cross = (e1[:, 0] - e0[:, 0])[None] * (pts[:, 1:2] - e0[None, :, 1]) - (
            e1[:, 1] - e0[:, 1]
        )[None] * (pts[:, 0:1] - e0[None, :, 0])
        out |= np.all(cross >= 0, axis=1) | np.all(cross <= 0, axis=1)
    return out.reshape(xs.shape)


# ---------------------------------------------------------------------------------------------
# Suitability.


def suitability_threshold(
    demo, cfg: TaskGraspConfig, symmetry: bool = True, normalization: str = "minmax", k=None
) -> float:
    """m_suit above which a grasp is not task-suitable: the demonstrations' leave-one-out
    m_suit (demonstration i against the others, from the demo set's pair metrics, scored as a
    candidate is: over the k best registered of them, all if k is None) at
    cfg.suitable_quantile, times cfg.suitable_margin."""
    vals = []
    for i in range(len(demo.clouds)):
        others = [p for (a, b), p in demo.pairs.items() if i in (a, b)]
        if others:
            per = {key: [p[key] for p in others] for key in METRIC_KEYS}
            vals.append(demo_m_suit(per, demo, normalization, k, symmetry)[0])
    if not vals:
        return float("inf")
    return float(np.quantile(vals, cfg.suitable_quantile) * cfg.suitable_margin)


# ---------------------------------------------------------------------------------------------
# The system.


class TaskGraspCandidates(LeafSystem):
    """Proposes the target's candidate grasps to the grasp metric.

    Inputs "segmentation", "target_estimate" (abstract), "depth_image" (ImageDepth32F),
    "X_WC" (abstract RigidTransform). Outputs "point_cloud" (abstract (N, 3) in C: the
    target's points, its shape estimate's and the table around it), "object_pose" (abstract
    4x4 X_CO of the target's pose estimate, empty without one) and "candidate_grasps"
    (abstract list of CandidateGrasp in C, the grasp metric's input). Seeded: the same view
    gives the same candidates."""

    def __init__(
        self,
        gripper: GripperGeometry,
        width: int,
        height: int,
        fov_y_deg: float,
        config: TaskGraspConfig = TaskGraspConfig(),
        demonstrated=None,
        part: TaskPart | None = None,
    ):
        """demonstrated: (contacts (n, 3), approaches (n, 3)) of the task's demonstrations in
        the object's frame O (demonstrated_grasps), which seed the sampler at the target's
        estimated pose; None: none. part: the task's part, on which the candidates are placed
        at the target's estimated pose (fit_to_part, with config.fit_part); None: none."""
        super().__init__()
        self.set_name("task_grasp_candidates")
        check_task_grasp_config(config)
        self._g, self._cfg = gripper, config
        self._demonstrated = demonstrated
        self._part = part
        self._camera = intrinsics(width, height, fov_y_deg)
        self._seg = self.DeclareAbstractInputPort(
            name="segmentation", model_value=AbstractValue.Make(Segmentation())
        )
        self._te = self.DeclareAbstractInputPort(
            name="target_estimate", model_value=AbstractValue.Make(TargetEstimate())
        )
        self._depth = self.DeclareAbstractInputPort(
            name="depth_image", model_value=AbstractValue.Make(ImageDepth32F(width, height))
        )
        self._X_WC = self.DeclareAbstractInputPort(
            name="X_WC", model_value=AbstractValue.Make(RigidTransform())
        )
        self._clouds = self.DeclareAbstractOutputPort(
            name="point_cloud",
            alloc=lambda: AbstractValue.Make(np.zeros((0, 3))),
            calc=weak(self._calc_cloud),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        self.DeclareAbstractOutputPort(
            name="candidate_grasps",
            alloc=lambda: AbstractValue.Make([]),
            calc=weak(self._calc_candidates),
            prerequisites_of_calc={self._seg.ticket(), self._te.ticket(), self._X_WC.ticket()},
        )
        self.DeclareAbstractOutputPort(
            name="object_pose",
            alloc=lambda: AbstractValue.Make(np.zeros((0, 4))),
            calc=weak(self._calc_object_pose),
            prerequisites_of_calc={self._seg.ticket(), self._te.ticket(), self._X_WC.ticket()},
        )

    def _estimate(self, context, seg: Segmentation) -> TargetEstimate | None:
        """The target's shape estimate, None when the segmentation has no target."""
        return (
            cast(TargetEstimate, self._te.Eval(context)) if seg.target_index is not None else None
        )

    def _clouds_W(self, context) -> tuple:
        seg = cast(Segmentation, self._seg.Eval(context))
        te = self._estimate(context, seg)
        depth = np.asarray(cast(ImageDepth32F, self._depth.Eval(context)).data, float)[:, :, 0]
        return task_cloud(seg, te, depth, self._X_WC.Eval(context), self._camera, self._cfg)

    def _calc_cloud(self, context, output):
        obj, table = self._clouds_W(context)
        X_CW = np.linalg.inv(as_matrix(self._X_WC.Eval(context)))
        P = np.vstack([obj, table])
        output.set_value(P @ X_CW[:3, :3].T + X_CW[:3, 3])

    def _calc_object_pose(self, context, output):
        """X_CO of the target's pose estimate (a mesh fitted to its region), else empty."""
        te = self._estimate(context, cast(Segmentation, self._seg.Eval(context)))
        if te is None or te.X_WO is None:
            output.set_value(np.zeros((0, 4)))
            return
        output.set_value(
            np.linalg.inv(as_matrix(self._X_WC.Eval(context))) @ np.asarray(te.X_WO, float)
        )

    def _calc_candidates(self, context, output):
        seg = cast(Segmentation, self._seg.Eval(context))
        obj = object_cloud(seg, self._estimate(context, seg), self._cfg.model_distance)
        if len(obj) < 10:
            output.set_value([])
            return
        X_WC = as_matrix(self._X_WC.Eval(context))
        X_CW = np.linalg.inv(X_WC)
        rng = np.random.default_rng(self._cfg.seed)
        te = cast(TargetEstimate, self._te.Eval(context))
        seeds = None
        if self._demonstrated is not None and te.X_WO is not None:
            X_WO = np.asarray(te.X_WO, float)
            seeds = (
                self._demonstrated[0] @ X_WO[:3, :3].T + X_WO[:3, 3],
                self._demonstrated[1] @ X_WO[:3, :3].T,
            )
        fit = part_fitter(self._part, te, self._g, self._cfg)
        on_part = model_part_candidates(self._part, te, obj, fit, self._g, self._cfg)
        cfg = replace(self._cfg, candidates=max(1, self._cfg.candidates - len(on_part)))
        out = []
        for X_WG, p_W in on_part + sample_candidates(obj, X_WC, self._g, cfg, rng, seeds, fit):
            out.append(CandidateGrasp(X_CW @ X_WG, X_CW[:3, :3] @ p_W + X_CW[:3, 3]))
        output.set_value(out)
