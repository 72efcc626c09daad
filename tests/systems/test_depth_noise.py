"""Perception under a real sensor's depth: holes (0 / non-finite) filled for the image steps
only, the median filter, filled pixels given to regions by their color, and the config that
turns these on; against known answers and against the segmentation of the clean frame."""

from pathlib import Path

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
from pydrake.math import RollPitchYaw
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from pile_retrieval.diagrams.perception_config import config_from_scenario
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.systems.camera_pose import corrected_camera_pose
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.image_filters import fill_depth_holes, median_depth, table_correction
from pile_retrieval.systems.perception import (
    Rgb2dSegmenter,
    assign_holes_by_color,
    segment_rgbd,
)
from pile_retrieval.systems.segmenter_config import check_segmenter_config

SCENARIOS = Path(__file__).resolve().parents[2] / "models" / "scenarios"


def test_holes_take_the_nearest_valid_depth_within_reach():
    depth = np.array([[0.9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5]], np.float32)
    valid = depth > 0
    out, filled = fill_depth_holes(depth, valid, 2.0)
    np.testing.assert_array_equal(filled[0], [0, 1, 1, 0, 0, 1, 1, 0])
    np.testing.assert_allclose(out[0], [0.9, 0.9, 0.9, 0.0, 0.0, 0.5, 0.5, 0.5])
    out, filled = fill_depth_holes(depth, valid, 0.0)  # off
    assert not filled.any() and np.array_equal(out, depth)


def test_the_median_removes_a_spike_and_leaves_a_step():
    depth = np.full((9, 9), 1.0, np.float32)
    depth[:, 5:] = 0.96  # a 4 cm step
    depth[2, 2] = 0.90  # a spike
    valid = np.ones(depth.shape, bool)
    out = median_depth(depth, valid, 5)
    assert out[2, 2] == pytest.approx(1.0)
    np.testing.assert_allclose(out[:, :5], 1.0)
    np.testing.assert_allclose(out[:, 5:], 0.96)
    assert np.array_equal(median_depth(depth, valid, 0), depth)


def test_filled_pixels_go_to_the_region_of_their_color_or_to_the_background():
    regions = np.array([[0, 0, -1, -1, -1, 1, 1]], np.int32)
    region_color = np.array([0, 1])
    measured = np.array([[1, 1, 0, 0, 0, 1, 1]], bool)
    filled = np.ones((1, 7), bool)
    # The holes' own colors: red (0) beside red region 0, none but dark, none and bright.
    pixel_color = np.array([[0, 0, 0, -1, -1, 1, 1]])
    dark = np.array([[0, 0, 0, 0, 1, 0, 0]], bool)
    out = assign_holes_by_color(regions, region_color, pixel_color, dark, measured, filled, 3.0)
    np.testing.assert_array_equal(out[0], [0, 0, 0, -1, 1, 1, 1])


def noisy(depth: np.ndarray, seed: int = 3) -> np.ndarray:
    """depth with 3 mm Gaussian noise, 1 mm steps, a 3-pixel band without return along every
    depth step and 5 % speckle of zeros, as a stereo camera reports it."""
    rng = np.random.default_rng(seed)
    out = np.round((depth + rng.normal(0.0, 0.003, depth.shape)) / 1e-3) * 1e-3
    step = np.zeros(depth.shape, bool)
    step[:, 1:] |= np.abs(np.diff(depth, axis=1)) > 0.01
    step[1:, :] |= np.abs(np.diff(depth, axis=0)) > 0.01
    band = np.zeros(depth.shape, bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            band |= np.roll(np.roll(step, dr, 0), dc, 1)
    out[band | (rng.random(depth.shape) < 0.05)] = 0.0
    out[0, 0] = np.nan
    return out.astype(np.float32)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_a_noisy_frame_with_holes_segments_as_the_clean_one():
    rgb, depth = two_rectangles(step=True)
    clean = segment(rgb, depth)
    raw = noisy(depth)
    seg = segment(rgb, raw, segmenter_config(depth_median_px=5))
    assert len(seg.regions) == len(clean.regions) == 2
    for r in clean.regions:
        best = max(iou(r.mask, s.mask) for s in seg.regions)
        assert best > 0.97
    low, high = sorted(seg.regions, key=lambda r: r.points[:, 2].mean())
    assert seg.on_top[low.id] == [high.id] and seg.on_top[high.id] == []
    assert high.points[:, 2].mean() - low.points[:, 2].mean() == pytest.approx(0.04, abs=2e-3)


def test_without_the_conditioning_the_holes_break_the_segmentation():
    rgb, depth = two_rectangles(step=True)
    clean = segment(rgb, depth)
    off = segmenter_config(depth_fill_px=0.0, depth_median_px=0, hole_by_color=False)
    seg = segment(rgb, noisy(depth), off)
    best = [max((iou(r.mask, s.mask) for s in seg.regions), default=0.0) for r in clean.regions]
    assert min(best) < 0.97


def test_no_point_of_a_region_comes_from_a_pixel_without_depth():
    rgb, depth = two_rectangles(step=True)
    raw = noisy(depth)
    seg = segment(rgb, raw, segmenter_config(depth_median_px=5))
    with np.errstate(invalid="ignore"):
        measured = np.isfinite(raw) & (raw > 0.1)
    for r in seg.regions:
        rows, cols = r.pixels[:, 0], r.pixels[:, 1]
        assert measured[rows, cols].all()
        assert len(r.points) == int((r.mask & measured).sum())
        assert np.isfinite(r.points).all()
        # Each boundary point is one of the region's measured points.
        pts = {tuple(p) for p in np.round(r.points, 9)}
        assert all(tuple(p) in pts for p in np.round(r.boundary, 9))
        # and the masks hold the filled pixels too: more pixels than points
        assert r.pixel_count > len(r.points)


def eval_system(rgb, depth, cfg):
    """The Rgb2dSegmenter's "segmentation" with the frame fixed on its inputs."""
    system = Rgb2dSegmenter(cfg, CAMERA, "red")
    context = system.CreateDefaultContext()
    color = ImageRgba8U(rgb.shape[1], rgb.shape[0])
    color.mutable_data[:, :, :3] = rgb
    color.mutable_data[:, :, 3] = 255
    d = ImageDepth32F(depth.shape[1], depth.shape[0])
    d.mutable_data[:, :, 0] = depth
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, d)
    system.GetInputPort("X_WC").FixValue(context, X_WC_down())
    return system.GetOutputPort("segmentation").Eval(context)


