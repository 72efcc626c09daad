"""TOPADJACENTREGION (paper 000, Algorithm 2): which regions are adjacent and which lies on top
of which, from their boundary points B(r) and the points near them. KD-trees (scipy cKDTree)
of each region's boundary points and pixels are built once per frame."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from pile_retrieval.systems.footprint_prior import reaches_under
from pile_retrieval.systems.segmentation_types import Region
from pile_retrieval.systems.segmenter_config import ADJACENCY_METRICS, SegmenterConfig


class _RegionTrees:
    """KD-trees of each region's boundary points and boundary pixels, built once per frame."""

    def __init__(self, regions: list, metric: str):
        if metric not in ADJACENCY_METRICS:
            raise ValueError(f"adjacency_metric must be 'xy' or 'xyz', got {metric!r}")
        self.dims = 2 if metric == "xy" else 3
        self.regions = regions
        self._boundary: dict[int, cKDTree] = {}
        self._pixels: dict[int, cKDTree] = {}
        self.bbox = np.array(
            [
                np.r_[r.boundary[:, :2].min(0), r.boundary[:, :2].max(0)]
                if len(r.boundary)
                else np.r_[np.inf, np.inf, -np.inf, -np.inf]
                for r in regions
            ]
        ).reshape(-1, 4)

    def boundary(self, i: int) -> cKDTree:
        if i not in self._boundary:
            self._boundary[i] = cKDTree(self.regions[i].boundary[:, : self.dims])
        return self._boundary[i]

    def boundary_pixels(self, i: int) -> cKDTree | None:
        """KD-tree of region i's boundary pixels, None when the region has none recorded."""
        px = self.regions[i].boundary_pixels
        if px is None or not len(px):
            return None
        if i not in self._pixels:
            self._pixels[i] = cKDTree(px)
        return self._pixels[i]


def _touch_in_image(trees: _RegionTrees, a: int, b: int, max_gap_px: float) -> bool:
    """Whether some boundary pixels of a and b lie within max_gap_px of each other (True when
    either region has no boundary pixels recorded)."""
    ta, tb = trees.boundary_pixels(a), trees.boundary_pixels(b)
    if ta is None or tb is None:
        return True
    return bool(
        np.isfinite(
            tb.query(trees.regions[a].boundary_pixels, k=1, distance_upper_bound=max_gap_px + 1e-9)[
                0
            ]
        ).any()
    )


def _close_points(trees: _RegionTrees, a: int, b: int, th: float) -> tuple:
    """CLOSEBPOINTS: boundary points of a within th of b's boundary, and of b within th of a's."""
    ra, rb = trees.regions[a], trees.regions[b]
    d = trees.dims
    da, _ = trees.boundary(b).query(ra.boundary[:, :d], k=1, distance_upper_bound=th)
    db, _ = trees.boundary(a).query(rb.boundary[:, :d], k=1, distance_upper_bound=th)
    return ra.boundary[np.isfinite(da)], rb.boundary[np.isfinite(db)]


def _region_points(region: Region, close: np.ndarray, th: float, dims: int) -> np.ndarray:
    """REGIONPOINTS: the points of the region within th of any of the given (boundary) points."""
    if len(close) == 0:
        return np.zeros((0, 3))
    # Only points inside the close points' bounding box grown by th can be within th.
    lo, hi = close[:, :2].min(axis=0) - th, close[:, :2].max(axis=0) + th
    p = region.points
    box = (p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1])
    cand = p[box]
    d, _ = cKDTree(close[:, :dims]).query(cand[:, :dims], k=1, distance_upper_bound=th)
    return cand[np.isfinite(d)]


