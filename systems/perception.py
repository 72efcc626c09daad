"""The RGB2D segmenter (paper 000, Section V and Algorithm 2): the pipeline of one frame
(segment_rgbd) and the Rgb2dSegmenter system; its config is systems.segmenter_config, the
camera it reads a systems.camera.CameraModel (Drake's CameraInfo and the depth range).

Frames: W world, C camera (Drake's convention: +z along the optical axis, +x right, +y down).

Pipeline of one frame (`segment_rgbd`, one function per step in brackets; the pieces live in
camera, image_filters, color_matching, region_refinement and on_top_graph):
  0. a real sensor's depth conditioned (`camera_pose.condition_depth`, as the camera pose's
     correction conditions it): holes (no valid depth) near valid pixels filled from the
     nearest one, for the image steps only, and a median filter; after
     step 4 the filled pixels are given to regions by their own color, white balanced as in
     step 3 (`assign_holes_by_color`), not by the depth they were filled with;
  1. back-project the depth image into W (thesis 001, Eq. 2.2), invalid depth dropped
     (`back_project`: the filled pixels get no point); steps 2-4 then run on the bounding box of
     the pixels above the table (`region_of_interest`);
  2. Felzenszwalb-Huttenlocher graph segmentation of the color image (OpenCV ximgproc);
  3. each segment is classified foreground (one of the scenario's bag colors) or background by
     its mean RGB (and by its mean height above the table) (2-3: `classify_segments`), after a
     white balance (color cast and brightness) from the table's pixels when the table's color
     is given (`table_rgb`, `table_gains`); darker than a palette color costs less than
     brighter (shading), and a channel the camera saturated counts only as a lower bound
     (color_matching.color_distance);
  4. depth refinement (`refine_by_depth`): the depth image is band-passed to the workspace
     (offset and scaled to [0, 1]), Laplacian-of-Gaussian edges are detected on it, and the
     foreground of each color is split into connected components across those edges; fragments
     smaller than `min_region_pixels` are merged into the nearest large component of the same
     color, or dropped. Steep pixels (side faces of bags, often unlit and of no matching color)
     are kept out of the split and then join the region they hang from (`grow_side_faces`). A
     region longer than one bag can be is split again at lower thresholds (`split_oversized`);
  5. a Region per component (mask, points, boundary points B(r), mean color, color name);
     neighbours of one color split only by a crease are merged again, and so are all regions of
     a color that only one bag has (one bag seen in pieces around an occluder);
  6. the on-top graph by TOPADJACENTREGION (Alg. 2) for every region (5-6:
     `regions_and_graph`), and the target region (`target_region`);
  7. an object target found by its shape as well as its color (systems.shape_target: the
     known mesh fitted to what stands above the table in no bag's region; the target's
     region may grow, or come from the shape alone; Segmentation.target_evidence says how);
  8. what stands above the table that no region explains (`unexplained_points`): a wall, a box,
     anything of no palette color. The planners take it as a firm obstacle.
Everything is vectorised over pixels / points (numpy, OpenCV, scipy cKDTree). Hand-written here
(no library does it): the side-face growth, the fragment merging and Alg. 2 itself.
"""

import time

import cv2
import numpy as np

from pile_retrieval.systems.camera import (
    CameraModel,
    as_matrix,
    depth_to_points,
    info_intrinsics,
    valid_depth_mask,
    view_polygon_xy,
)
from pile_retrieval.systems.camera_pose import condition_depth
from pile_retrieval.systems.color_matching import (
    match_colors,
    saturated_pixels,
    white_balance_gains,
)
from pile_retrieval.systems.image_filters import (
    band_pass_depth,
    depth_edges,
    felzenszwalb,
    label_boundary,
    nearest_seed,
    side_pixels,
    workspace_depth_band,
)
from pile_retrieval.systems.on_top_graph import top_adjacency_graph
from pile_retrieval.systems.region_refinement import (
    grow_side_faces,
    longest_bag_region,
    merge_level_neighbours,
    pieces_of_one_bag,
    pieces_of_one_object,
    split_and_merge,
    split_oversized,
    widest_bag_region,
)
from pile_retrieval.systems.segmentation_types import FrameCloud, Region, Segmentation
from pile_retrieval.systems.segmenter_config import (
    SegmenterConfig,
)
from pile_retrieval.systems.shape_target import find_target
from pile_retrieval.systems.user_segmenter import CameraImages, UserSegmenter

