"""Scores of perception against the simulator's truth (truth/scoring.py), and the on-top truth
they compare with (truth.relations.on_top), on synthetic masks, boxes and one synthetic frame."""

import math

import numpy as np
import pytest
from helpers import H, W, X_WC_down, segment, two_rectangles
from pydrake.math import RigidTransform, RotationMatrix

from pile_retrieval.systems.camera import intrinsics
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.truth import relations
from pile_retrieval.truth import scoring as gt
from pile_retrieval.truth.bag_state import BagState, box_corners


def bags_of(cells: dict) -> dict:
    """name -> BagState with the given cells [(X_WC 4x4, size)] (what on_top reads)."""
    return {
        n: BagState(n, np.array([0.14, 0.11, 0.04]), RigidTransform(), c) for n, c in cells.items()
    }


def test_hungarian_iou_and_over_under_segmentation():
    bags = {"a": np.zeros((10, 20), bool), "b": np.zeros((10, 20), bool)}
    bags["a"][:, :10] = True
    bags["b"][:, 10:] = True
    # Region 0 covers half of a, region 1 the other half of a, region 2 all of b plus nothing.
    regions = np.full((10, 20), -1, np.int32)
    regions[:5, :10] = 0
    regions[5:, :10] = 1
    regions[:, 10:] = 2
    inter, rpx, bpx = gt.overlap_counts(regions, 3, [bags["a"], bags["b"]])
    np.testing.assert_array_equal(inter, [[50, 0], [50, 0], [0, 100]])
    iou = gt.iou_matrix(inter, rpx, bpx)
    assert gt.hungarian(iou) == [(0, 0), (2, 1)] or gt.hungarian(iou) == [(1, 0), (2, 1)]
    over, under = gt.over_under(inter, bpx)
    assert list(over) == [True, False] and list(under) == [False, False]
    # One region over both bags: both under-segmented.
    inter, rpx, bpx = gt.overlap_counts(np.zeros((10, 20), np.int32), 1, [bags["a"], bags["b"]])
    over, under = gt.over_under(inter, bpx)
    assert list(over) == [False, False] and list(under) == [True, True]
    # A bag peeking out with fewer than min_px pixels is neither.
    over, under = gt.over_under(np.array([[100, 5]]), np.array([100, 5]), min_px=20)
    assert list(under) == [False, False]


def test_score_frame_counts_on_top_answers_against_the_truth():
    rgb, depth = two_rectangles()
    seg = segment(rgb, depth)
    masks = {"low": np.zeros((H, W), bool), "up": np.zeros((H, W), bool)}
    masks["low"][100:300, 100:300] = True
    masks["low"][150:250, 280:300] = False
    masks["up"][150:250, 280:450] = True
    full = {"low": 40000, "up": 17000}
    s = gt.score_frame(seg, masks, full, "low", {("up", "low")})
    assert s.mean_iou > 0.97 and s.over == 0 and s.under == 0
    assert s.target_found and s.target_visible_fraction == pytest.approx(0.95)
    assert (s.tp, s.fp, s.fn) == (1, 0, 0)
    s = gt.score_frame(seg, masks, full, "low", {("low", "up")})  # truth the other way
    assert (s.tp, s.fp, s.fn) == (0, 1, 1)
    empty = gt.score_frame(
        Segmentation(region_image=np.full((H, W), -1, np.int32)),
        masks,
        full,
        "low",
        {("up", "low")},
    )
    assert empty.mean_iou == 0.0 and not empty.target_found and (empty.tp, empty.fn) == (0, 1)


def test_true_on_top_from_stacked_footprints_and_support():
    def cell(x, y, z, pitch_deg=0.0):
        X = np.eye(4)
        X[:3, :3] = RotationMatrix.MakeYRotation(math.radians(pitch_deg)).matrix()
        X[:3, 3] = [x, y, z]
        return (X, [0.08, 0.11, 0.04])

    low = [cell(0.56, 0, 0.02), cell(0.64, 0, 0.02)]
    # Overlapping the lower bag's right end by 4 cm, 4 cm higher.
    over = [cell(0.68, 0, 0.06), cell(0.76, 0, 0.06)]
    up, down = relations.stacked_area(over, low)
    assert up == pytest.approx(0.04 * 0.11, rel=0.1) and down == 0
    # Side by side (touching), level: on top of neither; touching from above: support decides.
    beside = [cell(0.56, 0.11, 0.02), cell(0.64, 0.11, 0.02)]
    bags = bags_of({"low": low, "over": over, "beside": beside})
    contacts = {
        ("over", "low"): 0.9,
        ("low", "over"): -0.9,
        ("beside", "low"): 0.0,
        ("low", "beside"): 0.0,
    }
    assert relations.on_top(bags, contacts) == {("over", "low")}
    lean = bags_of({"low": low, "lean": [cell(0.74, 0, 0.05, pitch_deg=30)]})
    assert relations.on_top(lean, {("lean", "low"): 0.8, ("low", "lean"): -0.8}) == {
        ("lean", "low")
    }
    # Not touching: lying over still counts, side by side does not.
    assert relations.on_top(bags, {}) == {("over", "low")}
    assert relations.on_top(bags, {}, pairs=[("low", "beside")]) == set()


