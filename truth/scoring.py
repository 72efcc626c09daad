"""Scores of the robot's perception against the simulator's truth (evaluations and logs only:
the robot never reads any of this).

- each bag's visible mask from the camera's label image;
- regions matched to bags by the Hungarian method on IoU (scipy linear_sum_assignment);
- over-segmented bags (split over several regions) and under-segmented bags (sharing a region);
- the on-top relation of the segmentation scored against truth.relations.on_top, for the pairs
  the camera can judge: both bags visible and their visible masks touching;
- why each missed or false on-top pair was wrong (on_top_errors);
- the on-top counts with the pairs of a small true overlap left out as don't-care
  (on_top_counts_band): from one overhead view an overlap under MIN_STACK_AREA cannot be sized;
- the full silhouette of a bag (as if alone in view) from its boxes, for the visible fraction;
- for logs, the bag each region shows most (regions_to_bags).

Frames: W world, C camera (Drake: +z optical axis, +x right, +y down).
"""

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from pile_retrieval.systems.camera import project
from pile_retrieval.truth.relations import MIN_STACK_AREA, stacked_area


@dataclass
class FrameScore:
    """Scores of one segmented frame against ground truth."""

    # Mean over the scored bags (visible fraction >= min_visible_fraction) of the IoU of each
    # bag's visible mask with its matched region (0 when unmatched); None without scored bags.
    mean_iou: float | None = None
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
    # region index -> bag name, the matched pairs with IoU >= match_min_iou (what the on-top
    # pairs are mapped through); predicted on-top edges with a region outside it.
    region_bag: dict = field(default_factory=dict)
    unmatched_edges: int = 0
    # {frozenset({a, b})}: the bag pairs the camera can judge (true_on_top's pairs come from it).
    judged: set = field(default_factory=set)

    @property
    def pair_precision(self):
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else None

    @property
    def pair_recall(self):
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
    joint: np.ndarray = np.bincount(
        ri[sel].astype(np.int64) * (len(masks) + 1) + bag_index[sel],
        minlength=n_regions * (len(masks) + 1),
    )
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


def over_under(inter: np.ndarray, bag_px: np.ndarray, frac: float = 0.15, min_px: int = 1) -> tuple:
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
        for b in names[i + 1 :]:
            if (dil[a] & masks[b]).any():
                out.add(frozenset((a, b)))
    return out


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


def regions_to_bags(
    region_image: np.ndarray, n_regions: int, label_image: np.ndarray, bag_labels: dict
) -> list:
    """For every region, (bag name, fraction of its pixels showing that bag) from the camera's
    label image; (None, 0.0) for a region on no bag."""
    masks = bag_masks(label_image, bag_labels)
    names = list(masks)
    inter, region_px, _ = overlap_counts(region_image, n_regions, [masks[n] for n in names])
    out = []
    for r in range(n_regions):
        if not names or inter[r].max(initial=0) == 0:
            out.append((None, 0.0))
            continue
        k = int(np.argmax(inter[r]))
        out.append((names[k], round(float(inter[r, k] / region_px[r]), 3)))
    return out


def score_frame(
    seg,
    masks: dict,
    full_px: dict,
    target: str,
    true_pairs: set,
    min_visible_fraction: float = 0.2,
    match_min_iou: float = 0.3,
    cover_frac: float = 0.15,
    dilate_px: int = 3,
    min_pair_px: int = 150,
) -> FrameScore:
    """Scores a Segmentation (systems.segmentation_types) against the bags' visible masks.

    masks: name -> visible mask; full_px: name -> pixel count of the bag's full silhouette;
    true_pairs: {(upper, lower)}, truth.relations.on_top. Relations count only between
    bags with >= min_pair_px visible pixels whose visible masks touch (what a camera can judge);
    bags with fewer visible pixels are not counted as over- or under-segmented either."""
    names = list(masks)
    n_reg = len(seg.regions)
    region_image = (
        seg.region_image
        if seg.region_image is not None
        else np.full(next(iter(masks.values())).shape, -1, np.int32)
    )
    inter, region_px, bag_px = overlap_counts(region_image, n_reg, [masks[n] for n in names])
    iou = iou_matrix(inter, region_px, bag_px)
    pairs = hungarian(iou)
    match = {n: None for n in names}
    bag_iou = {n: 0.0 for n in names}
    for r, b in pairs:
        match[names[b]] = r
        bag_iou[names[b]] = float(iou[r, b])
    vis = {
        n: (float(bag_px[i]) / full_px[n] if full_px.get(n) else 0.0) for i, n in enumerate(names)
    }
    vis = {n: min(v, 1.0) for n, v in vis.items()}
    scored = [n for n in names if vis[n] >= min_visible_fraction]
    over, under = over_under(inter, bag_px, cover_frac, min_pair_px)
    out = FrameScore(
        mean_iou=float(np.mean([bag_iou[n] for n in scored])) if scored else None,
        over=int(over.sum()),
        under=int(under.sum()),
        iou=bag_iou,
        match=match,
        visible_fraction=vis,
        target_visible_fraction=vis.get(target, 0.0),
    )
    region_bag = {r: names[b] for r, b in pairs if iou[r, b] >= match_min_iou}
    if seg.target_index is not None:
        got = region_bag.get(seg.target_index)
        out.target_found = got == target
        out.target_wrong = got != target
    touching = touching_pairs(masks, dilate_px, min_pair_px)
    truth = {(a, b) for a, b in true_pairs if frozenset((a, b)) in touching}
    pred = set()
    unmatched = 0
    for lower, uppers in seg.on_top.items():
        for upper in uppers:
            a, b = region_bag.get(upper), region_bag.get(lower)
            if a is None or b is None or a == b:
                unmatched += 1
            else:
                pred.add((a, b))
    out.region_bag, out.unmatched_edges, out.judged = region_bag, unmatched, touching
    out.tp = len(pred & truth)
    out.fp = len(pred - truth) + unmatched
    out.fn = len(truth - pred)
    out.true_on_top = sorted(truth)
    out.predicted_on_top = sorted(pred)
    return out


