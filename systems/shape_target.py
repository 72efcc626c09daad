"""An object target found by its shape as well as its color.

The palette (systems.color_matching) cannot pick out a target whose color is the table's, near
white, or black like the bags' shaded sides. A household object's mesh is known, so:
  1. candidates: 8-connected pieces of the pixels above the table that lie in no region but
     the palette's target region (`candidate_pieces`; OpenCV connected components), no wider in
     the table plane than the object can be;
  2. the mesh is fitted to each candidate's points (systems.object_pose.fit_object_pose:
     upright ICP starts, free-space scoring against the depth image); a fit that explains
     enough of the points and that the camera does not look through is the target
     (`good_fit`); the piece that holds the palette's region is fitted first, then the
     others, largest first, until one fits;
  3. the target's region: the candidate's pixels within `region_distance` of the posed model
     (`pixels_near_model`); when the fit explains the palette's region (the two agree) that
     region stands, grown by the fit's pixels if it holds too few of them; when the fit
     explains too little of it, they disagree: a good fit elsewhere is the target, the
     palette's region is dropped. Without a good fit
     the palette's region stands (an object mostly hidden fits badly).
`find_target` returns the target's mask and a TargetEvidence saying which way it was found.

Frames: W world (table top z = 0); pixels (row, col) of the camera's image.
"""

import functools

import cv2
import numpy as np
from scipy.spatial import cKDTree

from pile_retrieval.systems.object_pose import (
    ObjectModel,
    ObjectPoseConfig,
    fit_object_pose,
    object_model,
)
from pile_retrieval.systems.segmentation_types import FrameCloud, TargetEvidence
from pile_retrieval.systems.segmenter_config import ShapeTargetConfig


@functools.lru_cache(maxsize=4)
def cached_model(mesh: str) -> tuple:
    """(ObjectModel, largest extent m) of a mesh file, read once per process."""
    model = object_model(mesh)
    return model, float(np.linalg.norm(np.ptp(model.points, axis=0)))


def candidate_pieces(
    region_image: np.ndarray,
    target_index: int | None,
    z: np.ndarray,
    min_height: float,
    cfg: ShapeTargetConfig,
) -> list:
    """(H, W) bool masks of the pieces above min_height (z: (H, W) heights in W, NaN without
    depth) in no region but target_index's, closed by cfg.close_px (gaps of no depth bridged),
    of at least cfg.min_pixels pixels, largest first."""
    with np.errstate(invalid="ignore"):
        above = np.nan_to_num(z, nan=-np.inf) > min_height
    others = (region_image >= 0) & (region_image != (-2 if target_index is None else target_index))
    free = (above & ~others).astype(np.uint8)
    if cfg.close_px > 0:  # dropouts of depth do not cut a piece
        kernel = np.ones((cfg.close_px, cfg.close_px), np.uint8)
        free = cv2.morphologyEx(free, cv2.MORPH_CLOSE, kernel) & ~others.astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(free, connectivity=8)
    areas = stats[:, cv2.CC_STAT_AREA]
    keep = [k for k in range(1, n) if areas[k] >= cfg.min_pixels]
    own = above | np.isnan(z)  # the closing's table pixels stay out
    return [(labels == k) & own for k in sorted(keep, key=lambda k: -areas[k])]


def piece_points(mask: np.ndarray, cloud: FrameCloud) -> np.ndarray:
    """(N, 3) points in W of a mask's pixels with valid depth."""
    idx = cloud.point_index[mask.ravel()]
    return cloud.points[idx[idx >= 0]]


def excluded(p_xy: np.ndarray, boxes) -> bool:
    """p_xy (2,) lies in one of the boxes [x_min, y_min, x_max, y_max]."""
    return any(b[0] <= p_xy[0] <= b[2] and b[1] <= p_xy[1] <= b[3] for b in boxes)


def good_fit(fitness: float, violation: float, cfg: ShapeTargetConfig) -> bool:
    """The fit is the object: it explains enough of its points and the camera does not look
    through it."""
    return fitness >= cfg.min_fitness and violation <= cfg.max_violation


def pixels_near_model(
    mask: np.ndarray, cloud: FrameCloud, model_W: np.ndarray, distance: float
) -> np.ndarray:
    """(H, W) bool: the pixels of mask whose point lies within distance of the posed model's
    points model_W (N, 3)."""
    out = np.zeros(mask.shape, bool)
    flat = np.flatnonzero(mask.ravel())
    idx = cloud.point_index[flat]
    ok = idx >= 0
    if not ok.any():
        return out
    d, _ = cKDTree(model_W).query(cloud.points[idx[ok]], distance_upper_bound=distance)
    out.ravel()[flat[ok][np.isfinite(d)]] = True
    return out


