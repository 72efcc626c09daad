"""Perception: RGB2D segmentation with depth refinement, TOPADJACENTREGION and the
Rgb2dSegmenter system, each against known answers on synthetic data."""

import math

import numpy as np
import pytest
from helpers import (
    CAM_Z,
    CAMERA,
    GRAY,
    RED,
    H,
    W,
    X_WC_down,
    segment,
    segmenter_config,
    two_rectangles,
)
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageRgba8U

from pile_retrieval.systems.camera import CameraModel
from pile_retrieval.systems.color_matching import color_distance, match_colors
from pile_retrieval.systems.image_filters import label_boundary
from pile_retrieval.systems.on_top_graph import top_adjacency_graph, top_adjacent_region
from pile_retrieval.systems.perception import (
    Rgb2dSegmenter,
    region_of_interest,
    target_region,
)
from pile_retrieval.systems.region_refinement import grow_side_faces, split_and_merge
from pile_retrieval.systems.segmentation_types import Region
from pile_retrieval.systems.segmenter_config import ColorSpec, SegmenterConfig

config = segmenter_config


# --- segmentation pieces ----------------------------------------------------------------------


def test_color_match_tolerates_shading_but_not_hue():
    palette = np.array([[0.8, 0.1, 0.1], [0.1, 0.1, 0.8]])
    means = np.array([[0.8, 0.1, 0.1], [0.55, 0.07, 0.07], [0.47, 0.47, 0.47], [0.1, 0.1, 0.75]])
    np.testing.assert_array_equal(match_colors(means, palette, 0.3, 0.25), [0, 0, -1, 1])
    assert color_distance(means[:1], palette, 0.25)[0, 0] == pytest.approx(0.0, abs=1e-5)


def test_label_boundary_is_mask_minus_erosion():
    labels = np.full((6, 6), -1, np.int32)
    labels[1:5, 1:5] = 0
    b = label_boundary(labels)
    assert b.sum() == 12 and not b[2:4, 2:4].any()


def test_split_and_merge_splits_across_an_edge_and_reassigns_the_band():
    color = np.full((20, 30), -1, np.int32)
    color[2:18, 2:28] = 0
    edges = np.zeros((20, 30), bool)
    edges[:, 14:16] = True  # a depth edge across the middle
    out, colors = split_and_merge(color, edges, 1, min_pixels=20, merge_max_px=4)
    assert list(colors) == [0, 0]
    assert set(np.unique(out)) == {-1, 0, 1}
    assert (out[2:18, 2:14] == 0).all() and (out[2:18, 16:28] == 1).all()
    assert (out[2:18, 14:16] >= 0).all()  # the edge band joined one of the sides
    assert (out == -1).sum() == 20 * 30 - 16 * 26


def test_side_faces_grow_down_from_their_owner():
    regions = np.full((1, 20), -1, np.int32)
    regions[0, :3] = 2  # a top face at depth 0.871 m
    regions[0, 16:] = 1  # the bag below at 0.906 m, which the face stands on
    side = np.zeros((1, 20), bool)
    side[0, 3:16] = True
    depth = np.r_[np.full(3, 0.871), np.linspace(0.872, 0.905, 13), np.full(4, 0.906)][None]
    out = grow_side_faces(regions, side, depth.astype(np.float32), 0.025, 16)
    np.testing.assert_array_equal(out[0], [2] * 16 + [1] * 4)  # the whole face, from the top
    # Across an occlusion jump (4 cm between neighbours) nothing flows.
    depth2 = depth.copy()
    depth2[0, :3] = 0.83
    out = grow_side_faces(regions, side, depth2.astype(np.float32), 0.025, 16)
    assert (out[0, 3:16] == -1).all()
    # A steep part rising away from its region (a tilted cell) is reached only from a region of
    # its own color.
    rising = np.r_[np.full(3, 0.90), np.linspace(0.895, 0.84, 13), np.full(4, 0.95)][None]
    regions2 = regions.copy()
    regions2[0, :3] = 0
    out = grow_side_faces(regions2, side, rising.astype(np.float32), 0.025, 16)
    assert (out[0, 3:16] == -1).all()
    colors = np.zeros((1, 20), np.int64)
    out = grow_side_faces(
        regions2, side, rising.astype(np.float32), 0.025, 16, colors, np.array([0, 1, 1])
    )
    assert (out[0, :16] == 0).all()
    # Only as far as `iterations` pixels.
    out = grow_side_faces(regions, side, depth.astype(np.float32), 0.025, 5)
    np.testing.assert_array_equal(out[0, :9], [2] * 8 + [-1])


