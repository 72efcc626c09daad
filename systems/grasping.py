"""Grasp validity by edge-detecting gripper filters (paper 000, Section IV-D, Algorithms 4-5,
Eq. 2-3, Fig. 3).

Everything happens on the fixed top-down TableGrid (systems/table_grid.py, 4 mm per pixel):
a point set is reduced to an occupancy image (REDUCETOIMAGE), a bank of gripper filters (one per
orientation theta and per object width s) is correlated with it by FFT, so every (x, y) of every
(theta, s) is scored at once, and the scores are normalised so that Table I's thresholds read as
fractions of an ideal response.

Frames: W world (z up, table top z = 0); G gripper (origin between the finger pads at the pad
centre, +z the approach direction, pointing DOWN into the table for these top-down grasps, +y the
closing direction). A grasp pose on the grid is (x, y, theta): the box centre in W and the angle
of the closing direction from W's +x axis, theta in [0, pi).

The gripper filters are hand-written (no library builds them). The edge filters are correlated
densely with the object image by FFT (scipy.fft, one batched transform for the whole bank over a
window around the object); the obstacle filter is evaluated only at the poses that pass
VALIDGRASP, as one batched dot product (numpy einsum over sliding windows).

The filters, their layout and their normalisation (what the thresholds mean) are in
systems/grasp_filters.py.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from pile_retrieval.systems.grasp_filters import GraspFilterBank
from pile_retrieval.systems.table_grid import TableGrid

# ------------------------------------------------------------------------------------------
# REDUCETOIMAGE


def reduce_to_image(points_W: np.ndarray, grid: TableGrid, dilate_px: int = 1) -> np.ndarray:
    """REDUCETOIMAGE: orthographic top-down occupancy (bool, grid.shape) of points in W on the
    table grid (grid.resolution = 4 mm per pixel by default)."""
    return grid.occupancy(_finite(points_W), dilate_px=dilate_px)


def reduce_to_height(points_W: np.ndarray, grid: TableGrid) -> np.ndarray:
    """Top-down height image (float, grid.shape): the highest z per pixel, 0 where empty."""
    return grid.height(_finite(points_W))


def _finite(points_W) -> np.ndarray:
    p = np.asarray(points_W, dtype=float).reshape(-1, 3)
    return p[np.isfinite(p).all(axis=1)]


# ------------------------------------------------------------------------------------------
# The all-poses search


@dataclass
class GraspCandidates:
    """Grasp poses of one region, one row per pose (arrays of equal length)."""

    # Index into GraspFilterBank.poses (theta, object width).
    pose: np.ndarray
    # Grid pixel of the box centre.
    i: np.ndarray
    j: np.ndarray
    # Normalised edge response (VALIDGRASP) and obstacle response (VALIDGRASPOBST).
    edge: np.ndarray
    obst: np.ndarray

    def __len__(self) -> int:
        return len(self.pose)

    def take(self, sel) -> "GraspCandidates":
        return GraspCandidates(
            self.pose[sel], self.i[sel], self.j[sel], self.edge[sel], self.obst[sel]
        )


@dataclass
class Grasp:
    """A grasp chosen on one region, ready for pick and place."""

    # Pose of the gripper frame G in W (see the module docstring for G).
    X_WG: RigidTransform
    # Jaw opening before closing (distance between the finger pads), m.
    width: float
    # Box centre in W (m) and closing-direction angle from W's +x (rad, [0, pi)).
    x: float
    y: float
    theta: float
    # Width of the object between the fingers the filter matched, m.
    object_width: float
    # Normalised responses (1.0 = ideal).
    response: float
    obstacle_response: float
    # Region top (90th percentile of its heights in the box) and support under the fingers, m.
    z_top: float = 0.0
    z_support: float = 0.0
    # How far the pads reach below the region's top at its lower edge (pad_contact), m.
    pad_contact: float = 0.0
    # How far the fingertips press down into a soft neighbour, below its top under the
    # fingers, m (Scene.yielding); 0 for an ordinary grasp.
    yielding: float = 0.0
    # (4, 2) xy in W of the gripper box footprint corners (for figures).
    corners_W: np.ndarray = field(default_factory=lambda: np.zeros((4, 2)))


def _window_of(bank: GraspFilterBank, img: np.ndarray):
    """(i0, j0, h, w, (bi0, bi1, bj0, bj1)) of the search window around img's occupied bbox,
    or None when img is empty."""
    rows = np.flatnonzero(img.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(img.any(axis=0))
    bi0, bi1, bj0, bj1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    r = bank.radius_px
    h = -(-(bi1 - bi0 + 2 * r) // 32) * 32
    w = -(-(bj1 - bj0 + 2 * r) // 32) * 32
    i0 = (bi0 + bi1) // 2 - h // 2
    j0 = (bj0 + bj1) // 2 - w // 2
    return i0, j0, h, w, (bi0, bi1, bj0, bj1)


def _crop(img: np.ndarray, i0: int, j0: int, h: int, w: int) -> np.ndarray:
    out = np.zeros((h, w), dtype=float)
    H, W = img.shape
    si0, sj0, si1, sj1 = max(i0, 0), max(j0, 0), min(i0 + h, H), min(j0 + w, W)
    if si1 > si0 and sj1 > sj0:
        out[si0 - i0 : si1 - i0, sj0 - j0 : sj1 - j0] = img[si0:si1, sj0:sj1]
    return out


def edge_responses(bank: GraspFilterBank, object_img: np.ndarray, threshold: float | None = None):
    """Normalised edge responses of every (x, y, theta, s) with the box centre inside the
    object's bounding box and within the arm's reach (GraspConfig.reach). Returns
    (GraspCandidates with obst = 1, window) keeping only edge >= threshold (GRASPQUALITYTH by
    default; pass -inf for all)."""
    th = bank.config.grasp_quality_th if threshold is None else threshold
    win = _window_of(bank, object_img)
    empty = GraspCandidates(*(np.zeros(0, dtype=int),) * 3, np.zeros(0), np.zeros(0))
    if win is None:
        return empty, None
    i0, j0, h, w, (bi0, bi1, bj0, bj1) = win
    maps = bank.correlate(_crop(object_img, i0, j0, h, w))
    maps = maps[:, bi0 - i0 : bi1 - i0, bj0 - j0 : bj1 - j0] / bank.edge_norm[:, None, None]
    p, di, dj = np.nonzero(maps >= th)
    ok = bank.reach_mask[di + bi0, dj + bj0]
    p, di, dj = p[ok], di[ok], dj[ok]
    edge = maps[p, di, dj]
    cand = GraspCandidates(p, di + bi0, dj + bj0, edge, np.ones_like(edge))
    return cand, win


def obstacle_weighted_area(
    bank: GraspFilterBank, obstacle_img: np.ndarray, cand: GraspCandidates
) -> np.ndarray:
    """dot(I_o, I_{f,o}) in (weighted) pixels at each candidate pose."""
    if len(cand) == 0 or not obstacle_img.any():
        return np.zeros(len(cand))
    a = bank.correlate_at(obstacle_img, bank.obst_filters, cand.pose, cand.i, cand.j)
    return np.clip(a, 0, None)


def find_grasps(
    bank: GraspFilterBank, object_img: np.ndarray, obstacle_img: np.ndarray | None = None
) -> GraspCandidates:
    """All poses that pass VALIDGRASP on object_img, with their obstacle responses against
    obstacle_img (1.0 when there is none)."""
    cand, _ = edge_responses(bank, object_img)
    if obstacle_img is not None and len(cand):
        a = obstacle_weighted_area(bank, obstacle_img, cand)
        cand.obst = np.clip(1.0 - a / bank.finger_area_px, 0.0, 1.0)
    return cand


def valid_grasp(
    bank: GraspFilterBank,
    object_img: np.ndarray,
    x: float,
    y: float,
    theta: float,
    object_width: float,
) -> tuple[bool, float]:
    """VALIDGRASP (Alg. 4) at one pose: response = dot(I_e, I_{f,e}) normalised; returns
    (response >= GRASPQUALITYTH, response). The pose is snapped to the bank and the grid."""
    p = bank.pose_index(theta, object_width)
    i, j = bank.grid.to_pixel(np.array([[x, y, 0.0]]))
    K = bank.place(bank.edge_filters[p], int(i[0]), int(j[0]))
    resp = float((K * object_img).sum() / bank.edge_norm[p])
    return resp >= bank.config.grasp_quality_th, resp


def fingertip_heights(
    bank: GraspFilterBank,
    cand: GraspCandidates,
    height_img: np.ndarray,
    support_height_img: np.ndarray | None = None,
) -> tuple:
    """(z_support, z_tip, z_edge) per candidate, m: the highest support under the two fingers
    (table z = 0); where the fingertips stop: tip_clearance above it, and at most max_pad_depth
    below z_edge; z_edge, the object's top at its lower edge (min over the two edge bands of
    the object's highest point in the band)."""
    z_support = np.zeros(len(cand))
    if support_height_img is not None and len(cand):
        z_support = np.maximum(
            0.0, bank.max_at(support_height_img, bank.finger_masks, cand.pose, cand.i, cand.j)
        )
    tops = (
        [
            bank.max_at(height_img, bank.band_masks[:, side], cand.pose, cand.i, cand.j)
            for side in (0, 1)
        ]
        if len(cand)
        else [np.zeros(0)] * 2
    )
    z_edge = np.minimum(tops[0], tops[1])
    z_tip = z_support + bank.config.tip_clearance
    if bank.config.max_pad_depth > 0:
        z_tip = np.maximum(z_tip, z_edge - bank.config.max_pad_depth)
    return z_support, z_tip, z_edge


