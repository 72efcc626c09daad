"""The white balance of color matching: the light's cast and brightness estimated from the
table's pixels."""

import numpy as np
from helpers import CAM_Z, CAMERA, GRAY, H, W, X_WC_down
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from pile_retrieval.systems.color_matching import (
    MAX_GAIN,
    color_distance,
    match_colors,
    white_balance_gains,
)
from pile_retrieval.systems.perception import Rgb2dSegmenter, saturated_pixels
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


def segment_cast(table_rgb, light=CAST, rim_holes=0, **config):
    """The Rgb2dSegmenter (FixValue'd inputs) on a purple bag on the grey table under a light
    of color `light` (per channel); the palette's purple matched within 0.1 only. rim_holes:
    so many pixels along the inside of the bag's outline return no depth (a stereo camera's
    band along a depth step). config: more SegmenterConfig fields."""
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
        **config,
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
    """0.3 of the light: the purple bag's brightness is off the palette's by log(1 / 0.3) = 1.2,
    beyond the match with the dark weight 0.1 and max distance 0.1; the table's brightness
    restores it."""
    dim = np.full(3, 0.3)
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


ORANGE = np.array([0.95, 0.5, 0.05])
YELLOW = np.array([0.9, 0.8, 0.1])


def test_a_shaded_color_is_nearer_its_palette_color_than_a_brighter_one():
    """Darker than the palette's color by log 2 costs dark_weight * log 2; brighter by as much
    costs the brightness weight; dark_weight None is the old symmetric distance."""
    pal = PURPLE[None, :]
    dark, bright = PURPLE * 0.5, PURPLE * 2.0
    d = color_distance(np.stack([dark, bright]), pal, 0.25, dark_weight=0.1)[:, 0]
    np.testing.assert_allclose(d, [0.1 * np.log(2), 0.25 * np.log(2)], atol=1e-5)
    sym = color_distance(np.stack([dark, bright]), pal, 0.25)[:, 0]
    np.testing.assert_allclose(sym, [0.25 * np.log(2)] * 2, atol=1e-5)
    # a face at 20 % of the light: matched with the dark weight 0.1 within 0.3, not with 0.25
    assert match_colors(PURPLE[None] * 0.2, pal, 0.3, 0.25, dark_weight=0.1)[0] == 0
    assert match_colors(PURPLE[None] * 0.2, pal, 0.3, 0.25)[0] == -1


def test_a_saturated_channel_counts_only_as_a_lower_bound():
    """An orange bag under a warm light (a dev pile's, measured): its red clipped at full scale
    and balanced by the table's red gain 0.68 reads (0.68, 0.5, 0.055), nearer yellow than
    orange; with the red channel censored it is orange again (orange as bright as the other
    channels say would have clipped its red; yellow would not reach 0.68). A yellow segment
    whose red is censored alike stays yellow."""
    palette = np.stack([ORANGE, YELLOW])
    seen = np.array([[0.68, 0.5, 0.055]])
    red = np.array([[True, False, False]])
    assert match_colors(seen, palette, 0.3, 0.25)[0] == 1
    assert match_colors(seen, palette, 0.3, 0.25, censored=red)[0] == 0
    d = color_distance(seen, palette, 0.25, censored=red)[0]
    assert d[0] < 0.02 < 0.1 < d[1]
    yellow_seen = np.array([[0.75, 0.8, 0.1]])  # red clipped below yellow's own level
    assert match_colors(yellow_seen, palette, 0.3, 0.25, censored=red)[0] == 1


def test_saturated_pixels_are_those_at_the_images_clip_level():
    """A red channel clipped at 1.0 and then scaled by an exposure gain of 0.93 (with noise):
    its clipped pixels are found at their level, not at 255; channels well below full scale
    have none."""
    rng = np.random.default_rng(0)
    n = 4000
    rgb = np.column_stack([rng.uniform(0.3, 1.4, n), rng.uniform(0.2, 0.6, n), np.full(n, 0.05)])
    clipped = rgb[:, 0] >= 1.0
    rgb = np.clip(rgb, 0, 1) * 0.93 + rng.normal(0, 0.004, (n, 3))
    sat = saturated_pixels(rgb)
    assert sat[clipped, 0].mean() > 0.99
    assert sat[rgb[:, 0] < 0.85, 0].sum() == 0
    assert not sat[:, 1:].any()


def test_a_shaded_face_under_the_white_balance_joins_its_bag():
    """Half the bag turned from the light, at half the lit half's brightness: with the dark
    weight 0.1 (0.1 log 2 = 0.07, within the 0.1 here) the whole bag is one region of its
    color; without it (the default, the symmetric 0.25 log 2 = 0.17) the shaded half is not."""
    shade = np.ones((H, W, 1))
    shade[200:250, 300:350] = 0.5
    table = list(np.array(GRAY) / 255)
    seg = segment_cast(table, CAST * shade, color_dark_weight=0.1)
    assert seg.target_index is not None
    assert seg.regions[seg.target_index].mask[200:250, 250:350].mean() > 0.97
    plain = segment_cast(table, CAST * shade)
    assert plain.target_index is not None
    assert plain.regions[plain.target_index].mask[200:250, 300:350].mean() < 0.5