def test_a_side_face_hangs_below_its_edge_and_does_not_run_along_a_wall():
    # Seen from above, a bag's top (columns 0-9 of row 0) lies against a wall whose face
    # (row 1, a side face) is level with the bag's top along the bag and beyond its end; the
    # pixels are 2 mm apart in the table plane. Without the points, the label runs along the
    # whole face; with them, no farther than offset_tol beyond the bag's end.
    regions = np.full((2, 40), -1, np.int32)
    regions[0, :10] = 0
    side = np.zeros((2, 40), bool)
    side[1, :] = True
    depth = np.full((2, 40), 0.90, np.float32)
    xyz = np.zeros((2, 40, 3))
    xyz[:, :, 0] = 0.002 * np.arange(40)
    xyz[1, :, 1] = 0.002
    xyz[:, :, 2] = 0.04
    assert (grow_side_faces(regions, side, depth, 0.025, 40)[1] == 0).all()
    out = grow_side_faces(regions, side, depth, 0.025, 40, xyz=xyz, min_slope=1.5, offset_tol=0.004)
    np.testing.assert_array_equal(out[1], [0] * 11 + [-1] * 29)  # col 11: 4.5 mm from col 9
    # A face that drops away below the bag's end (a vertical face: the same x, lower and
    # lower) hangs from it and joins it all the way down.
    regions = np.full((1, 20), -1, np.int32)
    regions[0, :3] = 0
    side = np.zeros((1, 20), bool)
    side[0, 3:] = True
    depth = np.r_[np.full(3, 0.86), np.linspace(0.862, 0.9, 17)][None].astype(np.float32)
    xyz = np.zeros((1, 20, 3))
    xyz[0, :3, 0] = [0.0, 0.002, 0.004]
    xyz[0, 3:, 0] = 0.005
    xyz[0, :, 2] = 0.94 - depth[0] + 0.0
    out = grow_side_faces(regions, side, depth, 0.025, 20, xyz=xyz, min_slope=1.5, offset_tol=0.004)
    assert (out[0] == 0).all()


def test_a_visible_side_face_belongs_to_the_upper_bag():
    """An upper red box whose right side face, seen obliquely, ramps down 4 cm over 10 px onto a
    lower blue box, rendered black (unlit): the face joins the red region."""
    rgb, depth = two_rectangles(step=False)
    rgb[150:250, 280:450] = (25, 25, 204)
    rgb[100:300, 100:290] = RED
    depth[100:300, 100:290] = CAM_Z - 0.08
    rgb[100:300, 290:300] = 0
    depth[100:300, 290:300] = (CAM_Z - 0.08 + 0.04 * np.arange(1, 11) / 10)[None]
    seg = segment(rgb, depth)
    red = seg.regions[seg.target_index]
    assert red.mask[100:300, 100:300].mean() > 0.99 and red.pixel_count < 40000 + 200
    blue = next(r for r in seg.regions if r.color_name == "blue")
    assert seg.on_top[blue.id] == [red.id]


def test_segmentation_of_two_rectangles_with_a_depth_step():
    rgb, depth = two_rectangles(step=True)
    seg = segment(rgb, depth)
    assert len(seg.regions) == 2
    a, b = sorted(seg.regions, key=lambda r: r.points[:, 2].mean())
    # A lost to B the 2000 pixels B covers; the split follows the depth step within a pixel or two.
    assert abs(a.pixel_count - 38000) < 300 and abs(b.pixel_count - 17000) < 300
    assert a.points[:, 2].mean() == pytest.approx(0.04, abs=2e-3)
    assert b.points[:, 2].mean() == pytest.approx(0.08, abs=2e-3)
    assert a.color_name == b.color_name == "red"
    np.testing.assert_allclose(a.mean_rgb, np.array(RED) / 255, atol=0.01)
    # B is on top of A, nothing on top of B; the target is the larger red region.
    assert seg.on_top[a.id] == [b.id] and seg.on_top[b.id] == []
    assert seg.adjacent[a.id] == [b.id]
    assert seg.target_index == a.id
    assert seg.region_image.shape == (H, W)
    assert ((seg.region_image >= 0) == (a.mask | b.mask)).all()
    # Boundary points lie on the mask's border and are a small subset of the points.
    assert 0 < len(a.boundary) < 0.1 * a.area
    assert a.area == a.pixel_count  # every pixel has valid depth here


def test_without_a_depth_step_the_same_color_stays_one_region():
    rgb, depth = two_rectangles(step=False)
    seg = segment(rgb, depth)
    assert len(seg.regions) == 1
    assert seg.regions[0].pixel_count == pytest.approx(40000 + 17000 - 2000, abs=50)


