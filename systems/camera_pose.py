"""The camera pose the robot's systems use: the calibrated pose X_WC it believes, corrected from
the table it sees (corrected_camera_pose), and the system that gives it to every consumer of
the depth image (CameraPoseCorrector): the segmenter, the object pose estimator, task grasping,
the task planner and the recorder read one corrected pose, computed once per image.

A camera pose off by a calibration error tilts and lifts the table, and every height with it.
The table's plane is fitted to the measured points near z = 0 and the pose corrected so that
the table lies at z = 0: X_WC' = X_WW' X_WC.

Frames: W world (table top z = 0), C camera (Drake's convention: +z along the optical axis),
W' the world as the uncorrected pose places the table."""

from typing import cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from pile_retrieval.systems.camera import (
    CameraModel,
    as_matrix,
    depth_to_points,
    info_intrinsics,
    valid_depth_mask,
)
from pile_retrieval.systems.image_filters import fill_depth_holes, median_depth, table_correction
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.segmenter_config import SegmenterConfig


def condition_depth(depth: np.ndarray, valid: np.ndarray, cfg: SegmenterConfig) -> tuple:
    """(depth, with_depth) for the image steps: holes within cfg.depth_fill_px of a valid
    pixel filled from the nearest one (fill_depth_holes), then the median over
    cfg.depth_median_px (median_depth; -1, the camera's choice, is none here:
    config_from_scenario resolves it); with_depth: valid or filled. The ideal camera's
    images come back as they are."""
    depth, filled = fill_depth_holes(depth, valid, cfg.depth_fill_px)
    with_depth = valid | filled
    return median_depth(depth, with_depth, max(cfg.depth_median_px, 0)), with_depth


def table_fitted_pose(
    depth: np.ndarray, measured: np.ndarray, X_WC, camera: CameraModel, cfg: SegmenterConfig
) -> np.ndarray:
    """X_WC (4x4) with the table seen at z = 0: the table plane fitted to the measured points
    of `depth` (conditioned) within cfg.table_fit_band of z = 0 (table_correction, every 4th
    row and column). Unchanged with table_fit_band 0, when the table lies within
    cfg.table_fit_min_offset of z = 0 already or is not seen (fewer than
    table_fit_min_points points)."""
    X = as_matrix(X_WC)
    if cfg.table_fit_band <= 0:
        return X
    fx, fy, cx, cy = info_intrinsics(camera.info)
    sub = np.where(measured, depth, np.float32(np.nan))[::4, ::4]
    # Pixel (r, c) of the subsampled image is pixel (4 r, 4 c) of the full one.
    p_C, _ = depth_to_points(sub, fx / 4, fy / 4, cx / 4, cy / 4)
    p_W = p_C @ X[:3, :3].T + X[:3, 3]
    X_WW = table_correction(
        p_W,
        cfg.table_fit_band,
        cfg.table_fit_tol,
        cfg.table_fit_min_points,
        cfg.table_fit_min_offset,
    )
    return X if X_WW is None else X_WW @ X


def corrected_camera_pose(
    depth: np.ndarray, X_WC, camera: CameraModel, cfg: SegmenterConfig
) -> np.ndarray:
    """The pose of one raw depth image (metres, (H, W) or (H, W, 1)): its valid pixels
    conditioned as the segmenter conditions them (condition_depth), then table_fitted_pose.
    X_WC as a 4x4 matrix, unchanged when the image has no valid pixel."""
    depth = np.asarray(depth, np.float32)
    if depth.ndim == 3:
        depth = depth[:, :, 0]
    measured = valid_depth_mask(depth, camera.depth_range)
    if not measured.any():
        return as_matrix(X_WC)
    conditioned, _ = condition_depth(depth, measured, cfg)
    return table_fitted_pose(conditioned, measured, X_WC, camera, cfg)


class CameraPoseCorrector(LeafSystem):
    """The robot's camera pose, corrected from the table in the current depth image.

    Input ports: "depth_image" (ImageDepth32F, metres), "X_WC" (abstract RigidTransform: the
    calibrated pose the robot believes). Output port: "X_WC" (abstract RigidTransform: the
    pose corrected_camera_pose gives). Computed when a consumer evaluates it and cached until
    an input changes, so one depth image is fitted once whatever reads it.

    Constructor: the camera whose images arrive (CameraModel) and the segmenter config whose
    table_fit_* and depth conditioning fields it uses."""

    def __init__(self, camera: CameraModel, config: SegmenterConfig):
        super().__init__()
        self.set_name("camera_pose")
        self._camera, self._config = camera, config
        w, h = camera.info.width(), camera.info.height()
        self._depth = self.DeclareAbstractInputPort(
            name="depth_image", model_value=AbstractValue.Make(ImageDepth32F(w, h))
        )
        self._X_WC = self.DeclareAbstractInputPort(
            name="X_WC", model_value=AbstractValue.Make(RigidTransform())
        )
        self.DeclareAbstractOutputPort(
            name="X_WC",
            alloc=lambda: AbstractValue.Make(RigidTransform()),
            calc=weak(self._calc),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    def _calc(self, context, output):
        depth = np.asarray(cast(ImageDepth32F, self._depth.Eval(context)).data)
        X_WC = cast(RigidTransform, self._X_WC.Eval(context))
        output.set_value(
            RigidTransform(corrected_camera_pose(depth, X_WC, self._camera, self._config))
        )
