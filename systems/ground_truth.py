"""Ground truth for scoring perception against the simulator (evaluations only: the planners
never read any of this).

- each bag's visible mask from the camera's label image;
- regions matched to bags by the Hungarian method on IoU (scipy linear_sum_assignment);
- over-segmented bags (split over several regions) and under-segmented bags (sharing a region);
- the true on-top relation, from geometry (the cell poses and the collision geometry), never
  from the rendered depth, so it scores TOPADJACENTREGION's height comparison independently
  (comparing heights along the true masks' shared border would only repeat Alg. 2 on perfect
  masks). A is on top of B when
    (a) A lies over B: their footprints on the table overlap (>= 5 cm^2) and A's mid-plane is
        higher over most of the overlap - B cannot be uncovered without moving A, whether A
        touches B or hovers over it resting on a third bag; or, without such an overlap,
    (b) A and B touch (collision geometries within 4 mm, QueryObject signed distances) and B
        supports A there: the direction from B's closest point to A's is within 60 deg of
        vertical (e.g. a bag leaning on another's edge).
  Bags touching side by side are on top of neither. Only pairs the camera can judge count:
  both bags visible and their visible masks touching.
- the full silhouette of a bag (as if alone in view) from its visual boxes or mesh vertices, for
  the visible fraction.

Frames: W world, C camera (Drake: +z optical axis, +x right, +y down).
"""

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment


@dataclass
class FrameScore:
    """Scores of one segmented frame against ground truth."""
    # Mean over the scored bags (visible fraction >= min_visible_fraction) of the IoU of each
    # bag's visible mask with its matched region (0 when unmatched); None without scored bags.
    mean_iou: float = None
    # Number of over- and under-segmented bags.
    over: int = 0
    under: int = 0
    # The target region is present and matched to the target bag.
    target_found: bool = False
    # The segmentation reported a target that is not the target bag.
    target_wrong: bool = False
    target_visible_fraction: float = 0.0
    # On-top relation: true positives, false positives, false negatives (bag pairs).
    tp: int = 0
    fp: int = 0
    fn: int = 0
    # bag name -> IoU with its matched region; bag name -> matched region index or None.
    iou: dict = field(default_factory=dict)
    match: dict = field(default_factory=dict)
    visible_fraction: dict = field(default_factory=dict)
    true_on_top: list = field(default_factory=list)
    predicted_on_top: list = field(default_factory=list)

    @property
    def on_top_precision(self):
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else None

    @property
    def on_top_recall(self):
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else None


def bag_masks(label_image: np.ndarray, bag_labels: dict) -> dict:
    """name -> (H, W) bool visible mask of each bag in a label image."""
    lab = np.asarray(label_image)
    if lab.ndim == 3:
        lab = lab[:, :, 0]
    return {name: lab == int(v) for name, v in bag_labels.items()}


def overlap_counts(region_image: np.ndarray, n_regions: int, masks: list) -> tuple:
    """(inter (R, B), region_px (R,), bag_px (B,)): pixel counts of the intersection of every
    region with every bag mask, in one bincount."""
    ri = np.asarray(region_image).ravel()
    bag_index = np.full(ri.shape, len(masks), np.int64)
    for b, m in enumerate(masks):
        bag_index[np.asarray(m).ravel()] = b
    sel = ri >= 0
    joint = np.bincount(ri[sel].astype(np.int64) * (len(masks) + 1) + bag_index[sel],
                        minlength=n_regions * (len(masks) + 1))
    joint = joint[: n_regions * (len(masks) + 1)].reshape(n_regions, len(masks) + 1)
    inter = joint[:, : len(masks)]
    region_px = joint.sum(axis=1)
    bag_px = np.array([int(np.asarray(m).sum()) for m in masks], np.int64)
    return inter, region_px, bag_px


def iou_matrix(inter, region_px, bag_px) -> np.ndarray:
    union = region_px[:, None] + bag_px[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1), 0.0)


def hungarian(iou: np.ndarray) -> list:
    """[(region, bag)] maximising the total IoU (pairs with IoU 0 left out)."""
    if iou.size == 0:
        return []
    rows, cols = linear_sum_assignment(-iou)
    return [(int(r), int(b)) for r, b in zip(rows, cols) if iou[r, b] > 0]


def over_under(inter: np.ndarray, bag_px: np.ndarray, frac: float = 0.15,
               min_px: int = 1) -> tuple:
    """(over, under) boolean arrays over bags. A region 'covers' a bag when it holds at least
    `frac` of the bag's visible pixels. Over-segmented: covered by >= 2 regions. Under-segmented:
    covered by a region that also covers another bag. Bags with fewer than min_px visible pixels
    (a few pixels peeking out) are neither."""
    if inter.size == 0:
        z = np.zeros(len(bag_px), bool)
        return z, z.copy()
    covers = inter >= frac * np.maximum(bag_px[None, :], 1)
    covers &= bag_px[None, :] >= max(min_px, 1)
    over = covers.sum(axis=0) >= 2
    shared = covers.sum(axis=1) >= 2  # regions covering several bags
    under = covers[shared].any(axis=0) if shared.any() else np.zeros(len(bag_px), bool)
    return over, under