# ---------------------------------------------------------------------------------------------
# The whole frame.


def _check_images(rgb: np.ndarray, depth: np.ndarray, camera: CameraModel) -> None:
    if rgb.ndim != 3 or rgb.shape[2] not in (3, 4):
        raise ValueError(f"color image must be (H, W, 3) or (H, W, 4), got shape {rgb.shape}")
    if rgb.shape[:2] != depth.shape[:2]:
        raise ValueError(
            f"color image {rgb.shape[1]}x{rgb.shape[0]} and depth image "
            f"{depth.shape[1]}x{depth.shape[0]} differ in size"
        )
    if (rgb.shape[1], rgb.shape[0]) != (camera.width, camera.height):
        raise ValueError(
            f"images are {rgb.shape[1]}x{rgb.shape[0]} but the segmenter is "
            f"configured for {camera.width}x{camera.height} (the camera's CameraInfo)"
        )


def _as_images(rgb: np.ndarray, depth: np.ndarray) -> tuple:
    """(rgb, depth) as arrays, depth (H, W) float32 metres (a trailing channel dropped)."""
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim == 3:
        depth = depth[:, :, 0]
    return rgb, depth


def back_project(
    rgb: np.ndarray,
    depth: np.ndarray,
    X_WC,
    camera: CameraModel,
    measured: np.ndarray | None = None,
) -> FrameCloud:
    """Step 1: the valid depth pixels as points in W, and the per-pixel lookups (images of the
    camera's size). measured: (H, W) bool, only these pixels get points (the sensor's valid
    pixels when `depth` has holes filled); None: every valid pixel of `depth`."""
    h, w = depth.shape
    fx, fy, cx, cy = info_intrinsics(camera.info)
    if measured is not None:
        depth = np.where(measured, depth, np.float32(np.nan))
    points, pixels = depth_to_points(depth, fx, fy, cx, cy, X_WC, camera.depth_range)
    flat = pixels[:, 0] * w + pixels[:, 1]
    point_index = np.full(h * w, -1, np.int64)
    point_index[flat] = np.arange(len(points))
    z = np.full(h * w, np.nan)
    z[flat] = points[:, 2]
    return FrameCloud(
        points=points,
        pixels=pixels,
        point_index=point_index,
        z=z.reshape(h, w),
        flat_rgb=rgb.reshape(-1, 3).astype(float) / 255.0,
        fx=fx,
    )


def region_of_interest(z: np.ndarray, cfg: SegmenterConfig):
    """(slice of rows, slice of columns) of the pixels above the table (z > min_height) plus
    roi_margin_px: only they can be foreground, so steps 2-4 run there (the table around the
    pile costs nothing); the whole image when either setting is negative; None when no pixel
    is above the table."""
    h, w = z.shape
    if cfg.min_height < 0 or cfg.roi_margin_px < 0:
        return slice(0, h), slice(0, w)
    with np.errstate(invalid="ignore"):
        elevated = z > cfg.min_height
    if not elevated.any():
        return None
    rows = np.flatnonzero(elevated.any(axis=1))
    cols = np.flatnonzero(elevated.any(axis=0))
    m = cfg.roi_margin_px
    return (
        slice(max(rows[0] - m, 0), min(rows[-1] + m + 1, h)),
        slice(max(cols[0] - m, 0), min(cols[-1] + m + 1, w)),
    )


