"""What PileRetrieval-v0 observes, as plain arrays: the camera's RGB and depth, the
segmentation's label image and the target estimate's mask, and the Gymnasium spaces they lie
in. Pure functions on numpy arrays (the env reads the episode's ports and passes them here).

Frames: W world, C camera (Drake's convention). Pixel (u, v) = (column, row).
"""

import cv2
import gymnasium as gym
import numpy as np

from pile_retrieval.systems.camera import project

# Labels: a region's index in the segmentation, -1 for the background.
BACKGROUND = -1


def observation_space(height: int, width: int, far: float) -> gym.spaces.Dict:
    """The Dict space of an observation of an image `height` x `width`: rgb (H, W, 3) uint8,
    depth (H, W, 1) float32 in metres (0 nearer than the sensor's range, `far`, its far end,
    beyond it), labels (H, W) int32 (the region's index, -1 for the background), target_mask
    (H, W) uint8 (1 where the target estimate T_e covers the image)."""
    i32 = np.iinfo(np.int32)
    return gym.spaces.Dict(
        {
            "rgb": gym.spaces.Box(0, 255, (height, width, 3), np.uint8),
            "depth": gym.spaces.Box(0.0, float(far), (height, width, 1), np.float32),
            "labels": gym.spaces.Box(BACKGROUND, i32.max, (height, width), np.int32),
            "target_mask": gym.spaces.Box(0, 1, (height, width), np.uint8),
        }
    )


def estimate_mask(points_W: np.ndarray, outline_W: np.ndarray, X_WC, K: tuple, shape) -> np.ndarray:
    """(H, W) uint8: 1 inside the image of T_e, the target's estimated whole shape: the
    polygon of its outline (W, (M, 3)) projected by the camera X_WC with intrinsics
    K = (fx, fy, cx, cy), or, without an outline, the convex hull of its points' projections;
    zeros without either (no estimate)."""
    out = np.zeros(shape[:2], np.uint8)
    outline = np.asarray(outline_W, float).reshape(-1, 3)
    points = np.asarray(points_W, float).reshape(-1, 3)
    if len(outline) >= 3:
        uv = project(outline, X_WC, *K)
    elif len(points) >= 3:
        uv = project(points, X_WC, *K)
        if len(uv) >= 3:
            uv = cv2.convexHull(uv.astype(np.float32)).reshape(-1, 2)
    else:
        return out
    if len(uv) >= 3:
        cv2.fillPoly(out, [np.round(uv).astype(np.int32)], 1)
    return out


def observation(
    rgba: np.ndarray, depth: np.ndarray, region_image, mask: np.ndarray, far: float
) -> dict:
    """An observation of new arrays (a caller may keep and change them): rgb of the RGBA
    image, depth (H, W, 1) float32 with what lies beyond the sensor's range (inf, or past
    `far`) at `far` and no reading (NaN) at 0, labels of the region image (all background
    when there is none) and the target mask."""
    h, w = rgba.shape[:2]
    labels = (
        np.full((h, w), BACKGROUND, np.int32)
        if region_image is None
        else np.array(region_image, np.int32).reshape(h, w)
    )
    return {
        "rgb": np.array(rgba[:, :, :3], np.uint8),
        "depth": np.nan_to_num(
            np.minimum(np.array(depth, np.float32), np.float32(far)), nan=0.0
        ).reshape(h, w, 1),
        "labels": labels,
        "target_mask": np.array(mask, np.uint8),
    }
