"""Region refinement of the segmenter (paper 000, Section V, step 4 and 5): each color's
foreground split across the depth edges with fragments merged or dropped (split_and_merge),
side faces joined to the region they hang from (grow_side_faces), regions larger than one bag
split again (split_oversized), and the pieces of one bag or object, and level neighbours of
one color, merged again (pieces_of_one_bag, pieces_of_one_object, merge_level_neighbours).
Sizes are in the table plane, along the principal axes of a region's points."""

from __future__ import annotations

import math

import cv2
import numpy as np

from pile_retrieval.systems.image_filters import (
    band_pass_depth,
    depth_edges,
    nearest_seed,
)
from pile_retrieval.systems.segmentation_types import FrameCloud
from pile_retrieval.systems.segmenter_config import SegmenterConfig


def split_and_merge(
    color_label: np.ndarray,
    edges: np.ndarray,
    n_colors: int,
    min_pixels: int,
    merge_max_px: float,
    exclude=None,
    rigid=(),
) -> tuple:
    """Depth refinement and fragment handling. For each color c: connected components
    (4-connected) of (color_label == c) minus the depth edges; components of at least min_pixels
    are regions (and the largest one of a piece of color c of at least min_pixels whose
    components are all smaller); every other pixel of color c (edge band, small fragments) that
    is connected to a region through color c joins the nearest region of that color if within
    merge_max_px, else is dropped; for a color in `rigid` (a rigid object's: its pieces are
    one body wherever they lie) every pixel within merge_max_px joins, connected or not (a
    handle's end beyond a shaded rim). Pixels in `exclude` (H, W bool) connect but are left
    out of every region. Each color is processed in the bounding box of its pixels.

    Returns (an (H, W) int32 image of region indices (-1 background), regions numbered in the
    order of the colors and, within a color, of their first pixel (row-major); (n,) color index
    of each region)."""
    h, w = color_label.shape
    out = np.full((h, w), -1, np.int32)
    next_id = 0
    region_color = []
    present = np.bincount(color_label[color_label >= 0].ravel(), minlength=n_colors) > 0
    for c in range(n_colors):
        if not present[c]:
            continue
        full_mask_c = color_label == c
        rows = np.flatnonzero(full_mask_c.any(axis=1))
        cols = np.flatnonzero(full_mask_c.any(axis=0))
        box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        ex = None if exclude is None else exclude[box]
        found = _regions_of_one_color(
            full_mask_c[box], edges[box], ex, min_pixels, merge_max_px, c in rigid, next_id
        )
        if found is None:
            continue
        take, assigned, count = found
        out[box][take] = assigned[take]
        next_id += count
        region_color += [c] * count
    return out, np.array(region_color, np.int64)


def _regions_of_one_color(
    mask_c: np.ndarray,
    edges: np.ndarray,
    ex,
    min_pixels: int,
    merge_max_px: float,
    rigid: bool,
    next_id: int,
):
    """split_and_merge for one color's pixels mask_c (in its bounding box): (pixels that join a
    region, region index of every pixel (numbered from next_id), number of regions), or None
    when the color has no region."""
    core = (mask_c & ~edges).astype(np.uint8)
    if ex is not None:
        core[ex] = 0
    n, cc, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=4)
    # The same color with the edge band (8-connected): pixels join only a region of their
    # own piece, so an isolated fragment stays out however near.
    n_full, cc_full, full_stats, _ = cv2.connectedComponentsWithStats(
        mask_c.astype(np.uint8), connectivity=8
    )
    big = np.flatnonzero(_seed_components(cc, stats, cc_full, full_stats, min_pixels))
    if len(big) == 0:
        return None
    lut = np.full(n, -1, np.int32)
    lut[big] = np.arange(next_id, next_id + len(big), dtype=np.int32)
    seeds = lut[cc]
    dist, assigned = nearest_seed(seeds)
    has_seed = np.bincount(cc_full[seeds >= 0], minlength=n_full) > 0  # type: ignore[arg-type]
    joined = has_seed[cc_full] | rigid  # type: ignore[index]
    take = mask_c & joined & (dist <= merge_max_px)
    if ex is not None:
        take &= ~ex
    return take, assigned, len(big)


