"""A shape prior on the on-top graph: a bag is a box of bounded size, so a region seen shorter
or narrower than the largest bag may go on under what hides it, but by no more than that bag.
Its footprint in the table plane (the minimum-area rectangle of its points, cv2.minAreaRect) is
grown up to the bag along each short side, towards the neighbour it borders; a region lies on
another only where its footprint (the convex hull of its points) overlaps the other's grown one
by some area: a higher neighbour that not even the largest bag under it would reach under lies
beside it.

Pure functions on numpy arrays: (N, 2) xy points in the table plane (W, metres), (M, 2) convex
polygons counterclockwise or clockwise as OpenCV gives them.
"""

from __future__ import annotations

import cv2
import numpy as np


def footprint_hull(xy: np.ndarray) -> np.ndarray:
    """(M, 2) convex hull of xy points (cv2.convexHull); empty for fewer than 3 points."""
    xy = np.asarray(xy, np.float32).reshape(-1, 2)
    if len(xy) < 3:
        return np.zeros((0, 2))
    return cv2.convexHull(xy).reshape(-1, 2).astype(float)


def completed_rectangle(xy: np.ndarray, toward: np.ndarray, size) -> np.ndarray:
    """(4, 2) corners of the minimum-area rectangle of xy points, each side shorter than the
    bag (size: length, width, m; the longer side is held to the length) grown to it on the
    side of `toward` (a point, the neighbour it goes on under), the far side kept. Empty for
    fewer than 3 points."""
    xy = np.asarray(xy, np.float32).reshape(-1, 2)
    if len(xy) < 3:
        return np.zeros((0, 2))
    (cx, cy), (w, h), angle = cv2.minAreaRect(xy)
    corners = cv2.boxPoints(((cx, cy), (w, h), angle)).astype(float)
    c = np.array([cx, cy], float)
    # The rectangle's two axes from its corners (boxPoints: consecutive corners share a side).
    e = [corners[1] - corners[0], corners[2] - corners[1]]
    sizes = [float(np.linalg.norm(v)) for v in e]
    axes = [v / s if s > 0 else np.zeros(2) for v, s in zip(e, sizes)]
    long_i = int(sizes[1] > sizes[0])
    need = {long_i: float(size[0]), 1 - long_i: float(size[1])}
    d = np.asarray(toward, float) - c
    half = np.array(sizes) / 2
    for i in (0, 1):
        grow = need[i] - sizes[i]
        if grow <= 0:
            continue
        sign = 1.0 if float(d @ axes[i]) >= 0 else -1.0
        c = c + sign * axes[i] * grow / 2
        half[i] = need[i] / 2
    return np.array(
        [
            c + sx * half[0] * axes[0] + sy * half[1] * axes[1]
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
    )


def overlap_area(a: np.ndarray, b: np.ndarray) -> float:
    """Area (m^2) of the intersection of two convex polygons (cv2.intersectConvexConvex); 0 when
    either is empty."""
    if len(a) < 3 or len(b) < 3:
        return 0.0
    area, _ = cv2.intersectConvexConvex(
        np.asarray(a, np.float32).reshape(-1, 1, 2), np.asarray(b, np.float32).reshape(-1, 1, 2)
    )
    return max(float(area), 0.0)


def reaches_under(
    upper_xy: np.ndarray,
    lower_xy: np.ndarray,
    toward: np.ndarray,
    size,
    min_area: float,
) -> bool:
    """Whether the lower region's footprint grown up to the bag `size` (completed_rectangle,
    towards `toward`, the upper region's points it borders) overlaps the upper region's
    footprint (its convex hull) by at least min_area (m^2): what a bag lying on another must
    cover of it."""
    return (
        overlap_area(footprint_hull(upper_xy), completed_rectangle(lower_xy, toward, size))
        >= min_area
    )