def table_gains(
    rgb: np.ndarray, z: np.ndarray, valid: np.ndarray, cfg: SegmenterConfig
) -> np.ndarray:
    """(3,) white balance gains of the image (white_balance_gains) from its table pixels (valid
    depth, at most min_height above the table) when the table's color is given (cfg.table_rgb);
    ones without it. Every color the segmenter matches to the palette is scaled by them."""
    if not cfg.table_rgb:
        return np.ones(3)
    with np.errstate(invalid="ignore"):
        on_table = (valid & (z <= cfg.min_height)).ravel()
    flat_rgb = rgb.reshape(-1, 3)[on_table].astype(float) / 255.0
    return white_balance_gains(flat_rgb, cfg.table_rgb)


def classify_segments(
    rgb: np.ndarray,
    z: np.ndarray,
    valid: np.ndarray,
    cfg: SegmenterConfig,
    gains: np.ndarray | None = None,
    saturated: np.ndarray | None = None,
) -> np.ndarray:
    """Steps 2-3: Felzenszwalb segments of the color image, each classified by its mean RGB
    (and, with min_height >= 0, its mean height z in W; a household object's pixels at the
    table's height are background whatever their segment: a grey mug's segment may run onto
    a grey table).
    gains: the white balance (table_gains when None); saturated: (H * W, 3) bool, the pixels'
    channels at full scale (color_matching.saturated_pixels when None and
    cfg.color_censor_saturated): a channel saturated in most of a segment's pixels is only a
    lower bound of its mean (color_distance's censored).
    Returns the (H, W) palette index of every pixel, -1 for background and for pixels without
    valid depth."""
    h, w = valid.shape
    seg = felzenszwalb(rgb, cfg.fh_sigma, cfg.fh_k, cfg.fh_min_size, cfg.fh_downscale).ravel()
    n_seg = int(seg.max()) + 1
    counts = np.bincount(seg, minlength=n_seg).astype(float)
    flat_rgb = rgb.reshape(-1, 3).astype(float) / 255.0
    mean_rgb = np.stack([np.bincount(seg, flat_rgb[:, c], n_seg) for c in range(3)], 1)
    mean_rgb /= np.maximum(counts, 1)[:, None]
    palette = np.array([c.rgb for c in cfg.colors], float)
    if gains is None:
        gains = table_gains(rgb, z, valid, cfg)
    censored = None
    if cfg.color_censor_saturated:
        sat = saturated_pixels(flat_rgb) if saturated is None else saturated
        censored = np.stack([np.bincount(seg, sat[:, c], n_seg) for c in range(3)], 1)
        censored = censored > 0.5 * np.maximum(counts, 1)[:, None]
    mean_rgb = mean_rgb * gains  # the light's cast undone, from the table's pixels
    seg_color = match_colors(
        mean_rgb,
        palette,
        cfg.color_max_dist,
        cfg.color_brightness_weight,
        censored,
        cfg.color_dark_weight,
    )
    if cfg.min_height >= 0:
        z = z.ravel()
        vz = np.isfinite(z)
        zc = np.bincount(seg[vz], minlength=n_seg).astype(float)
        zs = np.bincount(seg[vz], z[vz], n_seg)
        mean_z = np.where(zc > 0, zs / np.maximum(zc, 1), -np.inf)
        seg_color[mean_z <= cfg.min_height] = -1
    color_label = seg_color[seg].reshape(h, w)
    color_label[~valid] = -1
    rigid = [i for i, c in enumerate(cfg.colors) if c.object_extent > 0]
    if cfg.min_height >= 0 and rigid:  # a segment running from an object onto the table
        low = (z <= cfg.min_height).reshape(h, w)
        color_label[low & np.isin(color_label, rigid)] = -1
    return color_label