def pad_contact(
    bank: GraspFilterBank,
    cand: GraspCandidates,
    height_img: np.ndarray,
    support_height_img: np.ndarray | None = None,
) -> np.ndarray:
    """How far (m) the pads reach below the object's top at its lower edge, per candidate:
    z_edge - z_tip (fingertip_heights)."""
    if len(cand) == 0:
        return np.zeros(0)
    _, z_tip, z_edge = fingertip_heights(bank, cand, height_img, support_height_img)
    return z_edge - z_tip


def grasp_score(
    bank: GraspFilterBank,
    object_img: np.ndarray,
    cand: GraspCandidates,
    centre: np.ndarray | tuple | None = None,
) -> np.ndarray:
    """Preference among valid grasps: edge + obstacle response - centroid_weight * distance (m)
    of the box centre from the object's centre: `centre` (a grid pixel (i, j), e.g. of the
    object's estimated full shape) or the centroid of object_img. A grasp near the centre
    carries the object without it pivoting between the pads."""
    if len(cand) == 0:
        return cand.edge + cand.obst
    if centre is None:
        ii, jj = np.nonzero(object_img)
        if len(ii) == 0:
            return cand.edge + cand.obst
        centre = (ii.mean(), jj.mean())
    d = np.hypot(cand.i - centre[0], cand.j - centre[1]) * bank.grid.resolution
    return cand.edge + cand.obst - bank.config.centroid_weight * d


