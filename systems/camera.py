"""The pinhole camera model, once for the whole house: intrinsics of Drake's CameraInfo, the
RGB-D camera a perception system reads (CameraModel: CameraInfo and depth range), poses
(look-at, as 4x4 matrices), projection of points in W to pixels, back-projection of a depth
image to points (thesis 001, Eq. 2.2), and the table plane's part in view.

Frames: W world, C camera (Drake's convention: +z along the optical axis, +x right, +y down).
Pixel (u, v) = (column, row), pixel centres at integer coordinates.
"""

import math
from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo


def info_intrinsics(info: CameraInfo) -> tuple:
    """(fx, fy, cx, cy) of a CameraInfo."""
    return info.focal_x(), info.focal_y(), info.center_x(), info.center_y()


def intrinsics(width: int, height: int, fov_y_deg: float) -> tuple:
    """(fx, fy, cx, cy) of Drake's CameraInfo(width, height, fov_y): square pixels, principal
    point at the image centre (pixel centres at integer coordinates)."""
    return info_intrinsics(CameraInfo(width, height, math.radians(fov_y_deg)))


@dataclass(frozen=True)
class CameraModel:
    """The RGB-D camera as a perception system reads its images."""

    # Image size (pixels), focal lengths and principal point: Drake's CameraInfo.
    info: CameraInfo
    # (near, far) depth the sensor reports validly, metres; outside it (and 0, NaN, inf) a
    # pixel has no point.
    depth_range: tuple[float, float] = (0.10, 3.0)

    @property
    def width(self) -> int:
        return self.info.width()

    @property
    def height(self) -> int:
        return self.info.height()


def as_matrix(X) -> np.ndarray:
    """4x4 homogeneous matrix of a RigidTransform or a 4x4 array."""
    if isinstance(X, RigidTransform):
        return X.GetAsMatrix4()
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4):
        raise ValueError(f"X_WC must be a RigidTransform or a 4x4 matrix, got shape {X.shape}")
    return X


def look_at(p_WC, target_W, up_W=(1.0, 0.0, 0.0)) -> RigidTransform:
    """X_WC of a camera at p_WC looking at target_W: +z_C along the view direction, image 'up'
    (-y_C) as close as possible to up_W (by default world +x: the far side of the table at the
    image top); when the view runs within about 8 degrees of up_W, world +y (or +z) instead."""
    p = np.asarray(p_WC, float)
    z = np.asarray(target_W, float) - p
    z /= np.linalg.norm(z)
    up = np.asarray(up_W, float)
    if abs(up @ z) > 0.99:
        up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.99 else np.array([0.0, 0.0, 1.0])
    y = -(up - (up @ z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), p)


def world_to_camera(p_W: np.ndarray, X_WC) -> np.ndarray:
    """(N, 3) p_C of points p_W (N, 3), in their own float type (float32 stays float32)."""
    p_W = np.asarray(p_W)
    X_CW = np.linalg.inv(as_matrix(X_WC))
    return p_W @ X_CW[:3, :3].T.astype(p_W.dtype) + X_CW[:3, 3].astype(p_W.dtype)


def pixel_coordinates(p_C: np.ndarray, fx, fy, cx, cy) -> np.ndarray:
    """(N, 2) image (u, v) of points p_C (N, 3) in front of the camera (z_C > 0), unrounded."""
    return np.column_stack([fx * p_C[:, 0] / p_C[:, 2] + cx, fy * p_C[:, 1] / p_C[:, 2] + cy])


def project(p_W: np.ndarray, X_WC, fx, fy, cx, cy) -> np.ndarray:
    """(N', 2) image (u, v) of points p_W (N, 3); points behind the camera are dropped."""
    p_C = world_to_camera(np.asarray(p_W, float).reshape(-1, 3), X_WC)
    return pixel_coordinates(p_C[p_C[:, 2] > 1e-6], fx, fy, cx, cy)


def pixels_to_camera(u: np.ndarray, v: np.ndarray, z: np.ndarray, fx, fy, cx, cy) -> np.ndarray:
    """(N, 3) p_C = z K^-1 [u, v, 1]^T of pixels (u, v) (N,) at depth z (N,) along the optical
    axis (Eq. 2.2)."""
    return np.column_stack([(u - cx) * z / fx, (v - cy) * z / fy, z])


def valid_depth_mask(depth: np.ndarray, depth_range) -> np.ndarray:
    """True where the depth is finite and strictly inside depth_range (0, NaN, inf dropped)."""
    d = np.asarray(depth, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (d > max(depth_range[0], 0.0)) & (d < depth_range[1])


def depth_to_points(
    depth: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    X_WC=None,
    depth_range=(0.0, np.inf),
) -> tuple:
    """Back-projects a depth image (metres, z along the optical axis) into 3D (Eq. 2.2):
    p_C = z K^-1 [u, v, 1]^T, then p_W = X_WC p_C when X_WC is given.

    Returns (points (N, 3) float64, pixels (N, 2) int (row, col)) for the valid pixels only, in
    row-major pixel order."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[:, :, 0]
    if d.ndim != 2:
        raise ValueError(f"depth image must be (H, W) or (H, W, 1), got shape {d.shape}")
    valid = valid_depth_mask(d, depth_range)
    rows, cols = np.nonzero(valid)
    p_C = pixels_to_camera(cols, rows, d[rows, cols].astype(np.float64), fx, fy, cx, cy)
    if X_WC is None:
        return p_C, np.stack([rows, cols], axis=1)
    # p_W = R_WC p_C + p_WC, written out per axis: an (N, 3) @ (3, 3) product goes through
    # multithreaded BLAS, whose threads stall when other processes hold the cores.
    X = as_matrix(X_WC)
    x, y, z = p_C[:, 0], p_C[:, 1], p_C[:, 2]
    p = np.empty((len(z), 3))
    for i in range(3):
        p[:, i] = X[i, 0] * x + X[i, 1] * y + X[i, 2] * z + X[i, 3]
    return p, np.stack([rows, cols], axis=1)


def view_polygon_xy(X_WC, info: CameraInfo, z: float = 0.0) -> np.ndarray | None:
    """(4, 2) xy where the rays through the image's corner pixels meet the plane at height z
    (W), in order around the image; None when a corner's ray does not reach the plane."""
    fx, fy, cx, cy = info_intrinsics(info)
    width, height = info.width(), info.height()
    X = as_matrix(X_WC)
    corners = np.array(
        [[-0.5, -0.5], [width - 0.5, -0.5], [width - 0.5, height - 0.5], [-0.5, height - 0.5]]
    )
    rays_C = np.c_[(corners[:, 0] - cx) / fx, (corners[:, 1] - cy) / fy, np.ones(4)]
    rays_W = rays_C @ X[:3, :3].T
    p = X[:3, 3]
    if np.any(rays_W[:, 2] >= -1e-9):
        return None
    s = (z - p[2]) / rays_W[:, 2]
    return p[:2] + s[:, None] * rays_W[:, :2]


def in_convex_polygon(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Whether each point of xy (..., 2) lies inside the convex polygon poly (K, 2), vertices
    in order (either turn)."""
    e = np.roll(poly, -1, axis=0) - poly
    d = xy[..., None, :] - poly
    cross = e[:, 0] * d[..., 1] - e[:, 1] * d[..., 0]
    return np.all(cross >= 0, axis=-1) | np.all(cross <= 0, axis=-1)