def refine_by_depth(
    color_label: np.ndarray,
    depth: np.ndarray,
    xyz: np.ndarray,
    valid: np.ndarray,
    depth_band: tuple,
    fx: float,
    cfg: SegmenterConfig,
) -> tuple:
    """Step 4: the foreground of each color split across the LoG edges of the depth band-passed
    to depth_band, the workspace's (near, far) depth (workspace_depth_band), fragments merged or
    dropped (split_and_merge); steep pixels above the table (side faces) stay out of the split
    and then join the region they hang from, whatever color the shading gave them (a side face
    turned away from the light renders dark or black and matches no color), below their edge
    (xyz: (H, W, 3) points in W, NaN without depth). Returns (region image (H, W) int32, -1
    background; palette index per region)."""
    z = xyz[:, :, 2]
    near, far = depth_band
    band = band_pass_depth(depth, near, far, valid)
    edges = depth_edges(band, cfg.log_sigma_px, cfg.depth_step_min / (far - near))
    side = (
        side_pixels(z, depth, fx, cfg.side_min_slope, cfg.min_height)
        if cfg.side_min_slope > 0
        else np.zeros(valid.shape, bool)
    )
    side &= valid
    rigid = {i for i, c in enumerate(cfg.colors) if c.object_extent > 0}
    region_image, region_color = split_and_merge(
        color_label,
        edges,
        len(cfg.colors),
        cfg.min_region_pixels,
        cfg.merge_max_px,
        exclude=side,
        rigid=rigid,
    )
    # First down from the owners' top edges only, then, for what is left, also up from a
    # region of the pixel's own color (a bag's cell tilted steeply up).
    slope, tol = cfg.side_min_slope, cfg.side_offset_tol
    region_image = grow_side_faces(
        region_image,
        side,
        depth,
        cfg.side_max_step,
        cfg.side_max_px,
        xyz=xyz,
        min_slope=slope,
        offset_tol=tol,
    )
    region_image = grow_side_faces(
        region_image,
        side,
        depth,
        cfg.side_max_step,
        cfg.tilted_max_px,
        color_label,
        region_color,
        xyz=xyz,
        min_slope=slope,
        offset_tol=tol,
    )
    return region_image, region_color


def luminance(rgb: np.ndarray) -> np.ndarray:
    """(H, W) Rec. 709 luminance in [0, 1] of an (H, W, 3) uint8 image."""
    return (np.asarray(rgb[..., :3], np.float32) / 255.0) @ np.array(
        [0.2126, 0.7152, 0.0722], np.float32
    )


def assign_holes_by_color(
    region_image: np.ndarray,
    region_color: np.ndarray,
    color_label: np.ndarray,
    dark: np.ndarray,
    measured: np.ndarray,
    filled: np.ndarray,
    max_px: float,
) -> np.ndarray:
    """The region image with its filled pixels (filled and not measured: a sensor's holes,
    whose depth is only their nearest neighbour's) given by color rather than by depth: each
    joins the nearest region of measured pixels within max_px + 1 pixels when its own color
    (color_label: the palette index of the pixel's RGB, -1 for none) is that region's color
    (region_color) or when it is dark without a color (a side face in shade, which returns no
    depth either), and is background otherwise (the table beside a bag, in its shadow). The
    measured pixels keep their regions."""
    holes = filled & ~measured
    if not holes.any() or not (region_image >= 0).any():
        return region_image
    dist, nearest = nearest_seed(np.where(measured, region_image, -1))
    own_color = np.where(nearest >= 0, region_color[np.maximum(nearest, 0)], -2)
    near = holes & (dist <= max_px + 1.0) & (nearest >= 0)
    take = near & (((color_label >= 0) & (own_color == color_label)) | (dark & (color_label < 0)))
    out = region_image.copy()
    out[holes] = -1
    out[take] = nearest[take]
    return out


