"""An object target found by its shape (systems.shape_target through segment_rgbd and the
Rgb2dSegmenter): synthetic frames of the shipped mug's mesh z-buffered into a depth image."""

from pathlib import Path

import cv2
import numpy as np
from helpers import CAM_Z, CAMERA, GRAY, RED, H, W, X_WC_down, segment
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from pile_retrieval.systems.camera import info_intrinsics, project
from pile_retrieval.systems.object_pose import object_model
from pile_retrieval.systems.perception import Rgb2dSegmenter
from pile_retrieval.systems.segmenter_config import ColorSpec, SegmenterConfig, ShapeTargetConfig

MUG = str(Path(__file__).resolve().parents[2] / "models" / "objects" / "mug_b.obj")
GREEN = (25, 178, 50)
BROWN = (120, 80, 40)  # near neither palette color


def config(mug_rgb=GRAY, mesh=MUG) -> SegmenterConfig:
    """A red bag's and a mug's palette entries (the mug's color mug_rgb, 0-255), the mug's mesh
    for shape finding ("" turns it off)."""
    return SegmenterConfig(
        colors=[
            ColorSpec("red", [0.8, 0.1, 0.1]),
            ColorSpec("mug", [v / 255 for v in mug_rgb], object_extent=0.15),
        ],
        target_shape=ShapeTargetConfig(mesh=mesh),
    )


def table():
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:] = GRAY
    return rgb, np.full((H, W), CAM_Z, np.float32)


def draw_mug(rgb, depth, xy, yaw_deg, color):
    """The mug upright at xy (W) turned by yaw_deg, z-buffered into depth and painted color;
    returns its (H, W) silhouette."""
    m = object_model(MUG)
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    P = m.dense @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [xy[0], xy[1], 0.0]
    X_WC = X_WC_down().GetAsMatrix4()
    uv = np.round(project(P, X_WC, *info_intrinsics(CAMERA.info))).astype(int)
    z_C = CAM_Z - P[:, 2]  # the camera looks straight down from CAM_Z
    zbuf = np.full((H, W), np.inf, np.float32)
    np.minimum.at(zbuf, (uv[:, 1], uv[:, 0]), z_C.astype(np.float32))
    hole = ~np.isfinite(zbuf)
    filled = cv2.erode(np.where(hole, 1e3, zbuf).astype(np.float32), np.ones((3, 3), np.uint8))
    zbuf = np.where(hole & (filled < 1e3), filled, zbuf)
    sil = np.isfinite(zbuf) & (zbuf < depth)
    depth[sil] = zbuf[sil]
    rgb[sil] = color
    return sil


def draw_box(rgb, depth, rows, cols, height, color):
    rgb[rows[0] : rows[1], cols[0] : cols[1]] = color
    depth[rows[0] : rows[1], cols[0] : cols[1]] = CAM_Z - height


def iou(a, b) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_a_mug_of_the_tables_color_is_found_by_its_shape_and_not_without_it():
    rgb, depth = table()
    true = draw_mug(rgb, depth, (0.60, 0.05), 30.0, GRAY)
    draw_box(rgb, depth, (300, 350), (150, 250), 0.04, RED)  # a red bag beside it
    seg = segment(rgb, depth, config(), target="mug")
    assert seg.target_index is not None
    mug = seg.regions[seg.target_index]
    assert mug.color_name == "mug" and iou(mug.mask, true) > 0.8
    assert (seg.region_image == seg.target_index).sum() == mug.pixel_count  # its label
    ev = seg.target_evidence
    assert ev.found_by == "shape" and not ev.disagreement and ev.fitness > 0.9
    assert [r.color_name for r in seg.regions if r.id != mug.id] == ["red"]
    # the palette alone does not see it: a grey segment reaching the table is background
    seg = segment(rgb, depth, config(mesh=""), target="mug")
    assert seg.target_index is None and seg.target_evidence is None


def test_no_mug_is_looked_for_by_shape_where_it_is_excluded():
    rgb, depth = table()
    true = draw_mug(rgb, depth, (0.60, 0.05), 30.0, GRAY)
    cfg = config()
    cfg.target_shape.exclude_xy = [[0.5, -0.05, 0.7, 0.15]]  # a box around it
    seg = segment(rgb, depth, cfg, target="mug")
    ev = seg.target_evidence  # no piece fitted: what the palette sees of it stands alone
    assert ev.candidates == 0 and "shape" not in ev.found_by
    cfg.target_shape.exclude_xy = [[0.8, -0.05, 0.9, 0.15]]  # a box elsewhere
    seg = segment(rgb, depth, cfg, target="mug")
    assert "shape" in seg.target_evidence.found_by and seg.target_evidence.candidates == 1
    assert iou(seg.regions[seg.target_index].mask, true) > 0.8


def test_a_bag_of_no_palette_color_is_not_the_mug_nor_a_bag():
    rgb, depth = table()
    draw_box(rgb, depth, (200, 250), (250, 330), 0.04, BROWN)  # 8.7 x 14 cm, 4 cm
    draw_box(rgb, depth, (300, 350), (150, 250), 0.04, RED)
    seg = segment(rgb, depth, config(), target="mug")
    assert seg.target_index is None
    ev = seg.target_evidence
    assert ev.found_by == "" and ev.candidates == 1 and ev.fitness < 0.7
    assert [r.color_name for r in seg.regions] == ["red"]  # no region to remove
    assert len(seg.unexplained) > 0.9 * 50 * 80  # a firm obstacle instead


def test_the_palettes_region_and_the_shapes_fit_agree_or_disagree():
    rgb, depth = table()
    true = draw_mug(rgb, depth, (0.60, 0.05), -60.0, GREEN)
    seg = segment(rgb, depth, config(GREEN), target="mug")
    ev = seg.target_evidence
    assert ev.found_by == "color+shape" and not ev.disagreement and ev.color_explained > 0.9
    assert iou(seg.regions[seg.target_index].mask, true) > 0.8
    # a flat slab of the mug's color elsewhere, the mug itself grey: the fit is taken
    rgb, depth = table()
    true = draw_mug(rgb, depth, (0.60, 0.05), -60.0, GRAY)
    draw_box(rgb, depth, (330, 380), (150, 250), 0.03, GREEN)
    seg = segment(rgb, depth, config(GREEN), target="mug")
    ev = seg.target_evidence
    assert ev.found_by == "shape" and ev.disagreement and ev.color_explained < 0.1
    assert iou(seg.regions[seg.target_index].mask, true) > 0.8
    assert not (seg.region_image[330:380, 150:250] >= 0).any()  # the slab: no region now


def test_the_segmenter_system_outputs_the_shape_found_target():
    rgb, depth = table()
    true = draw_mug(rgb, depth, (0.58, -0.04), 0.0, GRAY)
    system = Rgb2dSegmenter(config(), CAMERA, "mug")
    context = system.CreateDefaultContext()
    color, d = ImageRgba8U(W, H), ImageDepth32F(W, H)
    color.mutable_data[:, :, :3], color.mutable_data[:, :, 3] = rgb, 255
    d.mutable_data[:, :, 0] = depth
    system.GetInputPort("color_image").FixValue(context, color)
    system.GetInputPort("depth_image").FixValue(context, d)
    system.GetInputPort("X_WC").FixValue(context, X_WC_down())
    seg = system.GetOutputPort("segmentation").Eval(context)
    # a piece of its rim may match the palette's grey; the fit makes the region the whole mug
    assert seg.target_evidence.found_by in ("shape", "color+shape")
    assert iou(seg.regions[seg.target_index].mask, true) > 0.8