def valid_grasp_obst(
    bank: GraspFilterBank,
    object_img: np.ndarray,
    obstacle_img: np.ndarray,
    height_img: np.ndarray | None = None,
    support_height_img: np.ndarray | None = None,
) -> tuple[bool, GraspCandidates]:
    """VALIDGRASPOBST (Alg. 5): is there a pose valid on object_img (edge >= GRASPQUALITYTH)
    whose obstacle response on obstacle_img is >= GRASPOBSTTH (and, given the object's height
    image, whose pads reach min_pad_contact below its top at both edges)? Returns (answer, the
    passing poses sorted best first: the firm ones (reaching_grasps) before the others, each by
    grasp_score)."""
    cand = find_grasps(bank, object_img, obstacle_img)
    ok = cand.take(cand.obst >= bank.config.grasp_obst_th)
    firm = np.zeros(len(ok), bool)
    if height_img is not None and len(ok):
        _, reach, firm = reaching_grasps(bank, ok, height_img, support_height_img)
        ok, firm = ok.take(reach), firm[reach]
    order = np.lexsort((-grasp_score(bank, object_img, ok), ~firm))
    ok = ok.take(order)
    return len(ok) > 0, ok


def reaching_grasps(
    bank: GraspFilterBank,
    cand: GraspCandidates,
    height_img: np.ndarray,
    support_height_img: np.ndarray | None = None,
) -> tuple:
    """The one test of how deep the pads get, for VALIDGRASPOBST and the planners' Scene:
    (pad_contact of each candidate, m; whether its pads reach min_pad_contact below the
    object's top at both edges; whether they also reach firm_pad_contact, a firm hold: every
    reaching grasp when firm_pad_contact is 0)."""
    contact = pad_contact(bank, cand, height_img, support_height_img)
    reach = contact >= bank.config.min_pad_contact
    return contact, reach, reach & (contact >= bank.config.firm_pad_contact)