def build_regions(
    region_image: np.ndarray,
    points: np.ndarray,
    pixels: np.ndarray,
    point_index: np.ndarray,
    flat_rgb: np.ndarray,
    region_color: np.ndarray,
    cfg: SegmenterConfig,
) -> tuple:
    """(regions, region_image, kept) from an image of region indices (-1 background, may have gaps
    in the numbering): regions with fewer than cfg.min_region_points valid points or
    cfg.min_region_pixels pixels are dropped and the rest renumbered 0..n-1 in order (kept[new] =
    old index); region_color[old index] is the palette index of each.
    Points and boundary points are grouped by region with one sort each."""
    h, w = region_image.shape
    n_old = int(region_image.max()) + 1
    if n_old <= 0:
        return [], np.full((h, w), -1, np.int32), np.zeros(0, np.int64)
    pix_flat = pixels[:, 0] * w + pixels[:, 1]
    region_image, keep = _renumber_regions(region_image, pix_flat, n_old, cfg)
    flat = region_image.ravel()
    n_reg = int(keep.sum())
    pt_label = flat[pix_flat]
    sel = pt_label >= 0
    pts_groups = _group_by_label(pt_label[sel], np.flatnonzero(sel), n_reg)
    bnd_pix, bnd_pt = _boundary_points(region_image, pixels, point_index, pts_groups, cfg)
    bnd_groups = _group_by_label(flat[bnd_pix], np.arange(len(bnd_pix)), n_reg)
    bnd_rc = np.column_stack(np.divmod(bnd_pix, w))
    reg_rgb = _mean_region_rgb(flat, flat_rgb, n_reg)
    kept = np.flatnonzero(keep)  # old index of each new region
    reg_color = region_color[kept]
    regions = [
        Region(
            id=k,
            mask=region_image == k,
            points=points[pts_groups[k]],
            boundary=points[bnd_pt[bnd_groups[k]]],
            mean_rgb=reg_rgb[k],
            color_name=cfg.colors[reg_color[k]].name,
            pixels=pixels[pts_groups[k]],
            boundary_pixels=bnd_rc[bnd_groups[k]],
        )
        for k in range(n_reg)
    ]
    return regions, region_image, kept


def _boundary_points(
    region_image: np.ndarray,
    pixels: np.ndarray,
    point_index: np.ndarray,
    pts_groups: list,
    cfg: SegmenterConfig,
) -> tuple:
    """(flat pixel index, point index) of every boundary pixel of the regions that stands for a
    point of B(r): a boundary pixel with a point gives its own; one without (a hole of the
    sensor, filled for the image steps) gives the point of the nearest pixel of its region
    that has one, within cfg.depth_fill_px + 1 pixels, or none. So a region's outline stays
    where its mask ends, and each of its boundary points is a measured one."""
    bnd = label_boundary(region_image).ravel()
    measured = bnd & (point_index >= 0)
    holes = np.flatnonzero(bnd & (point_index < 0))
    pix = [np.flatnonzero(measured)]
    pts = [point_index[pix[0]]]
    if len(holes):
        from scipy.spatial import cKDTree

        w = region_image.shape[1]
        flat = region_image.ravel()
        hole_rc = np.column_stack(np.divmod(holes, w))
        hole_label = flat[holes]
        for k in np.unique(hole_label):
            own = pts_groups[k] if k < len(pts_groups) else ()
            if not len(own):
                continue
            mine = hole_label == k
            dist, near = cKDTree(pixels[own]).query(
                hole_rc[mine], distance_upper_bound=cfg.depth_fill_px + 1.0
            )
            ok = np.isfinite(dist)
            pix.append(holes[mine][ok])
            pts.append(np.asarray(own)[near[ok]])
    pix_all, pts_all = np.concatenate(pix), np.concatenate(pts)
    order = np.argsort(pix_all, kind="stable")  # row-major, as without holes
    return pix_all[order], pts_all[order]


