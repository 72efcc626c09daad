"""Perception: depth to point cloud, RGB2D segmentation and TOPADJACENTREGION
(paper 000, Section V and Algorithm 2).

The data types here are what every later stage reads (registration, grasping, planner).
Frames: W world, C camera (Drake's convention: +z along the optical axis, +x right, +y down).
"""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class Region:
    """One segment of the image, ideally one bag."""
    # Index of this region in Segmentation.regions.
    id: int
    # (H, W) bool pixel mask in the camera image.
    mask: np.ndarray
    # (N, 3) points of the region in W.
    points: np.ndarray
    # (M, 3) boundary points B(r) in W.
    boundary: np.ndarray
    # Mean RGB in [0, 1].
    mean_rgb: np.ndarray
    # Name of the scenario color it matched (a bag's name shares it), or None.
    color_name: Optional[str] = None

    @property
    def area(self) -> int:
        """Surface area as REGIONWITHMAXAREA uses it: the number of points."""
        return len(self.points)


@dataclass
class Segmentation:
    """What the segmenter outputs for one frame."""
    regions: list = field(default_factory=list)
    # Index into regions of the target, or None when the target is not seen.
    target_index: Optional[int] = None
    # on_top[i]: indices of the regions adjacent to region i and lying on top of it.
    on_top: dict = field(default_factory=dict)
    # (H, W) int32 image of region indices, -1 for background.
    region_image: Optional[np.ndarray] = None
    # For figures: on_top_points[(i, k)] = the points of i and of k that TOPADJACENTREGION compared.
    compared_points: dict = field(default_factory=dict)