# Causes of on-top errors, in the order on_top_errors tries them.
MISSED_CAUSES = (
    "a bag without a matched region",
    "regions not adjacent",
    "level within on_top_min_dz",
    "ordered the other way",
)
FALSE_CAUSES = (
    "a region matched to no bag",
    "truth has the other order",
    "a pair the camera cannot judge",
    "footprints overlap under MIN_STACK_AREA",
    "footprints do not overlap",
)


def on_top_errors(score: FrameScore, compared: dict, bags: dict) -> dict:
    """{cause: count} of one frame's missed and false on-top pairs ("missed: " + MISSED_CAUSES,
    "false: " + FALSE_CAUSES). score: score_frame's; compared: the segmentation's
    compared_points (the region pairs TOPADJACENTREGION compared); bags: name -> BagState.

    A missed pair a on b is: without a region when a bag has none matched; else not adjacent
    when its regions were never compared; else the other way round when b was found on a; else
    level. A false pair is: a region matched to no bag; the truth's own pair reversed; a pair
    the camera cannot judge (score.judged); else by the bags' true footprint overlap
    (truth.relations.stacked_area): some but under MIN_STACK_AREA, or none (a bag touching the
    other from above is truth's pair already)."""
    region_of = {n: r for r, n in score.region_bag.items()}
    truth, pred = set(map(tuple, score.true_on_top)), set(map(tuple, score.predicted_on_top))
    out = {f"missed: {c}": 0 for c in MISSED_CAUSES}
    out.update({f"false: {c}": 0 for c in FALSE_CAUSES})
    for a, b in sorted(truth - pred):
        ra, rb = region_of.get(a), region_of.get(b)
        if ra is None or rb is None:
            cause = MISSED_CAUSES[0]
        elif (ra, rb) not in compared:
            cause = MISSED_CAUSES[1]
        elif (b, a) in pred:
            cause = MISSED_CAUSES[3]
        else:
            cause = MISSED_CAUSES[2]
        out[f"missed: {cause}"] += 1
    out[f"false: {FALSE_CAUSES[0]}"] = score.unmatched_edges
    for a, b in sorted(pred - truth):
        if (b, a) in truth:
            cause = FALSE_CAUSES[1]
        elif frozenset((a, b)) not in score.judged:
            cause = FALSE_CAUSES[2]
        else:
            overlap = max(stacked_area(bags[a].cells, bags[b].cells))
            cause = FALSE_CAUSES[3] if overlap > 0 else FALSE_CAUSES[4]
        out[f"false: {cause}"] += 1
    return out


def on_top_counts_band(score: FrameScore, bags: dict, band=(0.0, MIN_STACK_AREA)) -> list:
    """[tp, fp, fn] of one frame's on-top graph with every bag pair whose true footprint overlap
    (truth.relations.stacked_area, the larger side) lies strictly inside `band` (m^2) left out
    of all three counts: whichever way the graph and the truth judge such a pair, it is
    don't-care. Edges of regions matched to no bag stay false. score: score_frame's; bags:
    name -> BagState."""
    lo, hi = band
    truth, pred = set(map(tuple, score.true_on_top)), set(map(tuple, score.predicted_on_top))
    overlap = {
        p: max(stacked_area(bags[p[0]].cells, bags[p[1]].cells))
        for p in {tuple(sorted(q)) for q in truth | pred}
    }

    def counted(pairs) -> int:
        return sum(1 for p in pairs if not lo < overlap[tuple(sorted(p))] < hi)

    return [
        counted(pred & truth),
        counted(pred - truth) + score.unmatched_edges,
        counted(truth - pred),
    ]
