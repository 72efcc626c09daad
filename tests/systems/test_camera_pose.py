"""The camera pose the robot's systems read (systems.camera_pose): corrected from the table the
depth image shows, one correction for every consumer."""

import numpy as np
import pytest
from helpers import CAMERA, X_WC_down, segmenter_config, two_rectangles
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.sensors import ImageDepth32F

from pile_retrieval.systems.camera import as_matrix, depth_to_points, info_intrinsics
from pile_retrieval.systems.camera_pose import CameraPoseCorrector, corrected_camera_pose


def _miscalibrated() -> np.ndarray:
    """The believed pose: the true X_WC_down off by 0.3 deg of roll and pitch and 4 mm of lift."""
    err = np.eye(4)
    err[:3, :3] = RollPitchYaw(np.radians([0.3, -0.3, 0.0])).ToRotationMatrix().matrix()
    err[:3, 3] = [0.002, -0.002, 0.004]
    return X_WC_down().GetAsMatrix4() @ err


def _table_z(depth, X_WC) -> np.ndarray:
    """Heights in W of the table's pixels (depth 1 m) seen from X_WC."""
    fx, fy, cx, cy = info_intrinsics(CAMERA.info)
    table = np.where(depth == depth.max(), depth, np.float32(np.nan))
    p_W, _ = depth_to_points(table, fx, fy, cx, cy, X_WC, CAMERA.depth_range)
    return p_W[:, 2]


def test_the_table_is_brought_back_to_z_0():
    _, depth = two_rectangles()
    X_believed = _miscalibrated()
    before = _table_z(depth, X_believed)
    assert np.abs(before).max() > 4e-3  # tilted and lifted by the error
    X = corrected_camera_pose(depth, X_believed, CAMERA, segmenter_config())
    assert np.abs(_table_z(depth, X)).max() < 5e-4


def test_a_calibrated_pose_is_left_as_it_is_and_the_correction_is_idempotent():
    _, depth = two_rectangles()
    cfg = segmenter_config()
    X_true = X_WC_down().GetAsMatrix4()
    np.testing.assert_array_equal(corrected_camera_pose(depth, X_true, CAMERA, cfg), X_true)
    once = corrected_camera_pose(depth, _miscalibrated(), CAMERA, cfg)
    np.testing.assert_array_equal(corrected_camera_pose(depth, once, CAMERA, cfg), once)


def test_no_band_no_table_or_no_depth_leaves_the_pose():
    _, depth = two_rectangles()
    X = _miscalibrated()
    off = segmenter_config(table_fit_band=0.0)
    np.testing.assert_array_equal(corrected_camera_pose(depth, X, CAMERA, off), X)
    holes = np.zeros_like(depth)
    np.testing.assert_array_equal(corrected_camera_pose(holes, X, CAMERA, segmenter_config()), X)
    # Only the two rectangles, no table: fewer than table_fit_min_points near z = 0.
    bags_only = np.where(depth < depth.max(), depth, np.float32(0.0))
    np.testing.assert_array_equal(
        corrected_camera_pose(bags_only, X, CAMERA, segmenter_config()), X
    )


def test_the_system_outputs_the_corrected_pose():
    _, depth = two_rectangles()
    cfg = segmenter_config()
    system = CameraPoseCorrector(CAMERA, cfg)
    assert system.get_name() == "camera_pose"
    context = system.CreateDefaultContext()
    image = ImageDepth32F(CAMERA.info.width(), CAMERA.info.height())
    image.mutable_data[:, :, 0] = depth
    system.GetInputPort("depth_image").FixValue(context, image)
    system.GetInputPort("X_WC").FixValue(context, RigidTransform(_miscalibrated()))
    out = system.GetOutputPort("X_WC").Eval(context)
    np.testing.assert_allclose(
        out.GetAsMatrix4(), corrected_camera_pose(depth, _miscalibrated(), CAMERA, cfg)
    )
    assert not out.IsNearlyEqualTo(RigidTransform(_miscalibrated()), 1e-4)
    assert as_matrix(out)[2, 3] == pytest.approx(X_WC_down().translation()[2], abs=1e-3)