def _seed_components(
    cc: np.ndarray, stats: np.ndarray, cc_full: np.ndarray, full_stats: np.ndarray, min_pixels: int
) -> np.ndarray:
    """(n,) bool: which components cc of the core (label 0 the rest) seed a region: those of
    min_pixels or more, and of each piece (cc_full) of min_pixels or more without one, its
    largest component."""
    n, n_full = len(stats), len(full_stats)
    core_area = stats[:, cv2.CC_STAT_AREA].copy()
    core_area[0] = 0
    is_seed = core_area >= min_pixels
    # A piece large enough whose core the edge band cut into small bits (a thin sliver
    # between two steps) keeps its largest bit as the seed.
    full_of_core = np.zeros(n, np.int64)
    full_of_core[cc.ravel()] = cc_full.ravel()
    full_big = full_stats[:, cv2.CC_STAT_AREA] >= min_pixels
    full_big[0] = False
    has_big_core = np.bincount(full_of_core[is_seed], minlength=n_full) > 0
    order = np.lexsort((-core_area, full_of_core))  # by piece, largest core first
    first = order[np.r_[True, np.diff(full_of_core[order]) != 0]]
    rescue = first[
        full_big[full_of_core[first]] & ~has_big_core[full_of_core[first]] & (core_area[first] > 0)
    ]
    is_seed[rescue] = True
    is_seed[0] = False
    return is_seed


def grow_side_faces(
    region_image: np.ndarray,
    side: np.ndarray,
    depth: np.ndarray,
    max_step: float,
    iterations: int,
    pixel_color=None,
    region_color=None,
    xyz=None,
    min_slope: float = 0.0,
    offset_tol: float = 0.0,
) -> np.ndarray:
    """Side faces join the region they hang from. A side-face pixel without a region takes the
    region of a 4-neighbour that is higher or level (smaller depth, 1 mm tolerance) and no more
    than max_step (metres) nearer: labels flow down a face from its owner's top edge, never up
    from the surface the face stands on, and never across an occlusion jump. Repeated
    `iterations` times (the widest face in pixels); pixels not reached stay background.
    With pixel_color ((H, W) palette index, -1 none) and region_color ((n,) palette index), a
    pixel may also take the region of a neighbour of its own color uphill (a steeply tilted part
    of a bag rising away from the rest of it).
    With xyz ((H, W, 3) points in W, NaN without depth) and min_slope > 0, a face hangs below
    its edge: a pixel joins only where it lies within (drop / min_slope + offset_tol) in the
    table plane of the pixel its label came from (the last one of the region's own color on
    the way: the region's pixels, and with pixel_color the pixels of its color), where drop is
    how far below that pixel it lies. Level labels do not run along another surface's face (a
    wall's, beyond the ends of a bag lying against it). Vectorised over the side pixels (flat
    indices)."""
    h, w = region_image.shape
    out = region_image.ravel().copy()
    d = np.nan_to_num(np.asarray(depth, np.float64).ravel(), nan=np.inf, posinf=np.inf)
    todo = np.flatnonzero(side.ravel() & (out < 0))
    if out.max() < 0:
        return out.reshape(h, w)
    pc = None if pixel_color is None else np.asarray(pixel_color).ravel()
    hang = xyz is not None and min_slope > 0
    if hang:
        p = np.asarray(xyz, np.float64).reshape(-1, 3)
        origin = p.copy()  # the pixel each label came from (its own for the region's pixels)
    for _ in range(int(iterations)):
        if todo.size == 0:
            break
        r, c = todo // w, todo % w
        best_label = np.full(todo.size, -1, np.int32)
        best_d = np.full(todo.size, np.inf)
        best_nb = np.full(todo.size, -1, np.int64)
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            inside = (r + dr >= 0) & (r + dr < h) & (c + dc >= 0) & (c + dc < w)
            nb = np.where(inside, todo + dr * w + dc, todo)
            lab, dn = out[nb], d[nb]
            down = dn <= d[todo] + 1e-3
            own = np.zeros(todo.size, bool)
            if pc is not None:
                own = (lab >= 0) & (region_color[np.maximum(lab, 0)] == pc[todo])
                down |= own
            ok = inside & (lab >= 0) & down & (np.abs(d[todo] - dn) <= max_step)
            if hang:
                o = origin[nb]
                offset = np.hypot(p[todo, 0] - o[:, 0], p[todo, 1] - o[:, 1])
                drop = np.maximum(o[:, 2] - p[todo, 2], 0.0)
                ok &= own | (offset <= drop / min_slope + offset_tol)
            better = ok & (dn < best_d)
            best_label[better] = lab[better]
            best_d[better] = dn[better]
            best_nb[better] = nb[better]
        got = best_label >= 0
        if not got.any():
            break
        px = todo[got]
        out[px] = best_label[got]
        if hang:
            mine = (
                region_color[best_label[got]] == pc[px]
                if pc is not None
                else np.zeros(px.size, bool)
            )
            origin[px] = np.where(mine[:, None], p[px], origin[best_nb[got]])
        todo = todo[~got]
    return out.reshape(h, w)