def bag_rectangles(boxes, z=0.04, groove_cols=()):
    """Red bags on the gray table, all at height z (level): boxes of (row0, row1, col0, col1)
    pixels (1.73 mm per px at this depth: 52 x 104 px is a 0.09 x 0.18 m bag) and a V-groove
    2 cm deep, 8 px wide, down the image at each of groove_cols."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:] = GRAY
    depth = np.full((H, W), CAM_Z, np.float32)
    for r0, r1, c0, c1 in boxes:
        rgb[r0:r1, c0:c1] = RED
        depth[r0:r1, c0:c1] = CAM_Z - z
    red = (rgb == RED).all(axis=2)
    for c in groove_cols:
        dip = np.clip(0.02 * (1 - np.abs(np.arange(W) - float(c)) / 4.0), 0, None)
        depth += np.where(red, dip[None, :], 0).astype(np.float32)
    return rgb, depth


def test_a_crease_does_not_split_a_bag():
    """A bent bag (0.09 x 0.18 m): a V-groove across it gives LoG edges, but both sides are
    level at the groove and together no larger than a bag, so the pieces are merged again."""
    rgb, depth = bag_rectangles([(200, 252, 150, 254)], groove_cols=[202])
    seg = segment(rgb, depth)
    assert len(seg.regions) == 1 and seg.regions[0].pixel_count > 52 * 104 - 52 * 8
    seg = segment(rgb, depth, config(crease_merge_max_dz=0.0))
    assert len(seg.regions) >= 2  # without the re-merge the groove splits it


def test_a_long_bent_bag_is_one_region_when_the_robot_expects_bags_that_long():
    """A 0.26 x 0.08 m bag (158 x 49 px at 5 cm), creased: the crease's edges split it, and the
    pieces together are longer than the default largest bag (0.20 m), so they stay two. Told
    that bags that long may lie in the pile (config_from_scenario raises bag_max_size to the
    scenario's largest bag), the pieces are merged again into one."""
    rgb, depth = bag_rectangles([(200, 249, 150, 308)], z=0.05, groove_cols=[203])
    assert len(segment(rgb, depth).regions) == 2
    seg = segment(rgb, depth, config(bag_max_size=[0.26, 0.11]))
    assert len(seg.regions) == 1 and seg.regions[0].pixel_count == 49 * 158


def test_two_level_bags_of_one_color_side_by_side_are_not_merged_into_one():
    """Two red bags side by side along their length, level, a groove where they touch: merged,
    they would be 0.18 m wide, wider than a bag's cross-section can be (0.11 x 0.05 m: 0.121 m)."""
    rgb, depth = bag_rectangles([(150, 254, 200, 252), (150, 254, 252, 304)], groove_cols=[252])
    seg = segment(rgb, depth)
    assert len(seg.regions) == 2
    cols = sorted(np.nonzero(seg.region_image == r.id)[1].mean() for r in seg.regions)
    assert cols == pytest.approx([226, 278], abs=4)
    # Without the size limits (bag_max_thickness 0) the level neighbours are merged.
    seg = segment(rgb, depth, config(bag_max_thickness=0.0))
    assert len(seg.regions) == 1


def test_two_level_bags_of_one_color_touching_at_a_corner_are_cut_at_the_neck():
    """Two red bags end to end, level, overlapping by a 6 x 10 px corner and no depth edge
    between them: one region 0.35 m long, longer than any bag, cut at its neck into the two."""
    rgb, depth = bag_rectangles([(150, 202, 100, 206), (196, 248, 200, 306)])
    seg = segment(rgb, depth)
    assert len(seg.regions) == 2
    for r0, r1, c0, c1 in [(150, 202, 100, 200), (202, 248, 206, 306)]:
        ids, counts = np.unique(seg.region_image[r0:r1, c0:c1], return_counts=True)
        assert counts.max() == counts.sum() and ids[0] >= 0  # each bag's pixels: one region
    seg = segment(rgb, depth, config(bag_max_thickness=0.0))
    assert len(seg.regions) == 1


def test_two_colors_give_two_regions_and_the_target_is_the_red_one():
    rgb, depth = two_rectangles(step=False)
    rgb[150:250, 280:450] = (25, 25, 204)
    seg = segment(rgb, depth)
    assert sorted(r.color_name for r in seg.regions) == ["blue", "red"]
    assert seg.regions[seg.target_index].color_name == "red"
    # Level neighbours: adjacent, neither on top (the margin on_top_min_dz).
    assert all(v == [] for v in seg.on_top.values())
    assert len(seg.adjacent[0]) == 1


def bar_across(red_cols: list, blue_cols=(290, 314)):
    """Red bags 0.085 m wide (51 px, 1.66 mm per px at this depth) over the columns red_cols,
    on the table (z = 0.04), and a blue bar 4 cm higher lying across them over blue_cols."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:] = GRAY
    depth = np.full((H, W), CAM_Z, np.float32)
    for c0, c1 in red_cols:
        rgb[200:251, c0:c1] = RED
        depth[200:251, c0:c1] = CAM_Z - 0.04
    rgb[170:281, blue_cols[0] : blue_cols[1]] = (25, 25, 204)
    depth[170:281, blue_cols[0] : blue_cols[1]] = CAM_Z - 0.08
    return rgb, depth


def test_one_bag_seen_in_two_pieces_around_an_occluder_is_one_region():
    """A blue bar lies across the middle of a 0.14 m red bag (84 px), so red is seen in two
    pieces: level, one color, the bar on both, their union no larger than a bag: one region,
    with blue on top of it. Without the merge, two."""
    rgb, depth = bar_across([(260, 344)])
    seg = segment(rgb, depth)
    assert sorted(r.color_name for r in seg.regions) == ["blue", "red"]
    red = seg.regions[seg.target_index]
    assert red.pixel_count == pytest.approx(51 * (84 - 24), abs=300)
    blue = next(r for r in seg.regions if r.color_name == "blue")
    assert seg.on_top[red.id] == [blue.id]
    seg = segment(rgb, depth, config(merge_pieces=False))
    assert sorted(r.color_name for r in seg.regions) == ["blue", "red", "red"]


def test_two_bags_of_one_color_under_one_occluder_stay_two():
    """Two red bags end to end (0.28 m together, longer than any bag) under one blue bar: two
    regions, however level and alike they are."""
    rgb, depth = bar_across([(218, 302), (302, 386)], blue_cols=(290, 314))
    seg = segment(rgb, depth)
    assert sorted(r.color_name for r in seg.regions) == ["blue", "red", "red"]


def test_a_thin_sliver_between_two_steps_is_kept():
    """A red strip 7 px wide and 40 px tall shows between a blue bag 8 cm higher and the table:
    the LoG band of both steps eats its core, yet the sliver stays a region."""
    rgb, depth = two_rectangles(step=False)
    rgb[:], depth[:] = GRAY, CAM_Z
    rgb[100:140, 100:300] = RED
    depth[100:140, 100:300] = CAM_Z - 0.04
    rgb[80:160, 120:293] = (25, 25, 204)
    depth[80:160, 120:293] = CAM_Z - 0.12
    seg = segment(rgb, depth)
    sliver = seg.region_image[100:140, 293:300]
    assert (sliver >= 0).mean() > 0.6 and len(np.unique(sliver[sliver >= 0])) == 1
    assert seg.regions[int(sliver[20, 3])].color_name == "red"


def test_regions_close_only_in_the_table_plane_are_not_adjacent():
    """A red bag on the table and, 4 px (7 mm) beside it, a blue bag 8 cm higher (in a pile it
    would lie on a third bag): their borders are within ADJREGIONDISTTH in the table plane, but
    the table shows between them in the image, so neither lies on the other."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:] = GRAY
    depth = np.full((H, W), CAM_Z, np.float32)
    rgb[150:300, 220:318] = RED
    depth[150:300, 220:318] = CAM_Z - 0.04
    rgb[150:300, 322:420] = (25, 25, 204)
    depth[150:300, 322:420] = CAM_Z - 0.12
    seg = segment(rgb, depth)
    assert [r.color_name for r in seg.regions] == ["red", "blue"]
    assert seg.adjacent == {0: [], 1: []} and seg.on_top == {0: [], 1: []}
    seg = segment(rgb, depth, config(adj_max_gap_px=0.0))
    assert seg.on_top == {0: [1], 1: []}  # by the table plane alone: blue on red


def test_a_region_longer_than_any_bag_is_split_where_one_bag_tilts_onto_another():
    """Two red bags end to end: one flat on the table (0.18 m), the other rising from where it
    touches it at its level up to 14 cm at 45 degrees. No depth step between them, so one red
    region 0.28 m long, longer than a bag and its side faces can be; split again at the kink:
    two regions, the tilted one on top. Without the bound, one."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:] = GRAY
    depth = np.full((H, W), CAM_Z, np.float32)
    rgb[200:251, 130:300] = RED
    depth[200:251, 130:240] = CAM_Z - 0.04
    depth[200:251, 240:300] = CAM_Z - (0.04 + 0.10 * np.arange(60) / 60.0)[None, :]
    seg = segment(rgb, depth)
    assert [r.color_name for r in seg.regions] == ["red", "red"]
    flat, tilted = int(seg.region_image[225, 180]), int(seg.region_image[225, 280])
    assert flat != tilted and seg.on_top[flat] == [tilted]
    assert abs(np.flatnonzero(seg.regions[flat].mask[225]).max() - 240) <= 3
    seg = segment(rgb, depth, config(bag_max_thickness=0.0))
    assert len(seg.regions) == 1


def test_small_fragments_are_dropped():
    rgb, depth = two_rectangles(step=True)
    rgb[400:405, 500:505] = RED
    depth[400:405, 500:505] = CAM_Z - 0.04
    seg = segment(rgb, depth)
    assert len(seg.regions) == 2 and not (seg.region_image[400:405, 500:505] >= 0).any()


def test_region_of_interest_is_the_box_of_the_pixels_above_the_table_plus_the_margin():
    z = np.zeros((H, W))
    z[100:200, 300:350] = 0.04
    z[0, 0] = np.nan  # no depth: not above the table
    rows, cols = region_of_interest(z, config(roi_margin_px=10))
    assert (rows, cols) == (slice(90, 210), slice(290, 360))
    rows, cols = region_of_interest(z, config(roi_margin_px=200))  # clipped to the image
    assert (rows, cols) == (slice(0, 400), slice(100, 550))
    assert region_of_interest(z, config(roi_margin_px=-1)) == (slice(0, H), slice(0, W))
    assert region_of_interest(np.zeros((H, W)), config()) is None


def test_target_region_is_the_largest_of_the_target_color():
    regions = [
        slab(0.0, 0.04, 0.0, 0.04, 0.04),
        slab(0.0, 0.08, 0.0, 0.08, 0.04),
        slab(0.0, 0.12, 0.0, 0.12, 0.04),
    ]
    for k, (r, color) in enumerate(zip(regions, ("red", "red", "blue"))):
        r.id, r.color_name = k, color
    assert target_region(regions, "red") == 1
    assert target_region(regions, "") is None
    assert target_region(regions[:1] + regions[2:], "blue") == 2


# --- TOPADJACENTREGION ------------------------------------------------------------------------


def slab(x0, x1, y0, y1, z, step=0.004) -> Region:
    """A horizontal grid of points at height z and its outline."""
    xs = np.arange(x0, x1 + 1e-9, step)
    ys = np.arange(y0, y1 + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    on_edge = (gx == xs[0]) | (gx == xs[-1]) | (gy == ys[0]) | (gy == ys[-1])
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], 1)
    return Region(
        id=0,
        mask=np.zeros((1, 1), bool),
        points=pts,
        boundary=pts[on_edge.ravel()],
        mean_rgb=np.zeros(3),
    )


def test_top_adjacent_region_on_two_overlapping_slabs():
    lower = slab(0.0, 0.16, 0.0, 0.10, 0.04)
    # The upper slab covers the lower one's right part: the lower's visible part ends where it
    # starts.
    upper = slab(0.12, 0.28, 0.0, 0.10, 0.08)
    lower = Region(
        id=0,
        mask=lower.mask,
        points=lower.points[lower.points[:, 0] < 0.12 - 1e-9],
        boundary=None,
        mean_rgb=lower.mean_rgb,
    )
    lower.boundary = slab(0.0, 0.116, 0.0, 0.10, 0.04).boundary
    upper.id = 1
    regions = [lower, upper]
    for metric in ("xy", "xyz"):
        cfg = config(adjacency_metric=metric)
        if metric == "xyz":  # in 3D the 4 cm step is farther than ADJREGIONDISTTH ...
            on, _ = top_adjacent_region(regions, 0, cfg)
            assert on == []
            # ... unless the step is small (the paper's thin bags): 1.3 cm.
            thin = Region(
                id=1,
                mask=upper.mask,
                points=upper.points - [0, 0, 0.027],
                boundary=upper.boundary - [0, 0, 0.027],
                mean_rgb=upper.mean_rgb,
            )
            regions_thin = [lower, thin]
            on, compared = top_adjacent_region(regions_thin, 0, cfg)
            assert on == [1]
            on, _ = top_adjacent_region(regions_thin, 1, cfg)
            assert on == []
            continue
        on, compared = top_adjacent_region(regions, 0, cfg)
        assert on == [1]  # the upper one is found on top of the lower
        on_upper, _ = top_adjacent_region(regions, 1, cfg)
        assert on_upper == []  # the lower one is not on top of the upper
        ins_lower, ins_upper = compared[1]
        # The compared points lie within ADJ + INSIDE of the shared border x = 0.12.
        assert ins_lower[:, 0].min() > 0.12 - 0.015 - 0.02 - 1e-9
        assert ins_upper[:, 0].max() < 0.12 + 0.015 + 0.02 + 1e-9
        assert ins_lower[:, 2] == pytest.approx(0.04) and ins_upper[:, 2] == pytest.approx(0.08)
        graph, adjacent, _ = top_adjacency_graph(regions, cfg)
        assert graph == {0: [1], 1: []} and adjacent == {0: [1], 1: [0]}


def test_top_adjacent_region_ignores_far_regions_and_uses_the_border_heights():
    a = slab(0.0, 0.10, 0.0, 0.10, 0.04)
    far = slab(0.20, 0.30, 0.0, 0.10, 0.20)  # 10 cm away: not adjacent however high
    far.id = 1
    # A slab leaning away from a: z = 0.01 + 0.6 * (-x), so its centroid (z = 0.041) is higher than
    # a (0.04), but where they meet (x near 0) it is lower: only the border points count.
    lean = slab(-0.10, -0.004, 0.0, 0.10, 0.0)
    lean.points[:, 2] = 0.01 + 0.6 * (-lean.points[:, 0])
    lean.boundary[:, 2] = 0.01 + 0.6 * (-lean.boundary[:, 0])
    assert lean.points[:, 2].mean() > 0.04
    lean.id = 2
    graph, adjacent, _ = top_adjacency_graph([a, far, lean], config())
    assert adjacent[1] == []
    assert graph[2] == [0] and graph[0] == []  # a is higher than lean where they meet


def test_the_footprint_prior_drops_a_higher_neighbour_no_bag_under_it_reaches():
    # A whole bag (16 x 10 cm) at 4 cm and, 6 mm beyond its end, a higher one (on a third bag
    # out of view): within ADJREGIONDISTTH, so Alg. 2 puts it on top; no 16 x 10 cm bag seen
    # whole reaches under it, so the prior does not.
    whole = slab(0.0, 0.16, 0.0, 0.10, 0.04)
    beside = slab(0.166, 0.30, 0.0, 0.10, 0.08)
    beside.id = 1
    off, _, _ = top_adjacency_graph([whole, beside], config())
    assert off == {0: [1], 1: []}
    prior = config(footprint_prior=True, footprint_bag_size=[0.16, 0.10])
    on, adjacent, compared = top_adjacency_graph([whole, beside], prior)
    assert on == {0: [], 1: []}
    assert adjacent == {0: [1], 1: [0]} and (0, 1) in compared  # still adjacent
    on, _ = top_adjacent_region([whole, beside], 0, prior)
    assert on == []
    # A larger bag might go on under it; and an object's region is no bag: the prior holds back.
    assert top_adjacency_graph([whole, beside], config(footprint_prior=True))[0][0] == [1]
    whole.color_name = "mug"
    mug = config(footprint_prior=True, footprint_bag_size=[0.16, 0.10])
    mug.colors = [ColorSpec(name="mug", object_extent=0.12)]
    assert top_adjacency_graph([whole, beside], mug)[0][0] == [1]


def test_the_footprint_prior_keeps_a_bag_lying_over_a_hidden_one():
    # The two-slab pile of test_top_adjacent_region_on_two_overlapping_slabs: 12 of the lower
    # bag's 16 cm seen, the rest under the upper one; a 16 cm bag grown from it reaches under.
    lower = slab(0.0, 0.116, 0.0, 0.10, 0.04)
    upper = slab(0.12, 0.28, 0.0, 0.10, 0.08)
    upper.id = 1
    prior = config(footprint_prior=True, footprint_bag_size=[0.16, 0.10])
    graph, _, _ = top_adjacency_graph([lower, upper], prior)
    assert graph == {0: [1], 1: []}
    # Grown only to 12 cm it would barely reach under (the sizes bound the prior).
    tight = config(footprint_prior=True, footprint_bag_size=[0.12, 0.10])
    assert top_adjacency_graph([lower, upper], tight)[0] == {0: [], 1: []}


# --- the system -------------------------------------------------------------------------------


def images(rgb, depth):
    color = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    color.mutable_data[:, :, :3] = rgb
    color.mutable_data[:, :, 3] = 255
    d = ImageDepth32F(depth.shape[1], depth.shape[0])
    d.mutable_data[:, :, 0] = depth
    return color, d


def eval_system(rgb, depth, cfg=None):
    system = Rgb2dSegmenter(cfg or config(), CAMERA, "red")
    context = system.CreateDefaultContext()
    color, d = images(rgb, depth)
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, d)
    system.GetInputPort("X_WC").FixValue(context, X_WC_down())
    return system.GetOutputPort("segmentation").Eval(context)


def test_system_with_fixed_inputs():
    rgb, depth = two_rectangles(step=True)
    seg = eval_system(rgb, depth)
    direct = segment(rgb, depth)
    assert len(seg.regions) == 2
    np.testing.assert_array_equal(seg.region_image, direct.region_image)
    assert seg.on_top == direct.on_top and seg.target_index == direct.target_index


def test_system_ports_and_evaluation_only_on_demand(monkeypatch):
    import pile_retrieval.systems.perception as perception

    calls = []
    real = perception.segment_rgbd
    monkeypatch.setattr(perception, "segment_rgbd", lambda *a: calls.append(1) or real(*a))
    system = Rgb2dSegmenter(config(), CAMERA, "red")
    assert [system.get_input_port(i).get_name() for i in range(system.num_input_ports())] == [
        "color_image",
        "depth_image",
        "X_WC",
    ]
    assert system.get_output_port(0).get_name() == "segmentation"
    context = system.CreateDefaultContext()
    # No state, no periodic event: nothing runs while a simulation merely advances.
    assert context.num_discrete_state_groups() == 0 and context.num_abstract_states() == 0
    assert system.GetUniquePeriodicDiscreteUpdateAttribute() is None
    rgb, depth = two_rectangles(step=True)
    color, d = images(rgb, depth)
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, d)
    system.GetInputPort("X_WC").FixValue(context, X_WC_down())
    assert calls == []
    system.GetOutputPort("segmentation").Eval(context)
    system.GetOutputPort("segmentation").Eval(context)
    assert len(calls) == 1  # cached until an input changes
    system.GetInputPort("X_WC").FixValue(context, X_WC_down(cam_z=1.01))
    system.GetOutputPort("segmentation").Eval(context)
    assert len(calls) == 2


def test_degenerate_inputs_give_an_empty_segmentation():
    rgb, depth = two_rectangles(step=True)
    # All background: only gray table.
    seg = eval_system(np.full_like(rgb, 120), depth)
    assert seg.regions == [] and seg.target_index is None and seg.on_top == {}
    # All-NaN depth, all-zero depth, all-inf depth.
    for bad in (np.nan, 0.0, np.inf):
        seg = eval_system(rgb, np.full_like(depth, bad))
        assert seg.regions == [] and seg.target_index is None
    # All black image with valid depth.
    seg = eval_system(np.zeros_like(rgb), depth)
    assert seg.regions == []
    # Empty (0 x 0) images.
    seg = segment(np.zeros((0, 0, 4), np.uint8), np.zeros((0, 0), np.float32))
    assert seg.regions == [] and seg.target_index is None
    # No colors configured: nothing is foreground.
    seg = segment(rgb, depth, config(colors=[]), target="")
    assert seg.regions == []


def test_wrong_size_input_gives_a_clear_error():
    rgb, depth = two_rectangles(step=True)
    with pytest.raises(ValueError, match="configured for 640x480"):
        eval_system(rgb[:240, :320].copy(), depth[:240, :320].copy())
    with pytest.raises(ValueError, match="differ in size"):
        segment(rgb, depth[:100])
    with pytest.raises(ValueError, match="target_color"):
        Rgb2dSegmenter(config(), CAMERA, "green")


def test_the_segmentation_carries_the_segmenters_adjregiondistth():
    """One ADJREGIONDISTTH: the segmenter's, which its Segmentation carries to registration."""
    from pile_retrieval.systems.registration_config import RegistrationConfig
    from pile_retrieval.systems.segmentation_types import Segmentation
    from pile_retrieval.systems.segmenter_config import ADJ_REGION_DIST_TH

    assert SegmenterConfig().adj_region_dist_th == ADJ_REGION_DIST_TH == 0.015  # Table I
    assert Segmentation().adj_region_dist_th == ADJ_REGION_DIST_TH
    assert not hasattr(RegistrationConfig(), "adj_region_dist_th")
    rgb, depth = two_rectangles(step=True)
    assert segment(rgb, depth).adj_region_dist_th == ADJ_REGION_DIST_TH
    assert segment(rgb, depth, config(adj_region_dist_th=0.02)).adj_region_dist_th == 0.02


def test_system_built_from_a_camera_info_back_projects_with_its_intrinsics():
    """A segmenter of another camera (320 x 240, 60 degrees): its ports take that camera's
    images (FixValue -> Eval), and a region's points are the depth back-projected with the
    CameraInfo's focal lengths and principal point."""
    w, h = 320, 240
    info = CameraInfo(w, h, math.radians(60.0))
    system = Rgb2dSegmenter(config(min_region_pixels=40), CameraModel(info, (0.10, 3.0)), "red")
    rgb = np.full((h, w, 3), GRAY, np.uint8)
    depth = np.full((h, w), CAM_Z, np.float32)
    rgb[60:160, 80:200] = RED
    depth[60:160, 80:200] = CAM_Z - 0.04
    context = system.CreateDefaultContext()
    color, d = images(rgb, depth)
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, d)
    system.GetInputPort("X_WC").FixValue(context, X_WC_down())
    seg = system.GetOutputPort("segmentation").Eval(context)
    assert len(seg.regions) == 1 and seg.target_index == 0
    r = seg.regions[0]
    fx, fy, cx, cy = info.focal_x(), info.focal_y(), info.center_x(), info.center_y()
    z = depth[r.pixels[:, 0], r.pixels[:, 1]].astype(float)
    p_C = np.column_stack([(r.pixels[:, 1] - cx) * z / fx, (r.pixels[:, 0] - cy) * z / fy, z])
    np.testing.assert_allclose(r.points, p_C @ np.diag([1.0, -1.0, -1.0]) + [0.6, 0.0, CAM_Z])
    assert system.camera.info.width() == w and system.target_color == "red"


