"""Image filters of the segmenter (paper 000, Section V): the Felzenszwalb-Huttenlocher graph
segmentation of the color image, the conditioning of a real sensor's depth (holes filled from
their nearest valid pixel, a median filter), the depth band-pass to the workspace, its
Laplacian-of-Gaussian edges, the steep (side-face) pixels, and the label-image helpers (boundary
pixels, nearest seed). Each works on whole images at once (numpy, OpenCV)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from pile_retrieval.systems.camera import as_matrix


def felzenszwalb(
    rgb: np.ndarray, sigma: float, k: float, min_size: int, downscale: int = 1
) -> np.ndarray:
    """(H, W) int32 segment labels 0..S-1 of the Felzenszwalb-Huttenlocher graph segmentation
    (OpenCV ximgproc), optionally computed at 1/downscale resolution and upsampled."""
    h, w = rgb.shape[:2]
    seg = cv2.ximgproc.segmentation.createGraphSegmentation(sigma, k, min_size)
    img = np.ascontiguousarray(rgb[:, :, ::-1])  # OpenCV works in BGR; the distance is symmetric.
    if downscale > 1:
        small = cv2.resize(
            img, (max(1, w // downscale), max(1, h // downscale)), interpolation=cv2.INTER_AREA
        )
        labels = seg.processImage(small)
        labels = cv2.resize(labels.astype(np.int32), (w, h), interpolation=cv2.INTER_NEAREST)
    else:
        labels = seg.processImage(img)
    return labels.astype(np.int32)


def fill_depth_holes(depth: np.ndarray, valid: np.ndarray, max_px: float) -> tuple:
    """(depth, filled): every invalid pixel within max_px pixels (Euclidean) of a valid one
    takes the depth of its nearest valid pixel (OpenCV's distance transform with labels), so a
    sensor's holes (no return at an edge, a shadow, a dark or grazing surface) read as the
    surface beside them rather than as a far floor; filled is the (H, W) bool mask of the
    pixels filled. Unchanged without invalid pixels, with max_px <= 0 or without any valid
    pixel."""
    depth = np.asarray(depth, dtype=np.float32)
    holes = ~valid
    if max_px <= 0 or not holes.any() or not valid.any():
        return depth, np.zeros(valid.shape, bool)
    dist, nearest = cv2.distanceTransformWithLabels(
        holes.astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    rows, cols = np.nonzero(valid)
    # With DIST_LABEL_PIXEL each valid (zero) pixel gets its own label 1..Z in row-major order.
    depth_of_label = np.zeros(len(rows) + 1, np.float32)
    depth_of_label[1:] = depth[rows, cols]
    filled = holes & (dist <= max_px)
    out = depth.copy()
    out[filled] = depth_of_label[nearest[filled]]
    return out, filled


def median_depth(depth: np.ndarray, valid: np.ndarray, ksize: int) -> np.ndarray:
    """The depth median-filtered over ksize x ksize pixels (3 or 5: OpenCV's float median) at
    the valid pixels, the others unchanged; invalid pixels enter the median as the nearest
    valid depth where fill_depth_holes reaches them. ksize <= 1: unchanged."""
    depth = np.asarray(depth, dtype=np.float32)
    if ksize <= 1 or not valid.any():
        return depth
    src = np.where(valid, depth, np.float32(0.0))
    if not valid.all():
        src, _ = fill_depth_holes(src, valid, float(max(src.shape)))
    smooth = cv2.medianBlur(np.ascontiguousarray(src, dtype=np.float32), int(ksize))
    return np.where(valid, smooth, depth).astype(np.float32)


def table_correction(
    points_W: np.ndarray,
    band: float,
    tol: float,
    min_points: int,
    min_offset: float = 0.0,
    seed: int = 0,
) -> np.ndarray | None:
    """X_WW' (4x4) that moves the table plane seen in points_W ((N, 3), W) onto z = 0, or None
    when it lies there already (no farther than min_offset from z = 0 within a metre of its
    centre) or cannot be found (fewer than min_points points within `band` of z = 0, or fewer
    inliers). The plane: Open3D's RANSAC
    (segment_plane, inliers within tol, seeded) over the points within band of z = 0, refined
    by least squares z = a x + b y + c over its inliers. The correction turns the plane's
    normal onto +z about the plane's point below the points' centroid, then lowers it to 0."""
    import open3d as o3d

    with np.errstate(invalid="ignore"):
        near = points_W[np.abs(points_W[:, 2]) < band]
    if len(near) < min_points:
        return None
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(near))
    o3d.utility.random.seed(int(seed))
    _, inliers = cloud.segment_plane(tol, 3, 200)
    if len(inliers) < min_points:
        return None
    q = near[np.asarray(inliers)]
    A = np.column_stack([q[:, 0], q[:, 1], np.ones(len(q))])
    a, b, c = np.linalg.lstsq(A, q[:, 2], rcond=None)[0]
    x0, y0 = q[:, 0].mean(), q[:, 1].mean()
    z0 = a * x0 + b * y0 + c
    if abs(z0) + math.hypot(a, b) <= min_offset:
        return None
    n = np.array([-a, -b, 1.0]) / math.sqrt(a * a + b * b + 1.0)
    axis = np.cross(n, [0.0, 0.0, 1.0])
    s, cos = np.linalg.norm(axis), n[2]
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + K + K @ K * ((1 - cos) / s**2) if s > 1e-12 else np.eye(3)
    p0 = np.array([x0, y0, z0])
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = np.array([x0, y0, 0.0]) - R @ p0
    return X


def workspace_depth_band(X_WC, workspace_z, depth_range) -> tuple:
    """(near, far) depth of the workspace slab z in workspace_z (W, metres) seen along the
    optical axis, near no closer than the camera's depth_range allows."""
    X = as_matrix(X_WC)
    cam_z = X[2, 3]
    cos_tilt = max(-X[2, 2], 0.3)  # optical axis (C's +z) against W's -z
    near = max((cam_z - workspace_z[1]) / cos_tilt, depth_range[0])
    far = (cam_z - workspace_z[0]) / cos_tilt
    return near, max(far, near + 1e-3)


def band_pass_depth(depth: np.ndarray, near: float, far: float, valid: np.ndarray) -> np.ndarray:
    """The depth offset and scaled so that [near, far] maps to [0, 1], clipped; invalid pixels are
    set to 1 (as far as the workspace's floor)."""
    out = (np.asarray(depth, dtype=np.float32) - near) / max(far - near, 1e-6)
    out = np.where(valid, out, 1.0)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def log_response(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """Laplacian of Gaussian of a float32 image."""
    ksize = 2 * int(math.ceil(3.0 * sigma_px)) + 1
    blurred = cv2.GaussianBlur(img, (ksize, ksize), sigma_px, borderType=cv2.BORDER_REPLICATE)
    return cv2.Laplacian(blurred, cv2.CV_32F, ksize=3, borderType=cv2.BORDER_REPLICATE)


def log_unit_step_peak(sigma_px: float) -> float:
    """Peak |LoG| response to a unit step, used to express the edge threshold as a depth step."""
    step = np.zeros((9 * int(math.ceil(sigma_px)) + 16, 64), np.float32)
    step[:, 32:] = 1.0
    return float(np.abs(log_response(step, sigma_px)).max())


def depth_edges(band: np.ndarray, sigma_px: float, step: float) -> np.ndarray:
    """(H, W) bool: pixels where the LoG of the band-passed depth responds at least as to half a
    step of height `step` (same units as band)."""
    th = 0.5 * step * log_unit_step_peak(sigma_px)
    return np.abs(log_response(band, sigma_px)) > th


def side_pixels(
    z_W: np.ndarray, depth: np.ndarray, fx: float, min_slope: float, min_height: float
) -> np.ndarray:
    """(H, W) bool: pixels on steep surfaces (the side faces of bags seen obliquely): the slope
    |grad z_W| over the pixel's footprint (depth / fx) exceeds min_slope, above min_height.
    z_W is NaN where there is no valid depth."""
    z = np.where(np.isfinite(z_W), z_W, 0.0).astype(np.float32)
    gx = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
    gy = cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
    footprint = np.where(np.isfinite(z_W), depth, 1.0) / fx
    with np.errstate(invalid="ignore"):
        return (np.hypot(gx, gy) > min_slope * footprint) & (z_W > min_height)


def label_boundary(labels: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of a label >= 0 with a 4-neighbour of another label (or the image
    border): the mask minus its erosion, for all labels at once."""
    p = np.pad(labels, 1, mode="constant", constant_values=-2)
    c = p[1:-1, 1:-1]
    diff = (c != p[:-2, 1:-1]) | (c != p[2:, 1:-1]) | (c != p[1:-1, :-2]) | (c != p[1:-1, 2:])
    return diff & (labels >= 0)


def nearest_seed(seeds: np.ndarray) -> tuple:
    """(distance in pixels, label) of the nearest seed pixel of every pixel of an (H, W) image
    of seed labels (-1: not a seed): a distance transform of the non-seed pixels."""
    nonseed = (seeds < 0).astype(np.uint8)
    dist, nearest = cv2.distanceTransformWithLabels(
        nonseed, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    rows, cols = np.nonzero(nonseed == 0)
    # With DIST_LABEL_PIXEL each zero pixel gets its own label 1..Z in row-major order.
    label_of_zero = np.zeros(len(rows) + 1, np.int32)
    label_of_zero[1:] = seeds[rows, cols]
    return dist, label_of_zero[np.clip(nearest, 0, len(rows))]  # type: ignore[index]