def _renumber_regions(
    region_image: np.ndarray, pix_flat: np.ndarray, n_old: int, cfg: SegmenterConfig
) -> tuple:
    """(region image renumbered 0..n-1 over the kept regions, keep mask over the old indices):
    a region is kept with at least cfg.min_region_points valid points and
    cfg.min_region_pixels pixels."""
    flat = region_image.ravel()
    pt_label = flat[pix_flat]
    keep = np.bincount(pt_label[pt_label >= 0], minlength=n_old) >= cfg.min_region_points
    keep &= np.bincount(flat[flat >= 0], minlength=n_old) >= cfg.min_region_pixels
    lut = np.full(n_old + 1, -1, np.int32)  # lut[-1] (the last entry) maps background to -1
    lut[np.flatnonzero(keep)] = np.arange(keep.sum(), dtype=np.int32)
    return lut[region_image], keep


def _group_by_label(labels: np.ndarray, idx: np.ndarray, n_reg: int) -> list:
    """idx split by labels 0..n_reg-1 (one stable sort), in order within each group."""
    order = np.argsort(labels, kind="stable")
    cuts = np.searchsorted(labels[order], np.arange(n_reg + 1))
    return [idx[order[cuts[k] : cuts[k + 1]]] for k in range(n_reg)]


def _mean_region_rgb(flat: np.ndarray, flat_rgb: np.ndarray, n_reg: int) -> np.ndarray:
    """(n_reg, 3) mean RGB of the pixels of each region of the flat region image."""
    fg = np.flatnonzero(flat >= 0)
    pix_count = np.bincount(flat[fg], minlength=n_reg).astype(float)
    return (
        np.stack([np.bincount(flat[fg], flat_rgb[fg, c], n_reg) for c in range(3)], 1)
        / np.maximum(pix_count, 1)[:, None]
    )


def regions_and_graph(
    region_image: np.ndarray, region_color: np.ndarray, cloud: FrameCloud, cfg: SegmenterConfig
) -> tuple:
    """Steps 5-6 but the target: (regions, region_image, on_top, adjacent, compared). Regions
    are built from the full-image region image; neighbours of one color without a real depth
    step between them (an edge band from a crease or a groove, not a bag lying on another) are
    merged, and so are the pieces of one bag seen around an occluder (pieces_of_one_bag; its
    mask then has several components); the graph is then computed again."""

    def build(image, colors):
        return build_regions(
            image, cloud.points, cloud.pixels, cloud.point_index, cloud.flat_rgb, colors, cfg
        )

    regions, region_image, kept = build(region_image, region_color)
    on_top, adjacent, compared = top_adjacency_graph(regions, cfg)
    pieces = pieces_of_one_bag(regions, on_top, cfg) if cfg.merge_pieces else []
    pieces = pieces + pieces_of_one_object(regions, cfg)
    if len(regions) > 1:
        merged = merge_level_neighbours(
            regions,
            compared,
            cfg.crease_merge_max_dz,
            pieces,
            (longest_bag_region(cfg), widest_bag_region(cfg)),
        )
        if merged is not None:
            regions, region_image, _ = build(merged[region_image], region_color[kept])
            on_top, adjacent, compared = top_adjacency_graph(regions, cfg)
    return regions, region_image, on_top, adjacent, compared


def unexplained_points(
    region_image: np.ndarray, cloud: FrameCloud, cfg: SegmenterConfig
) -> np.ndarray:
    """(N, 3) the points (W) above the table that no region explains: pixels higher than
    min_height, of no region and not within unexplained_margin_px of one (a region's rim of
    mixed pixels), in connected pieces (8-connected) of at least min_region_pixels pixels.
    Empty when unexplained_margin_px is negative."""
    if cfg.unexplained_margin_px < 0:
        return np.zeros((0, 3))
    with np.errstate(invalid="ignore"):
        above = np.nan_to_num(cloud.z, nan=-np.inf) > cfg.min_height
    m = int(cfg.unexplained_margin_px)
    ours = cv2.dilate((region_image >= 0).astype(np.uint8), np.ones((2 * m + 1,) * 2, np.uint8))
    free = (above & (ours == 0)).astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(free, connectivity=8)
    big = stats[:, cv2.CC_STAT_AREA] >= cfg.min_region_pixels
    big[0] = False
    idx = cloud.point_index[big[labels].ravel()]
    return cloud.points[idx[idx >= 0]]