def test_on_top_errors_name_the_cause_of_each_missed_and_false_pair():
    def cell(x, y):
        X = np.eye(4)
        X[:3, 3] = [x, y, 0.02]
        return (X, [0.14, 0.08, 0.04])

    bags = bags_of(
        {
            "low": [cell(0.60, 0.0)],
            "over": [cell(0.70, 0.0)],
            "beside": [cell(0.60, 0.085)],
            "edge": [cell(0.60, -0.0795)],
            "far": [cell(0.90, 0.3)],
            "hidden": [cell(0.60, 0.0)],
        }
    )
    # edge's side overlaps low's by a strip: some overlap, but under 5 cm^2.
    assert (
        0
        < max(relations.stacked_area(bags["edge"].cells, bags["low"].cells))
        < relations.MIN_STACK_AREA
    )
    assert max(relations.stacked_area(bags["beside"].cells, bags["low"].cells)) == 0.0
    pairs = [
        ("low", "over"),
        ("low", "beside"),
        ("low", "edge"),
        ("low", "hidden"),
        ("edge", "far"),
    ]
    judged = {frozenset(p) for p in pairs[:4]}
    regions = {0: "low", 1: "over", 2: "beside", 3: "edge", 4: "far"}
    # Found the wrong way round; a bag without a region; a region matched to nothing (2 edges),
    # a pair the camera cannot judge, one with no overlap and one overlapping by a strip.
    s = gt.FrameScore(
        true_on_top=[("hidden", "low"), ("over", "low")],
        predicted_on_top=[("beside", "low"), ("edge", "far"), ("edge", "low"), ("low", "over")],
        region_bag=regions,
        unmatched_edges=2,
        judged=judged,
    )
    e = gt.on_top_errors(s, {(1, 0): None, (0, 1): None}, bags)
    assert {k: v for k, v in e.items() if v} == {
        "missed: a bag without a matched region": 1,
        "missed: ordered the other way": 1,
        "false: a region matched to no bag": 2,
        "false: truth has the other order": 1,
        "false: a pair the camera cannot judge": 1,
        "false: footprints overlap under MIN_STACK_AREA": 1,
        "false: footprints do not overlap": 1,
    }
    # Compared but level; never compared.
    s = gt.FrameScore(
        true_on_top=[("beside", "low"), ("over", "low")], region_bag=regions, judged=judged
    )
    e = gt.on_top_errors(s, {(1, 0): None, (0, 1): None}, bags)
    assert {k: v for k, v in e.items() if v} == {
        "missed: level within on_top_min_dz": 1,
        "missed: regions not adjacent": 1,
    }


def test_touching_pairs_and_silhouettes():
    masks = {
        "a": np.zeros((50, 50), bool),
        "b": np.zeros((50, 50), bool),
        "c": np.zeros((50, 50), bool),
    }
    masks["a"][10:30, 10:30] = True
    masks["b"][10:30, 30:45] = True
    masks["c"][40:48, 0:5] = True
    assert gt.touching_pairs(masks) == {frozenset(("a", "b"))}
    # The silhouette of a 0.1 m cube 1 m below a downward camera: about 64 px square.
    X = X_WC_down().GetAsMatrix4()
    X_WB = np.eye(4)
    X_WB[:3, 3] = [0.6, 0.0, 0.05]
    corners = box_corners(X_WB, [0.1] * 3)
    m = gt.silhouette([corners], X, W, H, *intrinsics(W, H, 45.0))
    side = 0.1 * 579.41 / 0.9  # the top face, 0.9 m from the camera
    assert m.sum() == pytest.approx(side**2, rel=0.06)


def test_regions_to_bags_names_the_bag_each_region_shows_most():
    label = np.zeros((10, 20), np.int32)
    label[:, :10] = 7
    label[:, 10:] = 8
    regions = np.full((10, 20), -1, np.int32)
    regions[:, 2:12] = 0  # 80 pixels on a, 20 on b
    regions[0, 19] = 1  # one pixel on b
    assert gt.regions_to_bags(regions, 3, label[:, :, None], {"a": 7, "b": 8}) == [
        ("a", 0.8),
        ("b", 1.0),
        (None, 0.0),
    ]


def test_on_top_counts_band_leaves_out_only_pairs_of_a_small_true_overlap():
    def cell(x, y):
        X = np.eye(4)
        X[:3, 3] = [x, y, 0.02]
        return (X, [0.14, 0.08, 0.04])

    bags = bags_of(
        {
            "low": [cell(0.60, 0.0)],
            "over": [cell(0.70, 0.0)],  # overlaps low by 4 x 8 cm
            "beside": [cell(0.60, 0.085)],  # no overlap
            "edge": [cell(0.60, -0.0795)],  # a strip under 5 cm^2
        }
    )
    # A false pair on the strip is don't-care; a false pair without overlap, a reversed pair
    # and the region matched to no bag stay false.
    s = gt.FrameScore(
        true_on_top=[("over", "low")],
        predicted_on_top=[("beside", "low"), ("edge", "low"), ("low", "over")],
        unmatched_edges=1,
    )
    assert [s.tp, s.fp, s.fn] == [0, 0, 0]  # FrameScore's own counts are score_frame's
    assert gt.on_top_counts_band(s, bags) == [0, 3, 1]
    # A true pair on the strip (truth's contact rule) missed: don't-care; the big one found.
    s = gt.FrameScore(
        true_on_top=[("edge", "low"), ("over", "low")], predicted_on_top=[("over", "low")]
    )
    assert gt.on_top_counts_band(s, bags) == [1, 0, 0]
    # With an empty band every pair counts, as the strict score does.
    assert gt.on_top_counts_band(s, bags, band=(0.0, 0.0)) == [1, 0, 1]