def principal_axes(xy: np.ndarray) -> np.ndarray:
    """(2, 2) unit principal axes of points in the table plane, as rows, longest first."""
    return np.linalg.svd(xy - xy.mean(axis=0), full_matrices=False)[2]


def principal_extents(xy: np.ndarray) -> np.ndarray:
    """(2,) extents of points in the table plane along their principal axes, longest first."""
    return np.ptp((xy - xy.mean(axis=0)) @ principal_axes(xy).T, axis=0)


def longest_bag_region(cfg: SegmenterConfig) -> float:
    """Longest extent (m) a region of one bag may have: bag_max_size's length plus
    bag_max_thickness (its side faces seen beyond its ends); inf when disabled."""
    return cfg.bag_max_size[0] + cfg.bag_max_thickness if cfg.bag_max_thickness > 0 else np.inf


def widest_bag_region(cfg: SegmenterConfig) -> float:
    """Widest extent (m) across its length a region of one bag may have in the table plane:
    the diagonal of its cross-section, bag_max_size's width by bag_max_thickness (a bag tilted
    about its length; its points are in W, so its side faces add nothing more); inf when
    disabled."""
    if cfg.bag_max_thickness <= 0:
        return np.inf
    return math.hypot(cfg.bag_max_size[1], cfg.bag_max_thickness)


def neck_seeds(mask: np.ndarray, min_pixels: int, max_radius_px: float) -> np.ndarray | None:
    """Two or more bodies of `mask` (H, W bool) joined by narrow necks: the components of the
    pixels farther than t from the mask's border, for the smallest t (1, 2, ... up to
    max_radius_px) that leaves two or more of min_pixels / 4 pixels or more (what is left
    of a bag's region after its border is eroded by t). Returns an (H, W) int32 seed image
    (-1: no seed; seeds numbered 0..k-1, largest first), or None without such a cut."""
    inner = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    top = float(inner.max())
    for t in np.arange(1.0, min(max_radius_px, top), 1.0):
        k, cc, stats, _ = cv2.connectedComponentsWithStats(
            (inner > t).astype(np.uint8), connectivity=4
        )
        area = stats[1:, cv2.CC_STAT_AREA]
        big = np.flatnonzero(area >= min_pixels / 4) + 1
        if len(big) >= 2:
            lut = np.full(k, -1, np.int32)
            lut[big[np.argsort(-area[big - 1])]] = np.arange(len(big), dtype=np.int32)
            return lut[cc]
    return None