def explained_fraction(points: np.ndarray, model_W: np.ndarray, distance: float) -> float:
    """Fraction of points within distance of the posed model's points."""
    if not len(points):
        return 0.0
    d, _ = cKDTree(model_W).query(points, distance_upper_bound=distance)
    return float(np.isfinite(d).mean())


def find_target(
    region_image: np.ndarray,
    target_index: int | None,
    cloud: FrameCloud,
    depth: np.ndarray,
    X_WC,
    camera: tuple,
    min_height: float,
    cfg: ShapeTargetConfig,
    model: ObjectModel | None = None,
    extent: float | None = None,
) -> tuple:
    """(target mask (H, W) bool or None, TargetEvidence) of one frame (module docstring).

    region_image: the segmentation's regions (-1 background); target_index: the palette's
    target region in it, or None; cloud: the frame's points; depth: (H, W) metres; camera:
    (fx, fy, cx, cy); model, extent: the object's (default: read from cfg.mesh)."""
    if model is None or extent is None:
        model, extent = cached_model(cfg.mesh)
    pose_cfg = ObjectPoseConfig(  # no leaning starts: each would cost a second per piece
        yaw_starts=cfg.yaw_starts, global_start=cfg.global_start, tilt_starts_deg=[]
    )
    color_mask = None if target_index is None else region_image == target_index
    pieces = candidate_pieces(region_image, target_index, cloud.z, min_height, cfg)
    if color_mask is not None:  # the piece holding the palette's region first
        pieces.sort(key=lambda m: -int((m & color_mask).sum()))
    best = None  # (fitness, violation, model points W, piece)
    tried = 0
    for piece in pieces:
        if tried >= cfg.max_candidates:
            break
        P = piece_points(piece, cloud)
        if len(P) < pose_cfg.min_points:
            continue
        if np.linalg.norm(np.ptp(P[:, :2], axis=0)) > cfg.max_width_factor * extent:
            continue  # wider than the object can be: a wall, the drop bin
        if excluded(np.median(P[:, :2], axis=0), cfg.exclude_xy):
            continue  # where the target is not looked for: the drop bin
        tried += 1
        fit, viol, _, M, _ = fit_object_pose(model, P, depth, X_WC, camera, pose_cfg)
        if best is None or fit - viol > best[0] - best[1]:
            best = (fit, viol, M, piece)
        if good_fit(fit, viol, cfg):
            best = (fit, viol, M, piece)
            break
    ev = TargetEvidence(candidates=tried)
    if best is not None:
        ev.fitness, ev.violation = round(float(best[0]), 3), round(float(best[1]), 3)
    fits = best is not None and good_fit(best[0], best[1], cfg)
    if color_mask is not None and best is not None:
        ev.color_explained = round(
            explained_fraction(piece_points(color_mask, cloud), best[2], 2.0 * cfg.region_distance),
            3,
        )
    if best is None or not fits:
        ev.found_by = "" if color_mask is None else "color"
        ev.note = "no candidate fits the object's mesh" + (
            "; the palette's region stands" if color_mask is not None else ""
        )
        return color_mask, ev
    fit, viol, M, piece = best
    shape_mask = pixels_near_model(piece, cloud, M, cfg.region_distance)
    if color_mask is None:
        ev.found_by, ev.note = "shape", "no region of the target's color; the mesh fits"
        return shape_mask, ev
    if (ev.color_explained or 0.0) >= cfg.agree_min_fraction:
        ev.found_by = "color+shape"
        held = (shape_mask & color_mask).sum() / max(int(shape_mask.sum()), 1)
        if held >= cfg.grow_below:
            ev.note = "the mesh's fit explains the palette's region"
            return color_mask, ev
        ev.note = (
            f"the mesh's fit explains the palette's region, which holds {held:.2f} of the fit's "
            "pixels: grown to them"
        )
        return shape_mask | color_mask, ev
    ev.found_by, ev.disagreement = "shape", True
    ev.note = (
        f"the mesh fits elsewhere: it explains {ev.color_explained:.2f} of the palette's region "
        f"(< {cfg.agree_min_fraction}); the fit is taken"
    )
    return shape_mask, ev