def best_bbox(bank: GraspFilterBank, te_img: np.ndarray, others_img: np.ndarray):
    """*BBox (Eq. 2-3): among poses valid on T_e (VALIDGRASP on te_img, no obstacles), the one
    with least overlap with the other regions (weighted area of others_img under the obstacle
    filter). Ties go to the higher edge response. Returns (GraspCandidates of length 1 with
    obst = overlap in m^2 replaced by its response, overlap m^2), or (None, None)."""
    cand, _ = edge_responses(bank, te_img)
    if len(cand) == 0:
        return None, None
    a = obstacle_weighted_area(bank, others_img, cand)
    # Round to 1e-6 px so that float noise does not beat the tie-break.
    k = np.lexsort((-cand.edge, np.round(a, 6)))[0]
    best = cand.take(np.array([k]))
    best.obst = np.clip(1.0 - a[[k]] / bank.finger_area_px, 0.0, 1.0)
    return best, float(a[k] * bank.grid.resolution**2)


def overlap_with_pose(bank: GraspFilterBank, img: np.ndarray, pose: int, i: int, j: int) -> float:
    """Overlap (m^2) of an occupancy image with the (weighted) obstacle filter at one pose."""
    K = bank.place(bank.obst_filters[pose], i, j)
    return float((K * img).sum() * bank.grid.resolution**2)


def pose_footprint(bank: GraspFilterBank, pose: int, i: int, j: int) -> np.ndarray:
    """Bool grid image of the obstacle filter's support (gripper box + ring) at one pose."""
    return bank.place(bank.obst_filters[pose], i, j) > 0


# ------------------------------------------------------------------------------------------
# From a grid pose to a 3D grasp


def X_WG_top_down(x: float, y: float, z: float, theta: float) -> RigidTransform:
    """G at p_WG = (x, y, z): +z_G = -z_W (approach down), +y_G = (cos theta, sin theta, 0)
    (closing direction), +x_G = y_G x z_G."""
    c, s = np.cos(theta), np.sin(theta)
    R_WG = np.array([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]])
    return RigidTransform(RotationMatrix(R_WG), [x, y, z])  # type: ignore[call-overload]


def make_grasp(
    bank: GraspFilterBank,
    cand: GraspCandidates,
    k: int,
    height_img: np.ndarray,
    support_height_img: np.ndarray | None = None,
    contact: float | None = None,
) -> Grasp:
    """The 3D grasp of candidate k of a region: the fingertips stop tip_clearance above the
    highest support (table z = 0, or the regions below given by support_height_img) under the
    two finger footprints, no deeper than max_pad_depth below the region's top
    (fingertip_heights), and G (the pad centre) is the gripper's tip_offset above them.
    height_img (the region's own heights) feeds Grasp.z_top and, unless the caller already has
    it (`contact`), Grasp.pad_contact."""
    cfg = bank.config
    p, i, j = int(cand.pose[k]), int(cand.i[k]), int(cand.j[k])
    theta, s = bank.poses[p]
    x, y = bank.grid.to_world_xy(i, j)
    box = pose_footprint(bank, p, i, j) & (height_img > 0)
    heights = height_img[box] if box.any() else height_img[height_img > 0]
    z_top = float(np.percentile(heights, 90)) if len(heights) else 0.0
    z_support, z_tip, z_edge = (
        float(v[0])
        for v in fingertip_heights(bank, cand.take(np.array([k])), height_img, support_height_img)
    )
    z = z_tip + bank.gripper.tip_offset
    return Grasp(
        X_WG=X_WG_top_down(float(x), float(y), z, float(theta)),
        width=float(min(s + 2 * cfg.clearance, bank.gripper.max_opening)),
        x=float(x),
        y=float(y),
        theta=float(theta),
        object_width=float(s),
        response=float(cand.edge[k]),
        obstacle_response=float(cand.obst[k]),
        z_top=z_top,
        z_support=z_support,
        pad_contact=float(contact if contact is not None else z_edge - z_tip),
        corners_W=bank.box_corners(float(x), float(y), float(theta), float(s)),
    )
