"""Geometry in the table plane (xy): 3x3 homogeneous transforms, rotated rectangles, point-set
thinning and comparison, and footprints on the TableGrid.

Frames: W world (z up, table top z = 0); a 2-D pose X_WO (3x3) maps the xy of a frame O into
W: p_W = R(yaw) p_O + t.
"""

import math

import numpy as np

from pile_retrieval.systems.table_grid import TableGrid

# ---------------------------------------------------------------------------------------------
# 2-D transforms


def rot2(yaw: float) -> np.ndarray:
    """2x2 rotation by yaw (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def h2(yaw: float, t) -> np.ndarray:
    """3x3 homogeneous 2D transform: rotation by yaw, then translation t."""
    X = np.eye(3)
    X[:2, :2] = rot2(yaw)
    X[:2, 2] = t
    return X


def apply_xy(X: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Applies a 3x3 homogeneous 2D transform to (N, 2) points."""
    return xy @ X[:2, :2].T + X[:2, 2]


def to4(X3: np.ndarray) -> np.ndarray:
    """The 4x4 rigid transform of a 3x3 xy-yaw transform (z unchanged)."""
    T4 = np.eye(4)
    T4[:2, :2] = X3[:2, :2]
    T4[:2, 3] = X3[:2, 2]
    return T4


def yaw_of(T4: np.ndarray) -> np.ndarray | None:
    """The 3x3 xy-yaw transform nearest a 4x4 rigid transform, or None if it flips z."""
    if T4[2, 2] < 0.5:
        return None
    yaw = math.atan2(T4[1, 0] - T4[0, 1], T4[0, 0] + T4[1, 1])
    return h2(yaw, T4[:2, 3])


# ---------------------------------------------------------------------------------------------
# Rotated rectangles: centre (cx, cy), `length` along the direction yaw from W's +x, `width`
# across it.


def rectangle_corners(
    cx: float, cy: float, length: float, width: float, yaw: float = 0.0
) -> np.ndarray:
    """(4, 2) corners in W, counter-clockwise from (+length/2, +width/2) of the rectangle's
    own frame."""
    hl, hw = length / 2, width / 2
    uv = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s], [s, c]])  # rectangle (u, v) -> W (x, y)
    return uv @ R.T + [cx, cy]


def in_rotated_rectangle(
    xy: np.ndarray, cx: float, cy: float, length: float, width: float, yaw: float = 0.0
) -> np.ndarray:
    """(N,) bool: whether each of the (N, 2+) points' xy lies inside the rectangle (borders
    included)."""
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy = xy[:, 0] - cx, xy[:, 1] - cy
    u, v = dx * c + dy * s, -dx * s + dy * c
    return (np.abs(u) <= length / 2) & (np.abs(v) <= width / 2)


def convex_polygons_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons (K, 2) (e.g. rectangle_corners) overlap with a positive
    area: no edge normal of either separates them (separating axes)."""
    for poly in (a, b):
        for i in range(len(poly)):
            edge = poly[(i + 1) % len(poly)] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


def rectangle_grid(size_xy, spacing: float) -> np.ndarray:
    """(N, 2) cell centres of a grid of about `spacing` over a rectangle of size_xy centred at
    the origin (round(L / spacing) x round(W / spacing) equal cells, at least one each way)."""
    L, W = size_xy
    nx, ny = max(int(round(L / spacing)), 1), max(int(round(W / spacing)), 1)
    gx = (np.arange(nx) + 0.5) * (L / nx) - 0.5 * L
    gy = (np.arange(ny) + 0.5) * (W / ny) - 0.5 * W
    gx, gy = np.meshgrid(gx, gy)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def rectangle_points(
    cx: float,
    cy: float,
    length: float,
    width: float,
    yaw: float = 0.0,
    z: float = 0.04,
    step: float = 0.002,
) -> np.ndarray:
    """(N, 3) points in W on a flat rectangle (a bag's top face for synthetic scenes), every
    `step` along and across it, at height z."""
    u = np.arange(-length / 2, length / 2 - 1e-9, step) + step / 2
    v = np.arange(-width / 2, width / 2 - 1e-9, step) + step / 2
    U, V = np.meshgrid(u, v)
    c, s = np.cos(yaw), np.sin(yaw)
    x = cx + U * c - V * s
    y = cy + U * s + V * c
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, float(z))], axis=1)


# ---------------------------------------------------------------------------------------------
# Point sets and footprints


def downsample_xy(xy: np.ndarray, spacing: float) -> np.ndarray:
    """One point (the first) per `spacing` cell: a voxel-grid thinning in the plane."""
    if len(xy) == 0:
        return xy
    cell = np.floor(xy / spacing).astype(np.int64)
    _, idx = np.unique(cell, axis=0, return_index=True)
    return xy[np.sort(idx)]


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance: the mean of the two directed mean nearest-neighbour
    distances between point sets a and b (same units as the points)."""
    from scipy.spatial import cKDTree

    if len(a) == 0 or len(b) == 0:
        return float("inf")
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return 0.5 * (float(da.mean()) + float(db.mean()))


def footprint_on_grid(outline_xy: np.ndarray, grid: TableGrid) -> np.ndarray:
    """Bool image on the TableGrid: the pixels whose centres lie inside the closed outline."""
    import cv2

    img = np.zeros(grid.shape, np.uint8)
    if len(outline_xy) < 3:
        return img.astype(bool)
    shift = 4
    ji = np.stack(
        [
            (outline_xy[:, 0] - grid.x0) / grid.resolution - 0.5,
            (outline_xy[:, 1] - grid.y0) / grid.resolution - 0.5,
        ],
        axis=1,
    )
    pts = np.round(ji * (1 << shift)).astype(np.int32)
    cv2.fillPoly(img, [pts.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=shift)
    return img.astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool images."""
    u = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / u) if u else 0.0