def with_target_mask(
    regions: list,
    region_image: np.ndarray,
    target: int | None,
    mask: np.ndarray,
    target_color: str,
    cloud: FrameCloud,
    cfg: SegmenterConfig,
) -> tuple:
    """(regions, region_image, target index) with the target's region made of mask (H, W):
    the old target region's pixels are dropped, the mask's pixels of no other region become
    the target's (systems.shape_target.find_target); regions renumbered (build_regions). The
    target index is None when too little of the mask is left for a region."""
    names = [c.name for c in cfg.colors]
    region_color = np.array(
        [names.index(r.color_name) for r in regions] + [names.index(target_color)]
    )
    image = region_image.copy()
    if target is not None:
        image[image == target] = -1
    new_id = len(regions)
    image[mask & (image < 0)] = new_id
    regions, image, kept = build_regions(
        image, cloud.points, cloud.pixels, cloud.point_index, cloud.flat_rgb, region_color, cfg
    )
    at = np.flatnonzero(kept == new_id)
    return regions, image, (int(at[0]) if len(at) else None)


def target_region(regions: list, target_color: str) -> int | None:
    """Index of the target: the largest-area region of the target's color (ties to the lower
    index); None without a target color ("") or without such a region."""
    cands = [r for r in regions if target_color and r.color_name == target_color]
    if not cands:
        return None
    return max(cands, key=lambda r: (r.area, -r.id)).id


