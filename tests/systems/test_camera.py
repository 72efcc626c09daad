"""The camera model (systems/camera.py): intrinsics against Drake's CameraInfo, back-projection
of hand-computed pixels, projection back to the same pixels, the look-at pose and the view
polygon."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.sensors import CameraInfo

from pile_retrieval.systems.camera import (
    depth_to_points,
    in_convex_polygon,
    info_intrinsics,
    intrinsics,
    look_at,
    pixels_to_camera,
    project,
    view_polygon_xy,
    world_to_camera,
)
from pile_retrieval.systems.segmentation_types import Segmentation

H, W = 480, 640


def X_WC_down(cam_z=1.0) -> RigidTransform:
    """Camera at (0.6, 0, cam_z) looking straight down: C's x = W's x, C's y = -W's y,
    C's z = -W's z."""
    return RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.6, 0.0, cam_z])


def test_intrinsics_match_drake_camera_info():
    info = CameraInfo(W, H, math.radians(45.0))
    fx, fy, cx, cy = intrinsics(W, H, 45.0)
    assert (fx, fy, cx, cy) == pytest.approx(
        (info.focal_x(), info.focal_y(), info.center_x(), info.center_y())
    )
    # The same numbers, bit for bit, as the CameraInfo built from the field of view in radians.
    for fov in (20.0, 43.0, 45.0, 61.7, 90.0):
        assert intrinsics(W, H, fov) == info_intrinsics(CameraInfo(W, H, math.radians(fov)))


def test_back_projection_of_a_hand_computed_pixel():
    # fx = fy = 240 / tan(22.5 deg) = 579.41125, cx = 319.5, cy = 239.5.
    depth = np.zeros((H, W), np.float32)
    depth[100, 400] = 2.0  # row v = 100, column u = 400
    p_C, pix = depth_to_points(depth, *intrinsics(W, H, 45.0))
    # x = (400 - 319.5) * 2 / 579.41125 = 0.277868, y = (100 - 239.5) * 2 / 579.41125 = -0.481523.
    assert p_C.shape == (1, 3)
    np.testing.assert_allclose(p_C[0], [161 / 579.41125497, -279 / 579.41125497, 2.0], atol=1e-6)
    np.testing.assert_array_equal(pix, [[100, 400]])
    # Into W with the downward camera at z = 1: x_W = 0.6 + x_C, y_W = -y_C, z_W = 1 - z_C.
    p_W, _ = depth_to_points(depth, *intrinsics(W, H, 45.0), X_WC_down())
    np.testing.assert_allclose(
        p_W[0], [0.6 + 161 / 579.41125497, 279 / 579.41125497, -1.0], atol=1e-6
    )
    # The 4x4 matrix form gives the same.
    p_W2, _ = depth_to_points(depth, *intrinsics(W, H, 45.0), X_WC_down().GetAsMatrix4())
    np.testing.assert_allclose(p_W2, p_W)


def test_back_projection_drops_invalid_depth():
    depth = np.full((4, 5), 1.0, np.float32)
    depth[0, 0] = 0.0
    depth[0, 1] = np.nan
    depth[0, 2] = np.inf
    depth[0, 3] = 5.0  # beyond the range
    depth[0, 4] = 0.05  # nearer than the range
    p, pix = depth_to_points(depth, 10.0, 10.0, 2.0, 1.5, depth_range=(0.1, 3.0))
    assert len(p) == 15
    assert not any((r == 0) for r, _ in pix)
    assert np.all(np.isfinite(p))


def test_view_polygon_of_a_camera_looking_straight_down():
    # 1 m above (0.5, 0): the corner rays leave at tan(22.5 deg) vertically and 4/3 of that
    # horizontally; the bag-top plane 0.5 m below the camera is seen half as wide.
    X_WC = RigidTransform(RollPitchYaw(np.pi, 0.0, 0.0), [0.5, 0.0, 1.0])
    poly = view_polygon_xy(X_WC, CameraInfo(640, 480, math.radians(45.0)))
    half = np.tan(np.radians(22.5))
    assert np.allclose(np.sort(np.abs(poly[:, 0] - 0.5)), [4 / 3 * half] * 4, atol=1e-3)
    assert np.allclose(np.abs(poly[:, 1]), half, atol=1e-3)
    assert in_convex_polygon(np.array([[0.5, 0.0], [0.5, 0.5]]), poly).tolist() == [True, False]
    seg = Segmentation(view_xy=poly, camera_position=np.array([0.5, 0.0, 1.0]))
    assert np.allclose(np.abs(seg.view_at(0.5)[:, 1]), half / 2, atol=1e-3)
    assert (
        view_polygon_xy(RigidTransform([0.5, 0.0, 1.0]), CameraInfo(640, 480, math.radians(45.0)))
        is None
    )  # looks up


def test_projection_returns_the_pixels_depth_was_back_projected_from():
    # Known pixels (row, col) at known depths, seen by a tilted camera: back-projected into W
    # and projected again, each lands on its own pixel centre.
    X_WC = look_at([0.2, 0.3, 0.9], [0.6, 0.0, 0.0])
    K = intrinsics(W, H, 45.0)
    depth = np.zeros((H, W), np.float32)
    pixels = [(0, 0), (100, 400), (239, 319), (479, 639), (300, 17)]
    for i, (r, c) in enumerate(pixels):
        depth[r, c] = 0.5 + 0.25 * i
    p_W, pix = depth_to_points(depth, *K, X_WC)
    np.testing.assert_array_equal(pix, sorted(pixels))
    uv = project(p_W, X_WC, *K)
    np.testing.assert_allclose(uv, pix[:, ::-1], atol=1e-9)  # (u, v) = (col, row)
    # Through C: the depth comes back as z_C, and pixels_to_camera inverts the projection.
    p_C = world_to_camera(p_W, X_WC)
    np.testing.assert_allclose(p_C[:, 2], depth[pix[:, 0], pix[:, 1]], atol=1e-9)
    np.testing.assert_allclose(pixels_to_camera(uv[:, 0], uv[:, 1], p_C[:, 2], *K), p_C, atol=1e-12)


def test_projection_drops_points_behind_the_camera():
    K = intrinsics(W, H, 45.0)
    uv = project(np.array([[0.6, 0.0, 0.0], [0.6, 0.0, 2.0]]), X_WC_down(), *K)
    np.testing.assert_allclose(uv, [[319.5, 239.5]])
    assert project(np.zeros((0, 3)), X_WC_down(), *K).shape == (0, 2)


def test_look_at_points_the_optical_axis_at_the_target_with_world_x_at_the_image_top():
    p, target = np.array([0.6, 0.0, 0.95]), np.array([0.6, 0.0, 0.0])
    R = look_at(p, target).rotation().matrix()
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)  # +z_C down at the table
    np.testing.assert_allclose(R[:, 1], [-1, 0, 0], atol=1e-12)  # image up (-y_C) = +x_W
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)  # right-handed
    # The target projects to the principal point; a point farther along +x_W to the image top.
    X_WC = look_at(p, target)
    uv = project(np.array([target, target + [0.1, 0, 0]]), X_WC, *intrinsics(W, H, 45.0))
    np.testing.assert_allclose(uv[0], [319.5, 239.5], atol=1e-9)
    assert uv[1, 1] < 239.5 and abs(uv[1, 0] - 319.5) < 1e-9
    # A tripod camera with up_W = +z_W: the image top is up, the axis still through the target.
    X = look_at([0.0, -0.6, 0.42], [0.0, 0.0, 0.06], up_W=(0.0, 0.0, 1.0))
    R = X.rotation().matrix()
    assert R[2, 1] < 0 and abs(R[2, 0]) < 1e-12  # -y_C has a +z_W part, x_C is level
    d = np.array([0.0, 0.6, -0.36])
    np.testing.assert_allclose(R[:, 2], d / np.linalg.norm(d), atol=1e-12)