def touching_pairs(masks: dict, dilate_px: int = 3, min_px: int = 1) -> set:
    """{frozenset({a, b})} of bags whose visible masks (each with >= min_px pixels) touch after
    dilating by dilate_px."""
    names = [n for n, m in masks.items() if m.sum() >= min_px]
    k = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
    dil = {n: cv2.dilate(masks[n].astype(np.uint8), k) > 0 for n in names}
    out = set()
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if (dil[a] & masks[b]).any():
                out.add(frozenset((a, b)))
    return out


def geometry_bag_map(plant, inspector, bag_instances: dict) -> dict:
    """GeometryId -> bag name for every proximity geometry of the bags (rigid cells)."""
    from pydrake.geometry import Role
    by_instance = {int(mi): name for name, mi in bag_instances.items()}
    out = {}
    for gid in inspector.GetAllGeometryIds(Role.kProximity):
        body = plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
        if body is None:
            continue
        name = by_instance.get(int(body.model_instance()))
        if name is not None:
            out[gid] = name
    return out


def contact_normals(query_object, geometry_bag: dict, max_gap: float = 0.004) -> dict:
    """{(a, b): largest vertical component of the unit direction from b up to a} over the
    geometry pairs of bags a != b closer than max_gap (QueryObject signed distances): the bags
    that touch, and how much b is below a where they do (1: b right under a, -1: above)."""
    out = {}
    for pair in query_object.ComputeSignedDistancePairwiseClosestPoints(max_gap):
        a = geometry_bag.get(pair.id_A)
        b = geometry_bag.get(pair.id_B)
        if a is None or b is None or a == b:
            continue
        nz = float(np.asarray(pair.nhat_BA_W)[2])  # from B towards A
        out[(a, b)] = max(out.get((a, b), -1.0), nz)
        out[(b, a)] = max(out.get((b, a), -1.0), -nz)
    return out