def split_oversized(
    region_image: np.ndarray,
    region_color: np.ndarray,
    cloud: FrameCloud,
    depth: np.ndarray,
    valid: np.ndarray,
    depth_band: tuple,
    cfg: SegmenterConfig,
) -> tuple:
    """Regions longer or wider in the table plane than one bag can be (longest_bag_region,
    widest_bag_region) split across the depth edges found at half, then a quarter of
    depth_step_min within them: the first threshold that cuts the region into two or more
    components of min_region_pixels, each wider than a side face (side_max_px), wins, and
    every pixel of the region joins the nearest component; without such edges, at the necks
    of the region's outline (neck_seeds, up to half the widest bag's width deep). Regions of a
    rigid object's color are left whole (its extent is its own). valid: the pixels with valid
    depth; depth_band: the workspace's (near, far) depth (image_filters.workspace_depth_band).
    Returns (region image, palette index per region), the new regions numbered after the old
    ones."""
    limit, wide = longest_bag_region(cfg), widest_bag_region(cfg)
    n = int(region_image.max()) + 1
    if not np.isfinite(limit) or n <= 0:
        return region_image, region_color
    h, w = region_image.shape
    lab = region_image.ravel()[cloud.pixels[:, 0] * w + cloud.pixels[:, 1]]
    order = np.argsort(lab, kind="stable")
    cuts = np.searchsorted(lab[order], np.arange(n + 1))
    near, far = depth_band
    out = region_image.copy()
    colors = list(region_color)
    next_id = n
    pad = int(math.ceil(3 * cfg.log_sigma_px)) + 2
    for r in range(n):
        idx = order[cuts[r] : cuts[r + 1]]
        if cfg.colors[region_color[r]].object_extent > 0 or len(idx) < 2 * cfg.min_region_pixels:
            continue
        ext = principal_extents(cloud.points[idx, :2])
        if ext[0] <= limit and ext[1] <= wide:
            continue
        mask = region_image == r
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        box = (
            slice(max(rows[0] - pad, 0), min(rows[-1] + pad + 1, h)),
            slice(max(cols[0] - pad, 0), min(cols[-1] + pad + 1, w)),
        )
        m = mask[box]
        seeds = _cut_seeds(m, depth[box], valid[box], near, far, cloud.fx, cfg)
        if seeds is None:
            continue
        # Every pixel of region r joins its nearest seed: seed 0 keeps r's number, the others
        # get new ones.
        k = int(seeds.max()) + 1
        lut = np.r_[r, np.arange(next_id, next_id + k - 1)].astype(np.int32)
        sub = out[box]
        sub[m] = lut[nearest_seed(seeds)[1][m]]
        next_id += k - 1
        colors.extend([region_color[r]] * (k - 1))
    return out, np.array(colors, np.int64)


def _cut_seeds(
    m: np.ndarray,
    depth: np.ndarray,
    valid: np.ndarray,
    near: float,
    far: float,
    fx: float,
    cfg: SegmenterConfig,
) -> np.ndarray | None:
    """Seeds (split_oversized) of an oversized region's mask m in its padded box (depth and
    valid cut to it): the components between its depth edges at the first threshold that
    yields two or more, else its neck seeds; None when neither cuts it."""
    band = band_pass_depth(depth, near, far, valid)
    for frac in (0.5, 0.25):
        edges = depth_edges(band, cfg.log_sigma_px, frac * cfg.depth_step_min / (far - near))
        piece = (m & ~edges).astype(np.uint8)
        k, cc, stats, _ = cv2.connectedComponentsWithStats(piece, connectivity=4)
        # A piece is a bag's when it is wider than a side face (the face cut off its top by
        # the lower threshold is not one): its largest inscribed radius exceeds half of
        # side_max_px.
        inner = cv2.distanceTransform(piece, cv2.DIST_L2, 3)
        radius = np.zeros(k)
        np.maximum.at(radius, cc.ravel(), inner.ravel())
        big = (
            np.flatnonzero(
                (stats[1:, cv2.CC_STAT_AREA] >= cfg.min_region_pixels)
                & (radius[1:] > 0.5 * cfg.side_max_px)
            )
            + 1
        )
        if len(big) < 2:
            continue
        lut = np.full(k, -1, np.int32)
        lut[big] = np.arange(len(big))
        return lut[cc]
    # No depth edge between them (two bags of one color side by side, level where they
    # touch): cut at the necks where their outlines meet, if the region has any.
    return neck_seeds(
        m,
        cfg.min_region_pixels,
        0.5 * cfg.bag_max_size[1] * fx / max(float(np.median(depth[m])), 1e-3),
    )