def compare_pair(trees: _RegionTrees, a: int, b: int, cfg: SegmenterConfig):
    """Lines 2-7 of Alg. 2 for regions a and b: None when not adjacent, else
    (z_cent_a, z_cent_b, points_ins_a, points_ins_b)."""
    th = cfg.adj_region_dist_th
    ba, bb = trees.bbox[a], trees.bbox[b]
    if ba[0] > bb[2] + th or bb[0] > ba[2] + th or ba[1] > bb[3] + th or bb[1] > ba[3] + th:
        return None  # boundaries' bounding boxes farther apart than ADJREGIONDISTTH
    ca, cb = _close_points(trees, a, b, th)
    if len(ca) == 0 or len(cb) == 0:
        return None
    if cfg.adj_max_gap_px > 0 and not _touch_in_image(trees, a, b, cfg.adj_max_gap_px):
        return None
    ins_a = _region_points(trees.regions[a], ca, cfg.region_inside_dist_th, trees.dims)
    ins_b = _region_points(trees.regions[b], cb, cfg.region_inside_dist_th, trees.dims)
    if len(ins_a) == 0 or len(ins_b) == 0:
        return None
    return float(ins_a[:, 2].mean()), float(ins_b[:, 2].mean()), ins_a, ins_b


def footprint_allows(
    regions: list, upper: int, lower: int, ins_upper: np.ndarray, cfg: SegmenterConfig
) -> bool:
    """The shape prior's say on `upper` lying on `lower` (footprint_prior.reaches_under): True
    when it is off or the lower region is of a rigid object's color (not a box of bag size),
    else whether lower's footprint, grown up to footprint_bag_size (bag_max_size when empty)
    towards upper's compared points, reaches under upper's by footprint_min_overlap."""
    if not cfg.footprint_prior:
        return True
    objects = {c.name for c in cfg.colors if c.object_extent > 0}
    if regions[lower].color_name in objects:
        return True
    return reaches_under(
        regions[upper].points[:, :2],
        regions[lower].points[:, :2],
        ins_upper[:, :2].mean(axis=0),
        cfg.footprint_bag_size or cfg.bag_max_size,
        cfg.footprint_min_overlap,
    )


def top_adjacent_region(
    regions: list, i: int, cfg: SegmenterConfig, trees: _RegionTrees | None = None
) -> tuple:
    """TOPADJACENTREGION(R, r_i) (Alg. 2): indices of the regions adjacent to regions[i] and on top
    of it, and, for figures, {k: (points of i compared, points of k compared)} for every adjacent
    region k (on top or not)."""
    trees = trees or _RegionTrees(regions, cfg.adjacency_metric)
    on_top: list[int] = []
    compared: dict[int, tuple] = {}
    if not len(regions[i].boundary):
        return on_top, compared
    for k in range(len(regions)):
        if k == i or not len(regions[k].boundary):
            continue
        res = compare_pair(trees, k, i, cfg)
        if res is None:
            continue
        z_k, z_i, ins_k, ins_i = res
        compared[k] = (ins_i, ins_k)
        if z_k > z_i + cfg.on_top_min_dz and footprint_allows(regions, k, i, ins_k, cfg):
            on_top.append(k)
    return on_top, compared


def top_adjacency_graph(regions: list, cfg: SegmenterConfig) -> tuple:
    """(on_top, adjacent, compared) for all regions: on_top[i] = regions on top of i (Alg. 2 for
    each i), adjacent[i] = all adjacent regions, compared[(i, k)] = (points of i, points of k)
    that decided the pair. Each unordered pair is compared once."""
    n = len(regions)
    on_top: dict[int, list[int]] = {i: [] for i in range(n)}
    adjacent: dict[int, list[int]] = {i: [] for i in range(n)}
    compared = {}
    trees = _RegionTrees(regions, cfg.adjacency_metric)
    for i in range(n):
        if not len(regions[i].boundary):
            continue
        for k in range(i + 1, n):
            if not len(regions[k].boundary):
                continue
            res = compare_pair(trees, i, k, cfg)
            if res is None:
                continue
            z_i, z_k, ins_i, ins_k = res
            adjacent[i].append(k)
            adjacent[k].append(i)
            compared[(i, k)] = (ins_i, ins_k)
            compared[(k, i)] = (ins_k, ins_i)
            if z_k > z_i + cfg.on_top_min_dz:
                if footprint_allows(regions, k, i, ins_k, cfg):
                    on_top[i].append(k)
            elif z_i > z_k + cfg.on_top_min_dz:
                if footprint_allows(regions, i, k, ins_i, cfg):
                    on_top[k].append(i)
    for d in (on_top, adjacent):
        for v in d.values():
            v.sort()
    return on_top, adjacent, compared
