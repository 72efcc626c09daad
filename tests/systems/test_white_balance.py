"""The white balance of color matching: the light's cast and brightness estimated from the
table's pixels."""

import numpy as np
from helpers import CAM_Z, CAMERA, GRAY, H, W, X_WC_down
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from pile_retrieval.systems.color_matching import MAX_GAIN, white_balance_gains
from pile_retrieval.systems.perception import Rgb2dSegmenter
from pile_retrieval.systems.segmenter_config import ColorSpec, SegmenterConfig

CAST = np.array([1.15, 1.0, 0.85])
PURPLE = np.array([0.55, 0.2, 0.7])


def test_the_gains_take_a_dim_cast_table_to_its_nominal_color():
    dim = 0.6
    table = np.full((500, 3), 0.5) * CAST * dim
    g = white_balance_gains(table, [0.5, 0.5, 0.5])
    np.testing.assert_allclose(g * CAST * dim, np.ones(3))
    assert (white_balance_gains(table[:10], [0.5, 0.5, 0.5]) == 1.0).all()  # too few pixels


def test_the_gains_are_bounded_by_an_exposure_range():
    """A table almost black (in shadow) is not brightened without bound."""
    g = white_balance_gains(np.full((500, 3), 0.01), [0.6, 0.6, 0.6])
    np.testing.assert_allclose(g, np.full(3, MAX_GAIN))


def segment_cast(table_rgb, light=CAST, rim_holes=0):
    """The Rgb2dSegmenter (FixValue'd inputs) on a purple bag on the grey table under a light
    of color `light` (per channel); the palette's purple matched within 0.1 only. rim_holes:
    so many pixels along the inside of the bag's outline return no depth (a stereo camera's
    band along a depth step)."""
    rgb = np.zeros((H, W, 3), float)
    rgb[:] = np.array(GRAY) / 255
    rgb[200:250, 250:350] = PURPLE
    depth = np.full((H, W), CAM_Z, np.float32)
    depth[200:250, 250:350] = CAM_Z - 0.04
    if rim_holes:
        inner = depth[200 + rim_holes : 250 - rim_holes, 250 + rim_holes : 350 - rim_holes].copy()
        depth[200:250, 250:350] = 0.0
        depth[200 + rim_holes : 250 - rim_holes, 250 + rim_holes : 350 - rim_holes] = inner
    cfg = SegmenterConfig(
        colors=[ColorSpec("purple", list(PURPLE)), ColorSpec("red", [0.8, 0.1, 0.1])],
        color_max_dist=0.1,
        table_rgb=table_rgb,
    )
    system = Rgb2dSegmenter(cfg, CAMERA, "purple")
    context = system.CreateDefaultContext()
    color, d = ImageRgba8U(W, H), ImageDepth32F(W, H)
    color.mutable_data[:, :, :3] = np.clip(255 * rgb * light, 0, 255).astype(np.uint8)
    color.mutable_data[:, :, 3] = 255
    d.mutable_data[:, :, 0] = depth
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, d)
    system.GetInputPort("X_WC").FixValue(context, X_WC_down())
    return system.GetOutputPort("segmentation").Eval(context)


def test_a_bag_under_a_colored_light_is_found_after_the_white_balance_and_not_without():
    seg = segment_cast(list(np.array(GRAY) / 255))
    assert seg.target_index is not None
    assert seg.regions[seg.target_index].mask[200:250, 250:350].mean() > 0.95
    assert segment_cast([]).target_index is None


def test_a_bag_under_a_dim_light_is_found_after_the_white_balance_and_not_without():
    """Half the light: the purple bag's brightness is off the palette's by log 2, beyond the
    match with brightness weight 0.25 and max distance 0.1; the table's brightness restores it."""
    dim = np.full(3, 0.5)
    seg = segment_cast(list(np.array(GRAY) / 255), dim)
    assert seg.target_index is not None
    assert seg.regions[seg.target_index].mask[200:250, 250:350].mean() > 0.95
    assert segment_cast([], dim).target_index is None


def test_depth_holes_on_a_bag_under_a_colored_light_join_it_by_the_balanced_color():
    """The filled pixels are given to regions by their own color (assign_holes_by_color):
    that color is white balanced as the segments' are, so a rim without depth on a bag under
    a colored light joins the bag rather than the background."""
    seg = segment_cast(list(np.array(GRAY) / 255), rim_holes=3)
    assert seg.target_index is not None
    mask = seg.regions[seg.target_index].mask
    assert mask[200:250, 250:350].mean() > 0.99
    assert mask.sum() <= 50 * 100 * 1.01
