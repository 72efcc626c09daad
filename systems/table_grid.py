"""The fixed top-down grid on the table plane shared by registration footprints and grasping.

Frames: W is the world (z up, table top z = 0). The grid's pixel (row i, col j) covers the
square of side `resolution` whose centre is p_W = (x0 + (j + 0.5) * res, y0 + (i + 0.5) * res).
Rows grow with y, columns with x, so an image drawn with origin="lower" matches the world's
top view.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TableGrid:
    # Lower corner of the grid in W, metres.
    x0: float = 0.20
    y0: float = -0.622
    # Side of one pixel, metres (4 mm: a gripper finger is a few pixels wide).
    resolution: float = 0.004
    # Size in pixels: 0.70 m x 1.24 m covers the pile area (models/world.py) with margin, and
    # the place and the drop bin of the shipped scenarios beside it.
    cols: int = 175
    rows: int = 311

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    def to_pixel(self, p_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns (int arrays) of the pixels holding the points' xy; may be out of
        range, see `inside`."""
        p_W = np.asarray(p_W, dtype=float).reshape(-1, p_W.shape[-1] if np.ndim(p_W) else 1)
        j = np.floor((p_W[:, 0] - self.x0) / self.resolution).astype(np.int64)
        i = np.floor((p_W[:, 1] - self.y0) / self.resolution).astype(np.int64)
        return i, j

    def inside(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return (i >= 0) & (i < self.rows) & (j >= 0) & (j < self.cols)

    def pixel_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y of every pixel centre, each of shape (rows, cols)."""
        x = self.x0 + (np.arange(self.cols) + 0.5) * self.resolution
        y = self.y0 + (np.arange(self.rows) + 0.5) * self.resolution
        return np.meshgrid(x, y)

    def to_world_xy(self, i, j) -> np.ndarray:
        """xy in W of pixel centres (i, j) (floats allowed), shape (N, 2)."""
        i = np.asarray(i, dtype=float)
        j = np.asarray(j, dtype=float)
        return np.stack(
            [self.x0 + (j + 0.5) * self.resolution, self.y0 + (i + 0.5) * self.resolution], axis=-1
        )

    def occupancy(self, p_W: np.ndarray, dilate_px: int = 1) -> np.ndarray:
        """Boolean image: pixels that hold at least one point, closed over `dilate_px` pixels
        to fill the gaps between sparse points."""
        img = np.zeros(self.shape, dtype=bool)
        if len(p_W) == 0:
            return img
        i, j = self.to_pixel(np.asarray(p_W))
        ok = self.inside(i, j)
        img[i[ok], j[ok]] = True
        if dilate_px > 0:
            import cv2

            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1,) * 2)
            img = cv2.morphologyEx(img.astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)
        return img

    def height(self, p_W: np.ndarray) -> np.ndarray:
        """Float image: the highest z of the points in each pixel, 0 where there is none."""
        img = np.zeros(self.shape, dtype=float)
        if len(p_W) == 0:
            return img
        p_W = np.asarray(p_W)
        i, j = self.to_pixel(p_W)
        ok = self.inside(i, j)
        np.maximum.at(img, (i[ok], j[ok]), p_W[ok, 2])
        return img