def pieces_of_one_bag(regions: list, on_top: dict, cfg: SegmenterConfig) -> list:
    """Pairs (i, k) of regions that look like one bag seen in two pieces around an occluder:
    one color, a third region lying on both, level within piece_max_dz, their union no larger
    than bag_max_size (its extents along its principal axes in the table plane)."""
    out = []
    L, W = cfg.bag_max_size
    for i in range(len(regions)):
        for k in range(i + 1, len(regions)):
            a, b = regions[i], regions[k]
            if a.color_name != b.color_name or not set(on_top.get(i, ())) & set(on_top.get(k, ())):
                continue
            if not len(a.points) or not len(b.points):
                continue
            if abs(np.median(a.points[:, 2]) - np.median(b.points[:, 2])) > cfg.piece_max_dz:
                continue
            ext = principal_extents(np.vstack([a.points[:, :2], b.points[:, :2]]))
            if ext[0] <= L and ext[1] <= W:
                out.append((i, k))
    return out


def pieces_of_one_object(regions: list, cfg: SegmenterConfig) -> list:
    """Pairs (i, k) of regions of one rigid object's color (ColorSpec.object_extent > 0) whose
    union's points all lie within that extent of each other (its bounding box's diagonal)."""
    extent = {c.name: c.object_extent for c in cfg.colors if c.object_extent > 0}
    out = []
    for i in range(len(regions)):
        for k in range(i + 1, len(regions)):
            a, b = regions[i], regions[k]
            if a.color_name != b.color_name or a.color_name not in extent:
                continue
            if not len(a.points) or not len(b.points):
                continue
            p = np.vstack([a.points, b.points])
            if np.linalg.norm(np.ptp(p, axis=0)) <= extent[a.color_name]:
                out.append((i, k))
    return out


def merge_level_neighbours(
    regions: list, compared: dict, max_dz: float, pieces=(), max_extent=(np.inf, np.inf)
):
    """Union of adjacent regions of the same color whose points along the shared border
    (the sets TOPADJACENTREGION compared) are level within max_dz: the depth edge that split them
    was a crease or a groove, not a step (max_dz <= 0: no such merge), unless their union would
    be longer or wider than max_extent (m, along its principal axes in the table plane: more
    than one bag can be); and union of the pairs in `pieces` (pieces_of_one_bag). Returns a
    lookup array old index -> new index (with a trailing -1 for background), or None when
    nothing merges."""
    n = len(regions)
    parent = np.arange(n)
    members = {a: [a] for a in range(n)}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    merged = False

    def union(i, k):
        nonlocal merged
        ri, rk = find(i), find(k)
        if ri != rk:
            lo, hi = min(ri, rk), max(ri, rk)
            parent[hi] = lo
            members[lo] += members.pop(hi)
            merged = True

    def fits(i, k):
        if not np.isfinite(max_extent).any():
            return True
        group = members[find(i)] + members[find(k)]
        xy = np.vstack([regions[a].points[:, :2] for a in group if len(regions[a].points)])
        ext = principal_extents(xy) if len(xy) > 2 else np.zeros(2)
        return bool(ext[0] <= max_extent[0] and ext[1] <= max_extent[1])

    for (i, k), (ins_i, ins_k) in sorted(compared.items()):
        if i < k and regions[i].color_name == regions[k].color_name and max_dz > 0:
            if abs(ins_i[:, 2].mean() - ins_k[:, 2].mean()) <= max_dz and fits(i, k):
                union(i, k)
    for i, k in pieces:
        union(i, k)
    if not merged:
        return None
    roots = np.array([find(a) for a in range(n)])
    return np.r_[roots, -1].astype(np.int32)