def segment_rgbd(
    rgb: np.ndarray,
    depth: np.ndarray,
    X_WC,
    cfg: SegmenterConfig,
    camera: CameraModel,
    target_color: str = "",
) -> Segmentation:
    """RGB2D segmentation and on-top graph of one frame (the steps of the module docstring).

    rgb: (H, W, 3|4) uint8; depth: (H, W[, 1]) float metres; X_WC: pose of the camera in W,
    taken as it is (the robot's pose corrected from the table upstream: by
    systems.camera_pose.CameraPoseCorrector in a diagram, corrected_camera_pose for one
    frame); camera: the intrinsics and depth range of the images; target_color: the palette
    name of the target's color ("": no target).
    Empty images give an empty Segmentation; images of another size than the camera's raise
    ValueError."""
    t0 = time.perf_counter()
    rgb, depth = _as_images(rgb, depth)
    if rgb.size == 0 or depth.size == 0:
        return Segmentation(region_image=np.full(depth.shape[:2], -1, np.int32))
    _check_images(rgb, depth, camera)
    rgb = np.ascontiguousarray(rgb[:, :, :3]).astype(np.uint8)
    measured = valid_depth_mask(depth, camera.depth_range)
    empty = Segmentation(region_image=np.full(depth.shape, -1, np.int32))
    roi = None
    if measured.any() and cfg.colors:
        depth, valid = condition_depth(depth, measured, cfg)
        # image_cloud: every pixel with depth, filled ones too (the image steps 1-4); cloud:
        # the measured pixels only (regions' points, the graph, what is unexplained).
        image_cloud = back_project(rgb, depth, X_WC, camera)
        cloud = (
            image_cloud
            if np.array_equal(valid, measured)
            else back_project(rgb, depth, X_WC, camera, measured)
        )
        roi = region_of_interest(cloud.z, cfg)
    if roi is None:
        empty.elapsed_ms = 1e3 * (time.perf_counter() - t0)
        return empty
    rgb_roi = np.ascontiguousarray(rgb[roi])
    depth_roi = np.ascontiguousarray(depth[roi])
    depth_band = workspace_depth_band(X_WC, cfg.workspace_z, camera.depth_range)
    gains = table_gains(rgb_roi, image_cloud.z[roi], valid[roi], cfg)
    flat_roi = rgb_roi.reshape(-1, 3).astype(float) / 255.0
    saturated = saturated_pixels(flat_roi) if cfg.color_censor_saturated else None
    color_label = classify_segments(rgb_roi, image_cloud.z[roi], valid[roi], cfg, gains, saturated)
    roi_regions, region_color = refine_by_depth(
        color_label, depth_roi, image_cloud.xyz()[roi], valid[roi], depth_band, cloud.fx, cfg
    )
    if cfg.hole_by_color and not np.array_equal(valid, measured):
        dark = luminance(rgb_roi) < cfg.hole_dark_luminance
        palette = np.array([c.rgb for c in cfg.colors], float)
        holes = np.flatnonzero((valid[roi] & ~measured[roi]).ravel())  # only their colors count
        hole_color = np.full(dark.size, -1)
        hole_color[holes] = match_colors(
            flat_roi[holes] * gains,
            palette,
            cfg.color_max_dist,
            cfg.color_brightness_weight,
            None if saturated is None else saturated[holes],
            cfg.color_dark_weight,
        )
        pixel_color = hole_color.reshape(dark.shape)
        roi_regions = assign_holes_by_color(
            roi_regions,
            region_color,
            pixel_color,
            dark,
            measured[roi],
            valid[roi],
            cfg.depth_fill_px,
        )
    region_image = np.full(depth.shape, -1, np.int32)
    region_image[roi] = roi_regions
    region_image, region_color = split_oversized(
        region_image, region_color, cloud, depth, valid, depth_band, cfg
    )
    regions, region_image, on_top, adjacent, compared = regions_and_graph(
        region_image, region_color, cloud, cfg
    )
    target, evidence = target_region(regions, target_color), None
    if cfg.target_shape.enabled and cfg.target_shape.mesh and target_color:
        mask, evidence = find_target(
            region_image,
            target,
            cloud,
            depth,
            X_WC,
            info_intrinsics(camera.info),
            cfg.min_height,
            cfg.target_shape,
        )
        if mask is not None and (target is None or not (mask == regions[target].mask).all()):
            regions, region_image, target = with_target_mask(
                regions, region_image, target, mask, target_color, cloud, cfg
            )
            on_top, adjacent, compared = top_adjacency_graph(regions, cfg)
    return Segmentation(
        regions=regions,
        target_index=target,
        target_evidence=evidence,
        on_top=on_top,
        region_image=region_image,
        compared_points=compared,
        adjacent=adjacent,
        view_xy=view_polygon_xy(X_WC, camera.info),
        camera_position=as_matrix(X_WC)[:3, 3].copy(),
        adj_region_dist_th=cfg.adj_region_dist_th,
        unexplained=unexplained_points(region_image, cloud, cfg),
        elapsed_ms=1e3 * (time.perf_counter() - t0),
    )


# ---------------------------------------------------------------------------------------------
# The system.


class Rgb2dSegmenter(UserSegmenter):
    """RGB2D segmentation and the on-top graph of the current camera frame (segment_rgbd).

    Input ports: "color_image" (ImageRgba8U), "depth_image" (ImageDepth32F, metres),
    "X_WC" (abstract RigidTransform, pose of the camera C in the world W).
    Output port: "segmentation" (abstract Segmentation). The output is computed only when a
    consumer evaluates it (no periodic update) and is cached until an input changes (the port
    plumbing of systems.user_segmenter.UserSegmenter).

    Constructor: the config, the camera whose images arrive (CameraModel: CameraInfo and depth
    range) and the palette name of the target's color ("": no target)."""

    def segment(self, images: CameraImages) -> Segmentation:
        return segment_rgbd(
            images.color,
            images.depth,
            images.X_WC,
            self.config,
            self.camera,
            self.target_color,
        )