def _mid_height(X: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Height of a box's mid-plane (through its centre, normal to its z axis: the thickness)
    above points xy; the centre height for a box standing on its side."""
    n, p = X[:3, 2], X[:3, 3]
    if abs(n[2]) < 0.2:
        return np.full(len(xy), p[2])
    return p[2] - (n[0] * (xy[:, 0] - p[0]) + n[1] * (xy[:, 1] - p[1])) / n[2]


def stacked_area(cells_a: list, cells_b: list, cell: float = 0.002) -> tuple:
    """(area where a is above b, area where b is above a), m^2: the overlap of the two bags'
    footprints on the table plane (convex hull of each cell box's corners projected on xy,
    rasterised on a `cell` grid), split by which mid-plane is higher there.
    cells_*: [(X_WB 4x4, size)] of the visual boxes."""
    up = down = 0.0
    for Xa, sa in cells_a:
        ca = box_corners(Xa, sa)[:, :2]
        for Xb, sb in cells_b:
            cb = box_corners(Xb, sb)[:, :2]
            lo = np.maximum(ca.min(0), cb.min(0))
            hi = np.minimum(ca.max(0), cb.max(0))
            if np.any(hi <= lo):
                continue
            n = np.ceil((hi - lo) / cell).astype(int) + 1
            masks = []
            for c in (ca, cb):
                m = np.zeros((n[1], n[0]), np.uint8)
                hull = cv2.convexHull(np.round((c - lo) / cell).astype(np.int32))
                cv2.fillConvexPoly(m, hull, 1)
                masks.append(m > 0)
            rows, cols = np.nonzero(masks[0] & masks[1])
            if len(rows) == 0:
                continue
            xy = lo + np.stack([cols, rows], 1) * cell
            above = _mid_height(Xa, xy) > _mid_height(Xb, xy)
            up += above.sum() * cell ** 2
            down += (~above).sum() * cell ** 2
    return up, down


def on_top_truth(bag_cells: dict, contacts: dict, min_area: float = 5e-4,
                 min_vertical: float = 0.5, pairs=None) -> set:
    """{(upper, lower)}, at most one direction per pair: a is on top of b when their footprints
    overlap by >= min_area with a higher over most of the overlap (a lies over b, touching or
    not); without such an overlap, when they touch (contacts) and b supports a there (the
    direction from b to a within acos(min_vertical) of vertical). Bags touching side by side
    are on top of neither. bag_cells: name -> [(X_WB 4x4, size)]; pairs: the unordered pairs to
    judge (default: all)."""
    out = set()
    names = sorted(bag_cells)
    if pairs is None:
        pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    for a, b in sorted(tuple(sorted(p)) for p in pairs):
        up, down = stacked_area(bag_cells[a], bag_cells[b])
        if max(up, down) >= min_area:
            out.add((a, b) if up >= down else (b, a))
        elif contacts.get((a, b), -1) >= min_vertical:
            out.add((a, b))
        elif contacts.get((b, a), -1) >= min_vertical:
            out.add((b, a))
    return out


def project(points_W: np.ndarray, X_WC: np.ndarray, fx, fy, cx, cy) -> np.ndarray:
    """(N, 2) pixel (u, v) of points in W (points behind the camera are dropped)."""
    X = np.asarray(X_WC)
    R, p = X[:3, :3], X[:3, 3]
    p_C = (np.asarray(points_W) - p) @ R  # R^T (p_W - p_WC), as rows
    p_C = p_C[p_C[:, 2] > 1e-6]
    return np.stack([fx * p_C[:, 0] / p_C[:, 2] + cx, fy * p_C[:, 1] / p_C[:, 2] + cy], 1)


def silhouette(hulls_W: list, X_WC, width: int, height: int, fx, fy, cx, cy) -> np.ndarray:
    """(H, W) bool union of the image-plane convex hulls of point sets in W (each a convex
    body: a box's 8 corners, a mesh's vertices), rasterised with OpenCV."""
    mask = np.zeros((height, width), np.uint8)
    for pts in hulls_W:
        uv = project(pts, X_WC, fx, fy, cx, cy)
        if len(uv) < 3:
            continue
        hull = cv2.convexHull(np.round(uv).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 1)
    return mask > 0


def box_corners(X_WB, size) -> np.ndarray:
    """(8, 3) corners in W of a box of `size` centred at the frame B with pose X_WB (4x4)."""
    X = np.asarray(X_WB)
    s = np.asarray(size, float) / 2
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * s
    return c @ X[:3, :3].T + X[:3, 3]


def score_frame(seg, masks: dict, full_px: dict, target: str, true_on_top: set,
                min_visible_fraction: float = 0.2, match_min_iou: float = 0.3,
                cover_frac: float = 0.15, dilate_px: int = 3,
                min_pair_px: int = 150) -> FrameScore:
    """Scores a Segmentation (systems.perception) against the bags' visible masks.

    masks: name -> visible mask; full_px: name -> pixel count of the bag's full silhouette;
    true_on_top: {(upper, lower)} from geometry (on_top_truth). Relations count only between
    bags with >= min_pair_px visible pixels whose visible masks touch (what a camera can judge);
    bags with fewer visible pixels are not counted as over- or under-segmented either."""
    names = list(masks)
    n_reg = len(seg.regions)
    region_image = seg.region_image if seg.region_image is not None else \
        np.full(next(iter(masks.values())).shape, -1, np.int32)
    inter, region_px, bag_px = overlap_counts(region_image, n_reg, [masks[n] for n in names])
    iou = iou_matrix(inter, region_px, bag_px)
    pairs = hungarian(iou)
    match = {n: None for n in names}
    bag_iou = {n: 0.0 for n in names}
    for r, b in pairs:
        match[names[b]] = r
        bag_iou[names[b]] = float(iou[r, b])
    vis = {n: (float(bag_px[i]) / full_px[n] if full_px.get(n) else 0.0)
           for i, n in enumerate(names)}
    vis = {n: min(v, 1.0) for n, v in vis.items()}
    scored = [n for n in names if vis[n] >= min_visible_fraction]
    over, under = over_under(inter, bag_px, cover_frac, min_pair_px)
    out = FrameScore(mean_iou=float(np.mean([bag_iou[n] for n in scored])) if scored else None,
                     over=int(over.sum()), under=int(under.sum()), iou=bag_iou, match=match,
                     visible_fraction=vis, target_visible_fraction=vis.get(target, 0.0))
    region_bag = {r: names[b] for r, b in pairs if iou[r, b] >= match_min_iou}
    if seg.target_index is not None:
        got = region_bag.get(seg.target_index)
        out.target_found = got == target
        out.target_wrong = got != target
    touching = touching_pairs(masks, dilate_px, min_pair_px)
    truth = {(a, b) for a, b in true_on_top if frozenset((a, b)) in touching}
    pred = set()
    unmatched = 0
    for lower, uppers in seg.on_top.items():
        for upper in uppers:
            a, b = region_bag.get(upper), region_bag.get(lower)
            if a is None or b is None or a == b:
                unmatched += 1
            else:
                pred.add((a, b))
    out.tp = len(pred & truth)
    out.fp = len(pred - truth) + unmatched
    out.fn = len(truth - pred)
    out.true_on_top = sorted(truth)
    out.predicted_on_top = sorted(pred)
    return out