def test_the_system_segments_a_noisy_frame_as_the_function_does():
    rgb, depth = two_rectangles(step=True)
    raw = noisy(depth)
    cfg = segmenter_config(depth_median_px=5)
    seg = eval_system(rgb, raw, cfg)
    direct = segment(rgb, raw, cfg)
    np.testing.assert_array_equal(seg.region_image, direct.region_image)
    assert seg.on_top == direct.on_top and seg.target_index == direct.target_index


def test_a_clean_frame_is_unchanged_by_the_conditioning():
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:] = GRAY
    rgb[100:200, 100:260] = RED
    depth = np.full((H, W), CAM_Z, np.float32)
    depth[100:200, 100:260] = CAM_Z - 0.04
    on = segment(rgb, depth, segmenter_config(depth_median_px=0))
    off = segment(rgb, depth, segmenter_config(depth_fill_px=0.0, hole_by_color=False))
    np.testing.assert_array_equal(on.region_image, off.region_image)
    np.testing.assert_array_equal(on.regions[0].boundary, off.regions[0].boundary)


def test_the_median_is_chosen_from_the_camera():
    path = SCENARIOS / "four_square.yaml"
    assert config_from_scenario(load_scenario(path, [])).depth_median_px == 0
    noisy_scenario = load_scenario(path, ["camera.noise=d435"])
    assert config_from_scenario(noisy_scenario).depth_median_px == 5
    fixed = load_scenario(path, ["camera.noise=d435", "perception.depth_median_px=3"])
    assert config_from_scenario(fixed).depth_median_px == 3


def test_a_median_size_opencv_lacks_is_refused_by_name():
    with pytest.raises(ConfigError, match="depth_median_px"):
        check_segmenter_config(segmenter_config(depth_median_px=4))


def test_the_table_plane_is_moved_back_onto_z_0():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.3, 0.3, (4000, 2)) + [0.6, 0.0]
    tilt = np.radians(0.3)
    z = 0.004 + np.tan(tilt) * (xy[:, 0] - 0.6) + rng.normal(0.0, 0.001, len(xy))
    bags = np.column_stack([rng.uniform(0.5, 0.6, (500, 2)), np.full(500, 0.04)])
    points = np.vstack([np.column_stack([xy, z]), bags])
    X = table_correction(points, 0.03, 0.004, 500, 0.0005)
    assert X is not None
    moved = points @ X[:3, :3].T + X[:3, 3]
    assert np.abs(moved[: len(xy), 2]).mean() < 1.2e-3  # the noise, no tilt or lift left
    assert moved[len(xy) :, 2].mean() == pytest.approx(0.036, abs=1.5e-3)
    flat = np.column_stack([xy, np.zeros(len(xy))])
    assert table_correction(flat, 0.03, 0.004, 500, 0.0005) is None


def test_heights_under_a_miscalibrated_camera_pose_are_taken_from_the_table():
    rgb, depth = two_rectangles(step=True)
    err = np.eye(4)
    err[:3, :3] = RollPitchYaw(np.radians([0.3, -0.3, 0.0])).ToRotationMatrix().matrix()
    err[:3, 3] = [0.002, -0.002, 0.004]
    X_believed = X_WC_down().GetAsMatrix4() @ err
    for band, tol in ((0.03, 1.5e-3), (0.0, None)):
        cfg = segmenter_config(table_fit_band=band)
        X_WC = corrected_camera_pose(depth, X_believed, CAMERA, cfg)
        seg = segment_rgbd(rgb, depth, X_WC, cfg, CAMERA, "red")
        low = min(seg.regions, key=lambda r: r.points[:, 2].mean())
        if tol is not None:
            assert low.points[:, 2].mean() == pytest.approx(0.04, abs=tol)
        else:
            assert abs(low.points[:, 2].mean() - 0.04) > 2e-3  # the 4 mm lift, uncorrected