# --- the color-match threshold ----------------------------------------------------------------

# Red turned toward orange: its color_distance from the palette's red (config()) is 0.5 and 1.5
# times color_max_dist (0.30); both lie over 1.2 from the palette's blue.
NEAR_RED, ORANGE = (204, 56, 25), (204, 123, 25)


def one_bag(color):
    """A 200 x 200 px bag of `color` 4 cm high on the gray table."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:] = GRAY
    depth = np.full((H, W), CAM_Z, np.float32)
    rgb[140:340, 220:420] = color
    depth[140:340, 220:420] = CAM_Z - 0.04
    return rgb, depth


def test_the_test_colors_lie_at_half_and_one_and_a_half_times_the_threshold():
    cfg = config()
    palette = np.array([c.rgb for c in cfg.colors])
    d = color_distance(np.array([NEAR_RED, ORANGE]) / 255.0, palette, cfg.color_brightness_weight)
    np.testing.assert_allclose(d[:, 0] / cfg.color_max_dist, [0.5, 1.5], atol=0.01)
    assert d[:, 1].min() > 4 * cfg.color_max_dist


def test_a_color_beyond_the_threshold_matches_nothing():
    cfg = config()
    palette = np.array([c.rgb for c in cfg.colors])
    means = np.array([NEAR_RED, ORANGE]) / 255.0
    np.testing.assert_array_equal(
        match_colors(means, palette, cfg.color_max_dist, cfg.color_brightness_weight), [0, -1]
    )
    # Red is the nearest palette color of both: only the threshold keeps orange out.
    np.testing.assert_array_equal(
        match_colors(means, palette, 1.6 * cfg.color_max_dist, cfg.color_brightness_weight), [0, 0]
    )


def test_a_bag_at_one_and_a_half_times_the_threshold_from_the_target_color_is_not_the_target():
    rgb, depth = one_bag(ORANGE)
    seg = segment(rgb, depth)
    assert seg.target_index is None and seg.regions == []
    # The same bag within the threshold is the target, one region of the bag's pixels.
    rgb, depth = one_bag(NEAR_RED)
    seg = segment(rgb, depth)
    assert len(seg.regions) == 1 and seg.target_index == seg.regions[0].id
    assert seg.regions[0].color_name == "red"
    assert seg.regions[0].pixel_count == pytest.approx(200 * 200, abs=200)
    # And orange is the target of a segmenter whose threshold is raised past 1.5 times.
    rgb, depth = one_bag(ORANGE)
    seg = segment(rgb, depth, config(color_max_dist=1.6 * 0.30))
    assert seg.target_index is not None and seg.regions[seg.target_index].color_name == "red"


def test_what_stands_above_the_table_in_no_palette_color_is_unexplained():
    # A red bag, and a dark wall 6 cm high, 30 px (5 cm) from it: the wall is no region,
    # but every one of its points is unexplained; the bag's are not, nor is the table.
    rgb, depth = bag_rectangles([(100, 152, 100, 204)])
    rgb[80:300, 240:260] = (60, 60, 60)
    depth[80:300, 240:260] = CAM_Z - 0.06
    seg = segment(rgb, depth)
    assert len(seg.regions) == 1 and seg.regions[0].color_name == "red"
    u = seg.unexplained
    assert len(u) == pytest.approx(220 * 20, rel=0.05)
    assert u[:, 2] == pytest.approx(np.full(len(u), 0.06), abs=2e-3)
    # A sliver along the bag's rim (within unexplained_margin_px of it), or a speck smaller
    # than min_region_pixels, is no obstacle.
    rgb, depth = bag_rectangles([(100, 152, 100, 204)])
    depth[100:152, 204:206] = CAM_Z - 0.02
    depth[300:305, 300:305] = CAM_Z - 0.02
    assert len(segment(rgb, depth).unexplained) == 0
