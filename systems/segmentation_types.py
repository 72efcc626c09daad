"""The segmentation's plain data types: a Region of the camera image and the Segmentation of
one frame (regions, target, on-top graph, the camera's view), which registration, grasping and
the planners read; importing them pulls in no segmenter.

Frames: W world, C camera (Drake's convention: +z along the optical axis, +x right, +y down).
"""

from dataclasses import dataclass, field

import numpy as np

from pile_retrieval.systems.segmenter_config import ADJ_REGION_DIST_TH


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
    color_name: str | None = None
    # (N, 2) int (row, col) pixel of each point in `points` (same order).
    pixels: np.ndarray | None = None
    # (M, 2) int (row, col) pixel of each point in `boundary` (same order).
    boundary_pixels: np.ndarray | None = None

    @property
    def area(self) -> int:
        """Surface area as REGIONWITHMAXAREA uses it: the number of points."""
        return len(self.points)

    @property
    def pixel_count(self) -> int:
        """Number of pixels of the mask (valid depth or not)."""
        return int(self.mask.sum())

    @property
    def cut_by_image_border(self) -> bool:
        """The region reaches the edge of the image: its object may go on out of view."""
        if self.pixels is None or not len(self.pixels):
            return False
        return bool(on_image_edge(self.pixels, self.mask.shape).any())


def on_image_edge(pixels: np.ndarray, shape) -> np.ndarray:
    """Whether each (row, col) pixel lies on the outermost rows or columns of an image of
    `shape` (H, W[, ...])."""
    h, w = shape[:2]
    rows, cols = pixels[:, 0], pixels[:, 1]
    return (rows <= 0) | (cols <= 0) | (rows >= h - 1) | (cols >= w - 1)


@dataclass
class TargetEvidence:
    """How the target's region was found (systems.shape_target): by its color, its shape or
    both, and whether the two disagreed."""

    # "color" (the palette alone), "shape" (the mesh's fit alone), "color+shape" (the fit
    # confirms the palette's region), or "" (not seen).
    found_by: str = ""
    # The palette's target region and the shape's fit lie apart (neither explains the other).
    disagreement: bool = False
    # The best fit's fraction of candidate points explained and its free-space violation
    # (systems.object_pose), None without a fit.
    fitness: float | None = None
    violation: float | None = None
    # Fraction of the palette's target region's points the best fit explains, None without
    # a palette region or a fit.
    color_explained: float | None = None
    # Candidate pieces fitted.
    candidates: int = 0
    # What was decided, in words.
    note: str = ""


@dataclass
class Segmentation:
    """What the segmenter outputs for one frame."""

    regions: list = field(default_factory=list)
    # Index into regions of the target, or None when the target is not seen.
    target_index: int | None = None
    # on_top[i]: indices of the regions adjacent to region i and lying on top of it.
    on_top: dict = field(default_factory=dict)
    # (H, W) int32 image of region indices, -1 for background.
    region_image: np.ndarray | None = None
    # For figures: compared_points[(i, k)] = the points of i and of k that TOPADJACENTREGION
    # compared.
    compared_points: dict = field(default_factory=dict)
    # adjacent[i]: indices of all regions adjacent to region i (on top, below or level).
    adjacent: dict = field(default_factory=dict)
    # (4, 2) the table plane's part in view: the image corners cast onto z = 0 (W, x y), in
    # order around the image, and the camera's position p_WC; None when unknown. Beyond the
    # view nothing is observed, which is not the same as free table (see view_at).
    view_xy: np.ndarray | None = None
    camera_position: np.ndarray | None = None
    # ADJREGIONDISTTH (m) the on-top graph was built with (SegmenterConfig.adj_region_dist_th):
    # registration drops the target's boundary points this close to an occluding region.
    adj_region_dist_th: float = ADJ_REGION_DIST_TH
    # (N, 3) points in W above the table that no region explains (a wall, a box, anything of
    # no palette color; perception.unexplained_points): a firm obstacle to grasps and pushes.
    unexplained: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # How the target was found (by color, shape or both), for an object target; None when
    # shape finding is off.
    target_evidence: TargetEvidence | None = None
    # Wall-clock time of the segmentation and on-top graph, milliseconds.
    elapsed_ms: float = 0.0

    def view_at(self, z: float) -> np.ndarray | None:
        """(4, 2) the part in view of the horizontal plane at height z (W): the camera sees
        less of a bag's top than of the table under it. None when unknown or z is not below
        the camera."""
        if self.view_xy is None or self.camera_position is None:
            return None
        p = np.asarray(self.camera_position, float)
        if z >= p[2]:
            return None
        return p[:2] + (np.asarray(self.view_xy, float) - p[:2]) * ((p[2] - z) / p[2])

    def top_regions(self) -> list:
        """Indices of the regions with nothing on top of them (Alg. 1, line 2)."""
        return [i for i in range(len(self.regions)) if not self.on_top.get(i)]


@dataclass
class FrameCloud:
    """The frame's valid-depth points and the per-pixel lookups the pipeline steps share."""

    # (N, 3) points in W and (N, 2) int (row, col) pixel of each (depth_to_points).
    points: np.ndarray
    pixels: np.ndarray
    # (H * W,) point index of every pixel, -1 without valid depth.
    point_index: np.ndarray
    # (H, W) height z in W of every pixel, NaN without valid depth.
    z: np.ndarray
    # (H * W, 3) RGB of every pixel in [0, 1].
    flat_rgb: np.ndarray
    # Focal length in pixels (the intrinsics are square).
    fx: float

    def xyz(self) -> np.ndarray:
        """(H, W, 3) point in W of every pixel, NaN without valid depth."""
        out = np.full((self.point_index.size, 3), np.nan)
        ok = self.point_index >= 0
        out[ok] = self.points[self.point_index[ok]]
        return out.reshape(*self.z.shape, 3)
