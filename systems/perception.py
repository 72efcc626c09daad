"""Perception: depth to point cloud, RGB2D segmentation and TOPADJACENTREGION
(paper 000, Section V and Algorithm 2).

The data types here are what every later stage reads (registration, grasping, planner).
Frames: W world, C camera (Drake's convention: +z along the optical axis, +x right, +y down).

Pipeline of one frame (`segment_rgbd`, one function per step in brackets):
  1. back-project the depth image into W (thesis 001, Eq. 2.2), invalid depth dropped
     (`back_project`); steps 2-4 then run on the bounding box of the pixels above the table
     (`region_of_interest`);
  2. Felzenszwalb-Huttenlocher graph segmentation of the color image (OpenCV ximgproc);
  3. each segment is classified foreground (one of the scenario's bag colors) or background by
     its mean RGB (and by its mean height above the table) (2-3: `classify_segments`);
  4. depth refinement (`refine_by_depth`): the depth image is band-passed to the workspace (offset and scaled to
     [0, 1]), Laplacian-of-Gaussian edges are detected on it, and the foreground of each color is
     split into connected components across those edges; fragments smaller than
     `min_region_pixels` are merged into the nearest large component of the same color, or
     dropped. Steep pixels (side faces of bags, often unlit and of no matching color) are kept
     out of the split and then join the region they hang from (`grow_side_faces`). A region
     longer than one bag can be is split again at lower thresholds (`split_oversized`);
  5. a Region per component (mask, points, boundary points B(r), mean color, color name);
     neighbours of one color split only by a crease are merged again, and so are all regions of
     a color that only one bag has (one bag seen in pieces around an occluder);
  6. the on-top graph by TOPADJACENTREGION (Alg. 2) for every region (5-6:
     `regions_and_graph`), and the target region (`target_region`).
Everything is vectorised over pixels / points (numpy, OpenCV, scipy cKDTree). Hand-written here
(no library does it): the side-face growth, the fragment merging and Alg. 2 itself.
"""

import copy
import math
import time
from dataclasses import dataclass, field
from typing import Optional

import cv2
import numpy as np
from scipy.spatial import cKDTree

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from pile_retrieval.systems import checks
from pile_retrieval.systems.lifetime import weak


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
    # (N, 2) int (row, col) pixel of each point in `points` (same order).
    pixels: Optional[np.ndarray] = None
    # (M, 2) int (row, col) pixel of each point in `boundary` (same order).
    boundary_pixels: Optional[np.ndarray] = None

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
class Segmentation:
    """What the segmenter outputs for one frame."""
    regions: list = field(default_factory=list)
    # Index into regions of the target, or None when the target is not seen.
    target_index: Optional[int] = None
    # on_top[i]: indices of the regions adjacent to region i and lying on top of it.
    on_top: dict = field(default_factory=dict)
    # (H, W) int32 image of region indices, -1 for background.
    region_image: Optional[np.ndarray] = None
    # For figures: compared_points[(i, k)] = the points of i and of k that TOPADJACENTREGION
    # compared.
    compared_points: dict = field(default_factory=dict)
    # adjacent[i]: indices of all regions adjacent to region i (on top, below or level).
    adjacent: dict = field(default_factory=dict)
    # (4, 2) the table plane's part in view: the image corners cast onto z = 0 (W, x y), in
    # order around the image, and the camera's position p_WC; None when unknown. Beyond the
    # view nothing is observed, which is not the same as free table (see view_at).
    view_xy: Optional[np.ndarray] = None
    camera_position: Optional[np.ndarray] = None
    # Wall-clock time of the segmentation and on-top graph, milliseconds.
    elapsed_ms: float = 0.0

    def view_at(self, z: float) -> Optional[np.ndarray]:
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


# ---------------------------------------------------------------------------------------------
# Configuration.


@dataclass
class ColorSpec:
    # Name of the color; the name of the (first) bag of the scenario that has it.
    name: str = ""
    # Nominal RGB in [0, 1] (the bag's diffuse color in the scenario).
    rgb: list[float] = field(default_factory=lambda: [0.5, 0.5, 0.5])
    # > 0: the color of a rigid household object whose largest extent this is (m); its regions
    # are pieces of it wherever their union fits in that extent (its rim, its inside, a handle
    # cut off by a bag), and one region is made of them.
    object_extent: float = 0.0


@dataclass
class SegmenterConfig:
    # The colors of the objects of interest (foreground); everything else is background.
    colors: list[ColorSpec] = field(default_factory=list)
    # Name (in `colors`) of the target's color, or "" when there is no target.
    target_color: str = ""
    # Camera image size (pixels) and vertical field of view (degrees): the intrinsics.
    width: int = 640
    height: int = 480
    fov_y_deg: float = 45.0
    # Depth the sensor reports validly, metres; outside it (and 0, NaN, inf) a pixel has no point.
    depth_range: list[float] = field(default_factory=lambda: [0.10, 3.0])
    # Heights in W (metres) of the workspace: the depth band-pass maps this slab to [0, 1].
    workspace_z: list[float] = field(default_factory=lambda: [-0.02, 0.40])
    # Felzenszwalb-Huttenlocher: Gaussian pre-smoothing sigma (px), scale k, minimum segment
    # size (px, at the processed resolution), and the image downscale factor before it (1 = none).
    fh_sigma: float = 0.5
    fh_k: float = 300.0
    fh_min_size: int = 50
    fh_downscale: int = 1
    # Laplacian of Gaussian on the band-passed depth: Gaussian sigma (px) and the smallest depth
    # step (metres) that counts as an object boundary.
    log_sigma_px: float = 1.5
    depth_step_min: float = 0.012
    # Color match: largest distance between a segment's mean RGB and a palette color (see
    # `color_distance`), and the weight of the brightness term in that distance.
    color_max_dist: float = 0.30
    color_brightness_weight: float = 0.25
    # A foreground segment's mean height above the table (z in W, metres) must exceed this;
    # negative disables the check.
    min_height: float = 0.006
    # Steps 2-4 run on the bounding box of the pixels above min_height plus this margin (px);
    # negative: on the whole image.
    roi_margin_px: int = 24
    # Components smaller than this (pixels) are merged into the nearest large component of the
    # same color they are connected to (through that color), if within `merge_max_px` pixels of
    # it, or dropped. The connection is the real test; the distance only bounds it (a sliver
    # of a bag that hinge seams cut off lies tens of pixels from the rest).
    min_region_pixels: int = 150
    merge_max_px: float = 80.0
    # Regions with fewer valid 3D points than this are dropped.
    min_region_points: int = 50
    # TOPADJACENTREGION (paper 000, Table I): boundary points of two regions closer than
    # ADJREGIONDISTTH make them adjacent; points of a region within REGIONINSIDEDISTTH of its
    # close boundary points are the ones whose centroid heights are compared.
    adj_region_dist_th: float = 0.015
    region_inside_dist_th: float = 0.02
    # Adjacent regions also touch in the image: some boundary pixels of the two lie within this
    # many pixels (0 disables). A bag lying on another occludes it along a border the two share;
    # two bags whose borders are close only in the table plane (one high on a third bag beside
    # the other, the third between them in the image) are not on one another.
    adj_max_gap_px: float = 2.0
    # r lies on top of r_i when its compared centroid is higher by more than this (metres). The
    # paper compares with 0; a margin of a quarter of a bag's thickness (4 cm) keeps two level or
    # tilted neighbours from being ordered by small height differences.
    on_top_min_dz: float = 0.010
    # Side faces: pixels steeper than this slope (dz per horizontal metre; 0 disables) above
    # min_height join, whatever their color, the region they hang from (see grow_side_faces):
    # largest depth step between neighbouring pixels on a face (m) and widest face (px).
    side_min_slope: float = 1.5
    side_max_step: float = 0.025
    side_max_px: int = 16
    # Widest steep part of a bag (px) reached from a region of its own color (tilted cells).
    tilted_max_px: int = 80
    # Adjacent regions of the same color whose border points are level within this (metres) are
    # merged again (a crease of a bent bag or a groove, not a bag on a bag); 0 disables.
    crease_merge_max_dz: float = 0.012
    # Pieces of one bag seen on both sides of an occluder are merged: regions of one color that
    # a third region lies on, level within piece_max_dz (m), whose union fits within a bag of
    # bag_max_size (length, width, m: the largest bag the robot expects; config_from_scenario
    # raises it to the scenario's largest bag). False disables.
    merge_pieces: bool = True
    piece_max_dz: float = 0.02
    bag_max_size: list[float] = field(default_factory=lambda: [0.20, 0.11])
    # The thickest bag the robot expects (m; raised like bag_max_size). A bag's region is its
    # top, no longer than bag_max_size[0], and the side faces seen beyond its ends, no wider
    # than its thickness: a region longer than the two together, or wider in the table plane
    # than the diagonal of the widest bag's cross-section, holds two bags or more. It is split
    # again by the depth edges at halved thresholds, else at the necks of its outline
    # (split_oversized; two bags of one color touching level where one tilts onto the other
    # leave a gap in the edge band), and level neighbours of one color whose union would be
    # that large are not merged. 0 disables.
    bag_max_thickness: float = 0.05
    # Distance used by CLOSEBPOINTS / REGIONPOINTS: "xyz" (3D, as in the paper) or "xy" (in the
    # table plane). Seen from above, the border of a bag lying on another is a depth step as high
    # as the bag is thick (here 3-5 cm, more than ADJREGIONDISTTH), so in 3D the two boundaries are
    # never "close"; in the table plane they are. The paper's thin, soft bags drape to the one below.
    adjacency_metric: str = "xy"


def colors_from_scenario(scenario) -> tuple:
    """(colors, target_color) for a Scenario: the palette of its bags' colors, one ColorSpec per
    distinct color named by the first bag (in scenario order) that has it (the target's color
    by the target's name), then one per household object (its spec's color, its model's
    largest extent). How many bags share a color is not part of it: a robot knows the colors
    a pile may hold, not how many of each it holds."""
    colors: list = []
    seen: set = set()
    target_rgb = (tuple(round(c, 6) for c in scenario.item_color(scenario.target))
                  if scenario.target else None)
    items = [(b.name, b.color, 0.0) for b in scenario.bags]
    for o in scenario.objects:
        spec = scenario.object_spec(o.name)
        items.append((o.name, spec.color, object_extent(spec)))
    for name, color, extent in items:
        key = tuple(round(c, 6) for c in color)
        if key in seen:
            continue
        seen.add(key)
        colors.append(ColorSpec(name=scenario.target if key == target_rgb else name,
                                rgb=list(color), object_extent=float(extent)))
    return colors, (scenario.target if scenario.target else "")


def object_extent(spec) -> float:
    """Largest extent of a household object (models/household.ObjectSpec): the diagonal of
    its mesh's bounds, m."""
    from pile_retrieval.models.meshes import read_mesh
    V, _ = read_mesh(spec.mesh)
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def config_from_scenario(scenario, **overrides) -> SegmenterConfig:
    """The segmenter's config of a Scenario: its `perception` field, with the palette of the
    bags' colors (unless the scenario gives one), the target's color, the camera's
    intrinsics, and bag_max_size / bag_max_thickness raised, where a bag of the scenario is
    larger, to fit it (a region of a bag the pile may hold is not split as two bags);
    overrides (field=value) on top."""
    cfg = copy.deepcopy(scenario.perception)
    length, width, thickness = scenario.largest_bag()
    cfg.bag_max_size = [max(cfg.bag_max_size[0], length), max(cfg.bag_max_size[1], width)]
    if cfg.bag_max_thickness > 0:  # 0: the size test is off
        cfg.bag_max_thickness = max(cfg.bag_max_thickness, thickness)
    colors, target = colors_from_scenario(scenario)
    if not cfg.colors:
        cfg.colors, cfg.target_color = colors, target
    elif target:  # a palette given: the target's color is the entry nearest its bag's color
        rgb = np.asarray(scenario.item_color(scenario.target), float)
        cfg.target_color = min(cfg.colors, key=lambda c: np.linalg.norm(np.subtract(c.rgb, rgb))).name
    cam = scenario.camera
    cfg.width, cfg.height, cfg.fov_y_deg = cam.width, cam.height, cam.fov_y_deg
    cfg.depth_range = list(cam.depth_range)
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            raise ValueError(f"SegmenterConfig has no field '{k}'")
        setattr(cfg, k, v)
    return cfg


ADJACENCY_METRICS = ("xy", "xyz")


def check_segmenter_config(cfg: SegmenterConfig) -> None:
    """Raises systems.checks.ConfigError naming the first bad field."""
    checks.choice(cfg, "adjacency_metric", ADJACENCY_METRICS)
    checks.require(cfg.width > 0 and cfg.height > 0, "width", (cfg.width, cfg.height),
                   "a positive image size")
    checks.length(cfg, "depth_range", 2)
    checks.length(cfg, "workspace_z", 2)
    checks.length(cfg, "bag_max_size", 2)
    checks.require(all(v > 0 for v in cfg.bag_max_size), "bag_max_size", cfg.bag_max_size,
                   "a positive length and width, m")
    checks.at_least(cfg, ("fh_sigma", "fh_k", "log_sigma_px", "color_max_dist",
                          "adj_region_dist_th", "region_inside_dist_th"), 0.0, strict=True)
    checks.at_least(cfg, ("depth_step_min", "color_brightness_weight", "merge_max_px",
                          "on_top_min_dz", "side_min_slope", "side_max_step", "adj_max_gap_px",
                          "crease_merge_max_dz", "bag_max_thickness"), 0.0)
    for name in ("fh_min_size", "fh_downscale", "min_region_pixels", "min_region_points",
                 "side_max_px", "tilted_max_px"):
        checks.require(getattr(cfg, name) >= (1 if name == "fh_downscale" else 0), name,
                       getattr(cfg, name), "a non-negative integer (fh_downscale >= 1)")
    names = [c.name for c in cfg.colors]
    for i, c in enumerate(cfg.colors):
        checks.require(len(c.rgb) == 3 and all(0.0 <= v <= 1.0 for v in c.rgb),
                       f"colors[{i}].rgb", c.rgb, "3 numbers in [0, 1]")
        checks.require(bool(c.name) and c.name not in names[:i], f"colors[{i}].name", c.name,
                       "a name given once")
    if cfg.target_color and names:
        checks.require(cfg.target_color in names, "target_color", cfg.target_color,
                       ", ".join(names))


# ---------------------------------------------------------------------------------------------
# Geometry.


def intrinsics(width: int, height: int, fov_y_deg: float) -> tuple:
    """(fx, fy, cx, cy) of Drake's CameraInfo(width, height, fov_y): square pixels, principal
    point at the image centre (pixel centres at integer coordinates)."""
    fy = 0.5 * height / math.tan(0.5 * math.radians(fov_y_deg))
    return fy, fy, 0.5 * width - 0.5, 0.5 * height - 0.5


def view_polygon_xy(X_WC, width: int, height: int, fov_y_deg: float,
                    z: float = 0.0) -> Optional[np.ndarray]:
    """(4, 2) xy where the rays through the image's corner pixels meet the plane at height z
    (W), in order around the image; None when a corner's ray does not reach the plane."""
    fx, fy, cx, cy = intrinsics(width, height, fov_y_deg)
    X = as_matrix(X_WC)
    corners = np.array([[-0.5, -0.5], [width - 0.5, -0.5], [width - 0.5, height - 0.5],
                        [-0.5, height - 0.5]])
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


def as_matrix(X) -> np.ndarray:
    """4x4 homogeneous matrix of a RigidTransform or a 4x4 array."""
    if isinstance(X, RigidTransform):
        return X.GetAsMatrix4()
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4):
        raise ValueError(f"X_WC must be a RigidTransform or a 4x4 matrix, got shape {X.shape}")
    return X


def valid_depth_mask(depth: np.ndarray, depth_range) -> np.ndarray:
    """True where the depth is finite and strictly inside depth_range (0, NaN, inf dropped)."""
    d = np.asarray(depth, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (d > max(depth_range[0], 0.0)) & (d < depth_range[1])


def depth_to_points(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float, X_WC=None,
                    depth_range=(0.0, np.inf)) -> tuple:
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
    z = d[rows, cols].astype(np.float64)
    x = (cols - cx) * z / fx
    y = (rows - cy) * z / fy
    p = np.empty((len(z), 3))
    if X_WC is None:
        p[:, 0], p[:, 1], p[:, 2] = x, y, z
    else:
        # p_W = R_WC p_C + p_WC, written out per axis: an (N, 3) @ (3, 3) product goes through
        # multithreaded BLAS, whose threads stall when other processes hold the cores.
        X = as_matrix(X_WC)
        for i in range(3):
            p[:, i] = X[i, 0] * x + X[i, 1] * y + X[i, 2] * z + X[i, 3]
    return p, np.stack([rows, cols], axis=1)


# ---------------------------------------------------------------------------------------------
# RGB2D pieces.


def felzenszwalb(rgb: np.ndarray, sigma: float, k: float, min_size: int,
                 downscale: int = 1) -> np.ndarray:
    """(H, W) int32 segment labels 0..S-1 of the Felzenszwalb-Huttenlocher graph segmentation
    (OpenCV ximgproc), optionally computed at 1/downscale resolution and upsampled."""
    h, w = rgb.shape[:2]
    seg = cv2.ximgproc.segmentation.createGraphSegmentation(sigma, k, min_size)
    img = np.ascontiguousarray(rgb[:, :, ::-1])  # OpenCV works in BGR; the distance is symmetric.
    if downscale > 1:
        small = cv2.resize(img, (max(1, w // downscale), max(1, h // downscale)),
                           interpolation=cv2.INTER_AREA)
        labels = seg.processImage(small)
        labels = cv2.resize(labels.astype(np.int32), (w, h), interpolation=cv2.INTER_NEAREST)
    else:
        labels = seg.processImage(img)
    return labels.astype(np.int32)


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


def color_distance(mean_rgb: np.ndarray, palette: np.ndarray, brightness_weight: float) -> np.ndarray:
    """(K, C) distance between K mean colors and C palette colors, tolerant of shading: the chord
    between the unit RGB directions (hue and saturation) plus `brightness_weight` times the
    absolute log ratio of the norms (brightness)."""
    m = np.asarray(mean_rgb, float).reshape(-1, 3)
    p = np.asarray(palette, float).reshape(-1, 3)
    nm = np.linalg.norm(m, axis=1, keepdims=True) + 1e-6
    npal = np.linalg.norm(p, axis=1, keepdims=True) + 1e-6
    chord = np.linalg.norm((m / nm)[:, None, :] - (p / npal)[None, :, :], axis=2)
    bright = np.abs(np.log(nm / npal.T))
    return chord + brightness_weight * bright


def match_colors(mean_rgb: np.ndarray, palette: np.ndarray, max_dist: float,
                 brightness_weight: float) -> np.ndarray:
    """(K,) index of the nearest palette color of each mean color, -1 when none is within max_dist."""
    if len(palette) == 0:
        return np.full(len(mean_rgb), -1, int)
    d = color_distance(mean_rgb, palette, brightness_weight)
    best = np.argmin(d, axis=1)
    best[d[np.arange(len(best)), best] > max_dist] = -1
    return best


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
    dist, nearest = cv2.distanceTransformWithLabels(nonseed, cv2.DIST_L2, 5,
                                                    labelType=cv2.DIST_LABEL_PIXEL)
    rows, cols = np.nonzero(nonseed == 0)
    # With DIST_LABEL_PIXEL each zero pixel gets its own label 1..Z in row-major order.
    label_of_zero = np.zeros(len(rows) + 1, np.int32)
    label_of_zero[1:] = seeds[rows, cols]
    return dist, label_of_zero[np.clip(nearest, 0, len(rows))]


def split_and_merge(color_label: np.ndarray, edges: np.ndarray, n_colors: int,
                    min_pixels: int, merge_max_px: float, exclude=None, rigid=()) -> tuple:
    """Depth refinement and fragment handling. For each color c: connected components
    (4-connected) of (color_label == c) minus the depth edges; components of at least min_pixels
    are regions (and the largest one of a piece of color c of at least min_pixels whose
    components are all smaller); every other pixel of color c (edge band, small fragments) that
    is connected to a region through color c joins the nearest region of that color if within
    merge_max_px, else is dropped; for a color in `rigid` (a rigid object's: its pieces are
    one body wherever they lie) every pixel within merge_max_px joins, connected or not (a
    handle's end beyond a shaded rim). Pixels in `exclude` (H, W bool) connect but are left
    out of every region. Each color is processed in the bounding box of its pixels.

    Returns (an (H, W) int32 image of region indices (-1 background), regions numbered in the
    order of the colors and, within a color, of their first pixel (row-major); (n,) color index
    of each region)."""
    h, w = color_label.shape
    out = np.full((h, w), -1, np.int32)
    next_id = 0
    region_color = []
    present = np.bincount(color_label[color_label >= 0].ravel(), minlength=n_colors) > 0
    for c in range(n_colors):
        if not present[c]:
            continue
        full_mask_c = color_label == c
        rows = np.flatnonzero(full_mask_c.any(axis=1))
        cols = np.flatnonzero(full_mask_c.any(axis=0))
        box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        mask_c = full_mask_c[box]
        core = (mask_c & ~edges[box]).astype(np.uint8)
        ex = None if exclude is None else exclude[box]
        if ex is not None:
            core[ex] = 0
        n, cc, stats, _ = cv2.connectedComponentsWithStats(core, connectivity=4)
        # The same color with the edge band (8-connected): pixels join only a region of their
        # own piece, so an isolated fragment stays out however near.
        n_full, cc_full, full_stats, _ = cv2.connectedComponentsWithStats(
            mask_c.astype(np.uint8), connectivity=8)
        core_area = stats[:, cv2.CC_STAT_AREA].copy()
        core_area[0] = 0
        is_seed = core_area >= min_pixels
        # A piece large enough whose core the edge band cut into small bits (a thin sliver
        # between two steps) keeps its largest bit as the seed.
        full_of_core = np.zeros(n, np.int64)
        full_of_core[cc.ravel()] = cc_full.ravel()
        full_big = full_stats[:, cv2.CC_STAT_AREA] >= min_pixels
        full_big[0] = False
        has_big_core = np.bincount(full_of_core[is_seed], minlength=n_full) > 0
        order = np.lexsort((-core_area, full_of_core))  # by piece, largest core first
        first = order[np.r_[True, np.diff(full_of_core[order]) != 0]]
        rescue = first[full_big[full_of_core[first]] & ~has_big_core[full_of_core[first]]
                       & (core_area[first] > 0)]
        is_seed[rescue] = True
        is_seed[0] = False
        big = np.flatnonzero(is_seed)
        if len(big) == 0:
            continue
        lut = np.full(n, -1, np.int32)
        lut[big] = np.arange(next_id, next_id + len(big), dtype=np.int32)
        seeds = lut[cc]
        dist, assigned = nearest_seed(seeds)
        has_seed = np.bincount(cc_full[seeds >= 0], minlength=n_full) > 0
        joined = has_seed[cc_full] | (c in rigid)
        take = mask_c & joined & (dist <= merge_max_px)
        if ex is not None:
            take &= ~ex
        out[box][take] = assigned[take]
        next_id += len(big)
        region_color += [c] * len(big)
    return out, np.array(region_color, np.int64)


def side_pixels(z_W: np.ndarray, depth: np.ndarray, fx: float, min_slope: float,
                min_height: float) -> np.ndarray:
    """(H, W) bool: pixels on steep surfaces (the side faces of bags seen obliquely): the slope
    |grad z_W| over the pixel's footprint (depth / fx) exceeds min_slope, above min_height.
    z_W is NaN where there is no valid depth."""
    z = np.where(np.isfinite(z_W), z_W, 0.0).astype(np.float32)
    gx = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
    gy = cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
    footprint = np.where(np.isfinite(z_W), depth, 1.0) / fx
    with np.errstate(invalid="ignore"):
        return (np.hypot(gx, gy) > min_slope * footprint) & (z_W > min_height)


def grow_side_faces(region_image: np.ndarray, side: np.ndarray, depth: np.ndarray,
                    max_step: float, iterations: int, pixel_color=None,
                    region_color=None) -> np.ndarray:
    """Side faces join the region they hang from. A side-face pixel without a region takes the
    region of a 4-neighbour that is higher or level (smaller depth, 1 mm tolerance) and no more
    than max_step (metres) nearer: labels flow down a face from its owner's top edge, never up
    from the surface the face stands on, and never across an occlusion jump. Repeated
    `iterations` times (the widest face in pixels); pixels not reached stay background.
    With pixel_color ((H, W) palette index, -1 none) and region_color ((n,) palette index), a
    pixel may also take the region of a neighbour of its own color uphill (a steeply tilted part
    of a bag rising away from the rest of it). Vectorised over the side pixels (flat indices)."""
    h, w = region_image.shape
    out = region_image.ravel().copy()
    d = np.nan_to_num(np.asarray(depth, np.float64).ravel(), nan=np.inf, posinf=np.inf)
    todo = np.flatnonzero(side.ravel() & (out < 0))
    if out.max() < 0:
        return out.reshape(h, w)
    pc = None if pixel_color is None else np.asarray(pixel_color).ravel()
    for _ in range(int(iterations)):
        if todo.size == 0:
            break
        r, c = todo // w, todo % w
        best_label = np.full(todo.size, -1, np.int32)
        best_d = np.full(todo.size, np.inf)
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            inside = (r + dr >= 0) & (r + dr < h) & (c + dc >= 0) & (c + dc < w)
            nb = np.where(inside, todo + dr * w + dc, todo)
            lab, dn = out[nb], d[nb]
            down = dn <= d[todo] + 1e-3
            if pixel_color is not None:
                down |= (lab >= 0) & (region_color[np.maximum(lab, 0)] == pc[todo])
            ok = inside & (lab >= 0) & down & (np.abs(d[todo] - dn) <= max_step)
            better = ok & (dn < best_d)
            best_label[better] = lab[better]
            best_d[better] = dn[better]
        got = best_label >= 0
        if not got.any():
            break
        out[todo[got]] = best_label[got]
        todo = todo[~got]
    return out.reshape(h, w)


# ---------------------------------------------------------------------------------------------
# TOPADJACENTREGION (Alg. 2).


class _RegionTrees:
    """KD-trees of each region's boundary points and boundary pixels, built once per frame."""

    def __init__(self, regions: list, metric: str):
        if metric not in ("xy", "xyz"):
            raise ValueError(f"adjacency_metric must be 'xy' or 'xyz', got {metric!r}")
        self.dims = 2 if metric == "xy" else 3
        self.regions = regions
        self._boundary = {}
        self._pixels = {}
        self.bbox = np.array([
            np.r_[r.boundary[:, :2].min(0), r.boundary[:, :2].max(0)] if len(r.boundary)
            else np.r_[np.inf, np.inf, -np.inf, -np.inf] for r in regions]).reshape(-1, 4)

    def boundary(self, i: int) -> cKDTree:
        if i not in self._boundary:
            self._boundary[i] = cKDTree(self.regions[i].boundary[:, :self.dims])
        return self._boundary[i]

    def boundary_pixels(self, i: int) -> Optional[cKDTree]:
        """KD-tree of region i's boundary pixels, None when the region has none recorded."""
        px = self.regions[i].boundary_pixels
        if px is None or not len(px):
            return None
        if i not in self._pixels:
            self._pixels[i] = cKDTree(px)
        return self._pixels[i]


def _touch_in_image(trees: _RegionTrees, a: int, b: int, max_gap_px: float) -> bool:
    """Whether some boundary pixels of a and b lie within max_gap_px of each other (True when
    either region has no boundary pixels recorded)."""
    ta, tb = trees.boundary_pixels(a), trees.boundary_pixels(b)
    if ta is None or tb is None:
        return True
    return bool(np.isfinite(tb.query(trees.regions[a].boundary_pixels, k=1,
                                     distance_upper_bound=max_gap_px + 1e-9)[0]).any())


def _close_points(trees: _RegionTrees, a: int, b: int, th: float) -> tuple:
    """CLOSEBPOINTS: boundary points of a within th of b's boundary, and of b within th of a's."""
    ra, rb = trees.regions[a], trees.regions[b]
    d = trees.dims
    da, _ = trees.boundary(b).query(ra.boundary[:, :d], k=1, distance_upper_bound=th)
    db, _ = trees.boundary(a).query(rb.boundary[:, :d], k=1, distance_upper_bound=th)
    return ra.boundary[np.isfinite(da)], rb.boundary[np.isfinite(db)]


def _region_points(region: Region, close: np.ndarray, th: float, dims: int) -> np.ndarray:
    """REGIONPOINTS: the points of the region within th of any of the given (boundary) points."""
    if len(close) == 0:
        return np.zeros((0, 3))
    # Only points inside the close points' bounding box grown by th can be within th.
    lo, hi = close[:, :2].min(axis=0) - th, close[:, :2].max(axis=0) + th
    p = region.points
    box = ((p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1]))
    cand = p[box]
    d, _ = cKDTree(close[:, :dims]).query(cand[:, :dims], k=1, distance_upper_bound=th)
    return cand[np.isfinite(d)]


def compare_pair(trees: _RegionTrees, a: int, b: int, cfg: SegmenterConfig):
    """Lines 2-7 of Alg. 2 for regions a and b: None when not adjacent, else
    (z_cent_a, z_cent_b, points_ins_a, points_ins_b)."""
    th = cfg.adj_region_dist_th
    ba, bb = trees.bbox[a], trees.bbox[b]
    if (ba[0] > bb[2] + th or bb[0] > ba[2] + th or ba[1] > bb[3] + th or bb[1] > ba[3] + th):
        return None  # boundaries' bounding boxes farther apart than ADJREGIONDISTTH
    ca, cb = _close_points(trees, a, b, th)
    if len(ca) == 0 or len(cb) == 0:
        return None
    if cfg.adj_max_gap_px > 0 and not _touch_in_image(trees, a, b, cfg.adj_max_gap_px):
        return None
    ins_a = _region_points(trees.regions[a], ca, cfg.region_inside_dist_th, trees.dims)
    ins_b = _region_points(trees.regions[b], cb, cfg.region_inside_dist_th, trees.dims)
    if len(ins_a) == 0 or len(ins_b) == 0:
        return None
    return float(ins_a[:, 2].mean()), float(ins_b[:, 2].mean()), ins_a, ins_b


def top_adjacent_region(regions: list, i: int, cfg: SegmenterConfig,
                        trees: Optional[_RegionTrees] = None) -> tuple:
    """TOPADJACENTREGION(R, r_i) (Alg. 2): indices of the regions adjacent to regions[i] and on top
    of it, and, for figures, {k: (points of i compared, points of k compared)} for every adjacent
    region k (on top or not)."""
    trees = trees or _RegionTrees(regions, cfg.adjacency_metric)
    on_top, compared = [], {}
    if not len(regions[i].boundary):
        return on_top, compared
    for k in range(len(regions)):
        if k == i or not len(regions[k].boundary):
            continue
        res = compare_pair(trees, k, i, cfg)
        if res is None:
            continue
        z_k, z_i, ins_k, ins_i = res
        compared[k] = (ins_i, ins_k)
        if z_k > z_i + cfg.on_top_min_dz:
            on_top.append(k)
    return on_top, compared


def top_adjacency_graph(regions: list, cfg: SegmenterConfig) -> tuple:
    """(on_top, adjacent, compared) for all regions: on_top[i] = regions on top of i (Alg. 2 for
    each i), adjacent[i] = all adjacent regions, compared[(i, k)] = (points of i, points of k)
    that decided the pair. Each unordered pair is compared once."""
    n = len(regions)
    on_top = {i: [] for i in range(n)}
    adjacent = {i: [] for i in range(n)}
    compared = {}
    trees = _RegionTrees(regions, cfg.adjacency_metric)
    for i in range(n):
        if not len(regions[i].boundary):
            continue
        for k in range(i + 1, n):
            if not len(regions[k].boundary):
                continue
            res = compare_pair(trees, i, k, cfg)
            if res is None:
                continue
            z_i, z_k, ins_i, ins_k = res
            adjacent[i].append(k)
            adjacent[k].append(i)
            compared[(i, k)] = (ins_i, ins_k)
            compared[(k, i)] = (ins_k, ins_i)
            if z_k > z_i + cfg.on_top_min_dz:
                on_top[i].append(k)
            elif z_i > z_k + cfg.on_top_min_dz:
                on_top[k].append(i)
    for d in (on_top, adjacent):
        for v in d.values():
            v.sort()
    return on_top, adjacent, compared


# ---------------------------------------------------------------------------------------------
# The whole frame.


def _check_images(rgb: np.ndarray, depth: np.ndarray, cfg: SegmenterConfig) -> None:
    if rgb.ndim != 3 or rgb.shape[2] not in (3, 4):
        raise ValueError(f"color image must be (H, W, 3) or (H, W, 4), got shape {rgb.shape}")
    if rgb.shape[:2] != depth.shape[:2]:
        raise ValueError(f"color image {rgb.shape[1]}x{rgb.shape[0]} and depth image "
                         f"{depth.shape[1]}x{depth.shape[0]} differ in size")
    if (rgb.shape[1], rgb.shape[0]) != (cfg.width, cfg.height):
        raise ValueError(f"images are {rgb.shape[1]}x{rgb.shape[0]} but the segmenter is "
                         f"configured for {cfg.width}x{cfg.height} (SegmenterConfig.width/height)")


def workspace_depth_band(X_WC, cfg: SegmenterConfig) -> tuple:
    """(near, far) depth of the workspace slab z in cfg.workspace_z seen along the optical axis."""
    X = as_matrix(X_WC)
    cam_z = X[2, 3]
    cos_tilt = max(-X[2, 2], 0.3)  # optical axis (C's +z) against W's -z
    near = max((cam_z - cfg.workspace_z[1]) / cos_tilt, cfg.depth_range[0])
    far = (cam_z - cfg.workspace_z[0]) / cos_tilt
    return near, max(far, near + 1e-3)


def build_regions(region_image: np.ndarray, points: np.ndarray, pixels: np.ndarray,
                  point_index: np.ndarray, flat_rgb: np.ndarray, region_color: np.ndarray,
                  cfg: SegmenterConfig) -> tuple:
    """(regions, region_image, kept) from an image of region indices (-1 background, may have gaps in
    the numbering): regions with fewer than cfg.min_region_points valid points or
    cfg.min_region_pixels pixels are dropped and
    the rest renumbered 0..n-1 in order (kept[new] = old index); region_color[old index] is the
    palette index of each.
    Points and boundary points are grouped by region with one sort each."""
    h, w = region_image.shape
    flat = region_image.ravel()
    n_old = int(flat.max()) + 1
    if n_old <= 0:
        return [], np.full((h, w), -1, np.int32), np.zeros(0, np.int64)
    pix_flat = pixels[:, 0] * w + pixels[:, 1]
    pt_label = flat[pix_flat]
    keep = np.bincount(pt_label[pt_label >= 0], minlength=n_old) >= cfg.min_region_points
    keep &= np.bincount(flat[flat >= 0], minlength=n_old) >= cfg.min_region_pixels
    lut = np.full(n_old + 1, -1, np.int32)  # lut[-1] (the last entry) maps background to -1
    lut[np.flatnonzero(keep)] = np.arange(keep.sum(), dtype=np.int32)
    region_image = lut[region_image]
    flat = region_image.ravel()
    n_reg = int(keep.sum())
    pt_label = flat[pix_flat]
    bnd = label_boundary(region_image).ravel() & (point_index >= 0)
    b_idx = point_index[bnd]
    b_label = flat[bnd]

    def groups(labels, idx):
        order = np.argsort(labels, kind="stable")
        cuts = np.searchsorted(labels[order], np.arange(n_reg + 1))
        return [idx[order[cuts[k]:cuts[k + 1]]] for k in range(n_reg)]

    sel = pt_label >= 0
    pts_groups = groups(pt_label[sel], np.flatnonzero(sel))
    bnd_groups = groups(b_label, b_idx)
    fg = np.flatnonzero(flat >= 0)
    pix_count = np.bincount(flat[fg], minlength=n_reg).astype(float)
    reg_rgb = np.stack([np.bincount(flat[fg], flat_rgb[fg, c], n_reg)
                        for c in range(3)], 1) / np.maximum(pix_count, 1)[:, None]
    kept = np.flatnonzero(keep)  # old index of each new region
    reg_color = region_color[kept]
    regions = [Region(id=k, mask=region_image == k, points=points[pts_groups[k]],
                      boundary=points[bnd_groups[k]], mean_rgb=reg_rgb[k],
                      color_name=cfg.colors[reg_color[k]].name, pixels=pixels[pts_groups[k]],
                      boundary_pixels=pixels[bnd_groups[k]])
               for k in range(n_reg)]
    return regions, region_image, kept


def principal_axes(xy: np.ndarray) -> np.ndarray:
    """(2, 2) unit principal axes of points in the table plane, as rows, longest first."""
    return np.linalg.svd(xy - xy.mean(axis=0), full_matrices=False)[2]


def principal_extents(xy: np.ndarray) -> np.ndarray:
    """(2,) extents of points in the table plane along their principal axes, longest first."""
    return np.ptp((xy - xy.mean(axis=0)) @ principal_axes(xy).T, axis=0)


def longest_bag_region(cfg: SegmenterConfig) -> float:
    """Longest extent (m) a region of one bag may have: bag_max_size's length plus
    bag_max_thickness (its side faces seen beyond its ends); inf when disabled."""
    return cfg.bag_max_size[0] + cfg.bag_max_thickness if cfg.bag_max_thickness > 0 else np.inf


def widest_bag_region(cfg: SegmenterConfig) -> float:
    """Widest extent (m) across its length a region of one bag may have in the table plane:
    the diagonal of its cross-section, bag_max_size's width by bag_max_thickness (a bag tilted
    about its length; its points are in W, so its side faces add nothing more); inf when
    disabled."""
    if cfg.bag_max_thickness <= 0:
        return np.inf
    return math.hypot(cfg.bag_max_size[1], cfg.bag_max_thickness)


def neck_seeds(mask: np.ndarray, min_pixels: int, max_radius_px: float) -> Optional[np.ndarray]:
    """Two or more bodies of `mask` (H, W bool) joined by narrow necks: the components of the
    pixels farther than t from the mask's border, for the smallest t (1, 2, ... up to
    max_radius_px) that leaves two or more of min_pixels / 4 pixels or more (what is left
    of a bag's region after its border is eroded by t). Returns an (H, W) int32 seed image
    (-1: no seed; seeds numbered 0..k-1, largest first), or None without such a cut."""
    inner = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    top = float(inner.max())
    for t in np.arange(1.0, min(max_radius_px, top), 1.0):
        k, cc, stats, _ = cv2.connectedComponentsWithStats((inner > t).astype(np.uint8),
                                                           connectivity=4)
        area = stats[1:, cv2.CC_STAT_AREA]
        big = np.flatnonzero(area >= min_pixels / 4) + 1
        if len(big) >= 2:
            lut = np.full(k, -1, np.int32)
            lut[big[np.argsort(-area[big - 1])]] = np.arange(len(big), dtype=np.int32)
            return lut[cc]
    return None


def split_oversized(region_image: np.ndarray, region_color: np.ndarray, cloud: "_Cloud",
                    depth: np.ndarray, X_WC, cfg: SegmenterConfig) -> tuple:
    """Regions longer or wider in the table plane than one bag can be (longest_bag_region,
    widest_bag_region) split across the depth edges found at half, then a quarter of
    depth_step_min within them: the first threshold that cuts the region into two or more
    components of min_region_pixels, each wider than a side face (side_max_px), wins, and
    every pixel of the region joins the nearest component; without such edges, at the necks
    of the region's outline (neck_seeds, up to half the widest bag's width deep). Regions of a
    rigid object's color are left whole (its extent is its own).
    Returns (region image, palette index per region), the new regions numbered after the old
    ones."""
    limit, wide = longest_bag_region(cfg), widest_bag_region(cfg)
    n = int(region_image.max()) + 1
    if not np.isfinite(limit) or n <= 0:
        return region_image, region_color
    h, w = region_image.shape
    lab = region_image.ravel()[cloud.pixels[:, 0] * w + cloud.pixels[:, 1]]
    order = np.argsort(lab, kind="stable")
    cuts = np.searchsorted(lab[order], np.arange(n + 1))
    near, far = workspace_depth_band(X_WC, cfg)
    valid = valid_depth_mask(depth, cfg.depth_range)
    out = region_image.copy()
    colors = list(region_color)
    next_id = n
    pad = int(math.ceil(3 * cfg.log_sigma_px)) + 2

    def split(r, box, m, seeds):
        """Every pixel of region r (m, in box) joins its nearest seed (seeds 0..k-1 in box):
        seed 0 keeps r's number, the others get new ones."""
        nonlocal next_id
        k = int(seeds.max()) + 1
        lut = np.r_[r, np.arange(next_id, next_id + k - 1)].astype(np.int32)
        sub = out[box]
        sub[m] = lut[nearest_seed(seeds)[1][m]]
        next_id += k - 1
        colors.extend([region_color[r]] * (k - 1))

    for r in range(n):
        idx = order[cuts[r]:cuts[r + 1]]
        if cfg.colors[region_color[r]].object_extent > 0 or len(idx) < 2 * cfg.min_region_pixels:
            continue
        ext = principal_extents(cloud.points[idx, :2])
        if ext[0] <= limit and ext[1] <= wide:
            continue
        mask = region_image == r
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        box = (slice(max(rows[0] - pad, 0), min(rows[-1] + pad + 1, h)),
               slice(max(cols[0] - pad, 0), min(cols[-1] + pad + 1, w)))
        band = band_pass_depth(depth[box], near, far, valid[box])
        m = mask[box]
        for frac in (0.5, 0.25):
            edges = depth_edges(band, cfg.log_sigma_px, frac * cfg.depth_step_min / (far - near))
            piece = (m & ~edges).astype(np.uint8)
            k, cc, stats, _ = cv2.connectedComponentsWithStats(piece, connectivity=4)
            # A piece is a bag's when it is wider than a side face (the face cut off its top by
            # the lower threshold is not one): its largest inscribed radius exceeds half of
            # side_max_px.
            inner = cv2.distanceTransform(piece, cv2.DIST_L2, 3)
            radius = np.zeros(k)
            np.maximum.at(radius, cc.ravel(), inner.ravel())
            big = np.flatnonzero((stats[1:, cv2.CC_STAT_AREA] >= cfg.min_region_pixels)
                                 & (radius[1:] > 0.5 * cfg.side_max_px)) + 1
            if len(big) < 2:
                continue
            lut = np.full(k, -1, np.int32)
            lut[big] = np.arange(len(big))
            split(r, box, m, lut[cc])
            break
        else:
            # No depth edge between them (two bags of one color side by side, level where they
            # touch): cut at the necks where their outlines meet, if the region has any.
            seeds = neck_seeds(m, cfg.min_region_pixels, 0.5 * cfg.bag_max_size[1] * cloud.fx
                               / max(float(np.median(depth[box][m])), 1e-3))
            if seeds is not None:
                split(r, box, m, seeds)
    return out, np.array(colors, np.int64)


def pieces_of_one_bag(regions: list, on_top: dict, cfg: SegmenterConfig) -> list:
    """Pairs (i, k) of regions that look like one bag seen in two pieces around an occluder:
    one color, a third region lying on both, level within piece_max_dz, their union no larger
    than bag_max_size (its extents along its principal axes in the table plane)."""
    out = []
    L, W = cfg.bag_max_size
    for i in range(len(regions)):
        for k in range(i + 1, len(regions)):
            a, b = regions[i], regions[k]
            if a.color_name != b.color_name or not set(on_top.get(i, ())) & set(on_top.get(k, ())):
                continue
            if not len(a.points) or not len(b.points):
                continue
            if abs(np.median(a.points[:, 2]) - np.median(b.points[:, 2])) > cfg.piece_max_dz:
                continue
            xy = np.vstack([a.points[:, :2], b.points[:, :2]])
            xy = xy - xy.mean(axis=0)
            _, _, Vt = np.linalg.svd(xy, full_matrices=False)
            ext = np.ptp(xy @ Vt.T, axis=0)
            if ext[0] <= L and ext[1] <= W:
                out.append((i, k))
    return out


def pieces_of_one_object(regions: list, cfg: SegmenterConfig) -> list:
    """Pairs (i, k) of regions of one rigid object's color (ColorSpec.object_extent > 0) whose
    union's points all lie within that extent of each other (its bounding box's diagonal)."""
    extent = {c.name: c.object_extent for c in cfg.colors if c.object_extent > 0}
    out = []
    for i in range(len(regions)):
        for k in range(i + 1, len(regions)):
            a, b = regions[i], regions[k]
            if a.color_name != b.color_name or a.color_name not in extent:
                continue
            if not len(a.points) or not len(b.points):
                continue
            p = np.vstack([a.points, b.points])
            if np.linalg.norm(np.ptp(p, axis=0)) <= extent[a.color_name]:
                out.append((i, k))
    return out


def merge_level_neighbours(regions: list, compared: dict, max_dz: float, pieces=(),
                           max_extent=(np.inf, np.inf)):
    """Union of adjacent regions of the same color whose points along the shared border
    (the sets TOPADJACENTREGION compared) are level within max_dz: the depth edge that split them
    was a crease or a groove, not a step (max_dz <= 0: no such merge), unless their union would
    be longer or wider than max_extent (m, along its principal axes in the table plane: more
    than one bag can be); and union of the pairs in `pieces` (pieces_of_one_bag). Returns a
    lookup array old index -> new index (with a trailing -1 for background), or None when
    nothing merges."""
    n = len(regions)
    parent = np.arange(n)
    members = {a: [a] for a in range(n)}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    merged = False

    def union(i, k):
        nonlocal merged
        ri, rk = find(i), find(k)
        if ri != rk:
            lo, hi = min(ri, rk), max(ri, rk)
            parent[hi] = lo
            members[lo] += members.pop(hi)
            merged = True

    def fits(i, k):
        if not np.isfinite(max_extent).any():
            return True
        group = members[find(i)] + members[find(k)]
        xy = np.vstack([regions[a].points[:, :2] for a in group if len(regions[a].points)])
        ext = principal_extents(xy) if len(xy) > 2 else np.zeros(2)
        return bool(ext[0] <= max_extent[0] and ext[1] <= max_extent[1])

    for (i, k), (ins_i, ins_k) in sorted(compared.items()):
        if i < k and regions[i].color_name == regions[k].color_name and max_dz > 0:
            if abs(ins_i[:, 2].mean() - ins_k[:, 2].mean()) <= max_dz and fits(i, k):
                union(i, k)
    for i, k in pieces:
        union(i, k)
    if not merged:
        return None
    roots = np.array([find(a) for a in range(n)])
    return np.r_[roots, -1].astype(np.int32)


@dataclass
class _Cloud:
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


def _as_images(rgb: np.ndarray, depth: np.ndarray) -> tuple:
    """(rgb, depth) as arrays, depth (H, W) float32 metres (a trailing channel dropped)."""
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim == 3:
        depth = depth[:, :, 0]
    return rgb, depth


def back_project(rgb: np.ndarray, depth: np.ndarray, X_WC, cfg: SegmenterConfig) -> _Cloud:
    """Step 1: the valid depth pixels as points in W, and the per-pixel lookups."""
    h, w = depth.shape
    fx, fy, cx, cy = intrinsics(w, h, cfg.fov_y_deg)
    points, pixels = depth_to_points(depth, fx, fy, cx, cy, X_WC, cfg.depth_range)
    flat = pixels[:, 0] * w + pixels[:, 1]
    point_index = np.full(h * w, -1, np.int64)
    point_index[flat] = np.arange(len(points))
    z = np.full(h * w, np.nan)
    z[flat] = points[:, 2]
    return _Cloud(points=points, pixels=pixels, point_index=point_index, z=z.reshape(h, w),
                  flat_rgb=rgb.reshape(-1, 3).astype(float) / 255.0, fx=fx)


def region_of_interest(z: np.ndarray, cfg: SegmenterConfig):
    """(slice of rows, slice of columns) of the pixels above the table (z > min_height) plus
    roi_margin_px: only they can be foreground, so steps 2-4 run there (the table around the
    pile costs nothing); the whole image when either setting is negative; None when no pixel
    is above the table."""
    h, w = z.shape
    if cfg.min_height < 0 or cfg.roi_margin_px < 0:
        return slice(0, h), slice(0, w)
    with np.errstate(invalid="ignore"):
        elevated = z > cfg.min_height
    if not elevated.any():
        return None
    rows = np.flatnonzero(elevated.any(axis=1))
    cols = np.flatnonzero(elevated.any(axis=0))
    m = cfg.roi_margin_px
    return (slice(max(rows[0] - m, 0), min(rows[-1] + m + 1, h)),
            slice(max(cols[0] - m, 0), min(cols[-1] + m + 1, w)))


def classify_segments(rgb: np.ndarray, z: np.ndarray, valid: np.ndarray,
                      cfg: SegmenterConfig) -> np.ndarray:
    """Steps 2-3: Felzenszwalb segments of the color image, each classified by its mean RGB
    (and, with min_height >= 0, its mean height z in W; a household object's pixels at the
    table's height are background whatever their segment: a grey mug's segment may run onto
    a grey table).
    Returns the (H, W) palette index of every pixel, -1 for background and for pixels without
    valid depth."""
    h, w = valid.shape
    seg = felzenszwalb(rgb, cfg.fh_sigma, cfg.fh_k, cfg.fh_min_size, cfg.fh_downscale).ravel()
    n_seg = int(seg.max()) + 1
    counts = np.bincount(seg, minlength=n_seg).astype(float)
    flat_rgb = rgb.reshape(-1, 3).astype(float) / 255.0
    mean_rgb = np.stack([np.bincount(seg, flat_rgb[:, c], n_seg) for c in range(3)], 1)
    mean_rgb /= np.maximum(counts, 1)[:, None]
    palette = np.array([c.rgb for c in cfg.colors], float)
    seg_color = match_colors(mean_rgb, palette, cfg.color_max_dist, cfg.color_brightness_weight)
    if cfg.min_height >= 0:
        z = z.ravel()
        vz = np.isfinite(z)
        zc = np.bincount(seg[vz], minlength=n_seg).astype(float)
        zs = np.bincount(seg[vz], z[vz], n_seg)
        mean_z = np.where(zc > 0, zs / np.maximum(zc, 1), -np.inf)
        seg_color[mean_z <= cfg.min_height] = -1
    color_label = seg_color[seg].reshape(h, w)
    color_label[~valid] = -1
    rigid = [i for i, c in enumerate(cfg.colors) if c.object_extent > 0]
    if cfg.min_height >= 0 and rigid:  # a segment running from an object onto the table
        low = (z <= cfg.min_height).reshape(h, w)
        color_label[low & np.isin(color_label, rigid)] = -1
    return color_label


def refine_by_depth(color_label: np.ndarray, depth: np.ndarray, z: np.ndarray,
                    valid: np.ndarray, X_WC, fx: float, cfg: SegmenterConfig) -> tuple:
    """Step 4: the foreground of each color split across the LoG edges of the band-passed
    depth, fragments merged or dropped (split_and_merge); steep pixels above the table (side
    faces) stay out of the split and then join the region they hang from, whatever color the
    shading gave them (a side face turned away from the light renders dark or black and matches
    no color). Returns (region image (H, W) int32, -1 background; palette index per region)."""
    near, far = workspace_depth_band(X_WC, cfg)
    band = band_pass_depth(depth, near, far, valid)
    edges = depth_edges(band, cfg.log_sigma_px, cfg.depth_step_min / (far - near))
    side = side_pixels(z, depth, fx, cfg.side_min_slope, cfg.min_height) if \
        cfg.side_min_slope > 0 else np.zeros(valid.shape, bool)
    side &= valid
    rigid = {i for i, c in enumerate(cfg.colors) if c.object_extent > 0}
    region_image, region_color = split_and_merge(color_label, edges, len(cfg.colors),
                                                 cfg.min_region_pixels, cfg.merge_max_px,
                                                 exclude=side, rigid=rigid)
    # First down from the owners' top edges only, then, for what is left, also up from a
    # region of the pixel's own color (a bag's cell tilted steeply up).
    region_image = grow_side_faces(region_image, side, depth, cfg.side_max_step,
                                   cfg.side_max_px)
    region_image = grow_side_faces(region_image, side, depth, cfg.side_max_step,
                                   cfg.tilted_max_px, color_label, region_color)
    return region_image, region_color


def regions_and_graph(region_image: np.ndarray, region_color: np.ndarray, cloud: _Cloud,
                      cfg: SegmenterConfig) -> tuple:
    """Steps 5-6 but the target: (regions, region_image, on_top, adjacent, compared). Regions
    are built from the full-image region image; neighbours of one color without a real depth
    step between them (an edge band from a crease or a groove, not a bag lying on another) are
    merged, and so are the pieces of one bag seen around an occluder (pieces_of_one_bag; its
    mask then has several components); the graph is then computed again."""
    def build(image, colors):
        return build_regions(image, cloud.points, cloud.pixels, cloud.point_index,
                             cloud.flat_rgb, colors, cfg)

    regions, region_image, kept = build(region_image, region_color)
    on_top, adjacent, compared = top_adjacency_graph(regions, cfg)
    pieces = pieces_of_one_bag(regions, on_top, cfg) if cfg.merge_pieces else []
    pieces = pieces + pieces_of_one_object(regions, cfg)
    if len(regions) > 1:
        merged = merge_level_neighbours(regions, compared, cfg.crease_merge_max_dz, pieces,
                                        (longest_bag_region(cfg), widest_bag_region(cfg)))
        if merged is not None:
            regions, region_image, _ = build(merged[region_image], region_color[kept])
            on_top, adjacent, compared = top_adjacency_graph(regions, cfg)
    return regions, region_image, on_top, adjacent, compared


def target_region(regions: list, cfg: SegmenterConfig) -> Optional[int]:
    """Index of the target: the largest-area region of the target's color (ties to the lower
    index); None without a target color or without such a region."""
    cands = [r for r in regions if cfg.target_color and r.color_name == cfg.target_color]
    if not cands:
        return None
    return max(cands, key=lambda r: (r.area, -r.id)).id


def segment_rgbd(rgb: np.ndarray, depth: np.ndarray, X_WC, cfg: SegmenterConfig) -> Segmentation:
    """RGB2D segmentation and on-top graph of one frame (the steps of the module docstring).

    rgb: (H, W, 3|4) uint8; depth: (H, W[, 1]) float metres; X_WC: pose of the camera in W.
    Empty images give an empty Segmentation; images of another size than the config's raise
    ValueError."""
    t0 = time.perf_counter()
    rgb, depth = _as_images(rgb, depth)
    if rgb.size == 0 or depth.size == 0:
        return Segmentation(region_image=np.full(depth.shape[:2], -1, np.int32))
    _check_images(rgb, depth, cfg)
    rgb = np.ascontiguousarray(rgb[:, :, :3]).astype(np.uint8)
    valid = valid_depth_mask(depth, cfg.depth_range)
    empty = Segmentation(region_image=np.full(depth.shape, -1, np.int32))
    roi = None
    if valid.any() and cfg.colors:
        cloud = back_project(rgb, depth, X_WC, cfg)
        roi = region_of_interest(cloud.z, cfg)
    if roi is None:
        empty.elapsed_ms = 1e3 * (time.perf_counter() - t0)
        return empty
    rgb_roi = np.ascontiguousarray(rgb[roi])
    depth_roi = np.ascontiguousarray(depth[roi])
    color_label = classify_segments(rgb_roi, cloud.z[roi], valid[roi], cfg)
    roi_regions, region_color = refine_by_depth(color_label, depth_roi, cloud.z[roi],
                                                valid[roi], X_WC, cloud.fx, cfg)
    region_image = np.full(depth.shape, -1, np.int32)
    region_image[roi] = roi_regions
    region_image, region_color = split_oversized(region_image, region_color, cloud, depth,
                                                 X_WC, cfg)
    regions, region_image, on_top, adjacent, compared = regions_and_graph(
        region_image, region_color, cloud, cfg)
    h, w = depth.shape
    return Segmentation(regions=regions, target_index=target_region(regions, cfg),
                        on_top=on_top, region_image=region_image, compared_points=compared,
                        adjacent=adjacent, view_xy=view_polygon_xy(X_WC, w, h, cfg.fov_y_deg),
                        camera_position=as_matrix(X_WC)[:3, 3].copy(),
                        elapsed_ms=1e3 * (time.perf_counter() - t0))


# ---------------------------------------------------------------------------------------------
# The system.


class Rgb2dSegmenter(LeafSystem):
    """RGB2D segmentation and the on-top graph of the current camera frame.

    Input ports: "color_image" (ImageRgba8U), "depth_image" (ImageDepth32F, metres),
    "X_WC" (abstract RigidTransform, pose of the camera C in the world W).
    Output port: "segmentation" (abstract Segmentation). The output is computed only when a
    consumer evaluates it (no periodic update) and is cached until an input changes."""

    def __init__(self, config: SegmenterConfig):
        super().__init__()
        check_segmenter_config(config)
        self.set_name("segmenter")
        self._config = config
        self._color_port = self.DeclareAbstractInputPort(
            name="color_image",
            model_value=AbstractValue.Make(ImageRgba8U(config.width, config.height)))
        self._depth_port = self.DeclareAbstractInputPort(
            name="depth_image",
            model_value=AbstractValue.Make(ImageDepth32F(config.width, config.height)))
        self._X_WC_port = self.DeclareAbstractInputPort(
            name="X_WC", model_value=AbstractValue.Make(RigidTransform()))
        self._output = self.DeclareAbstractOutputPort(
            name="segmentation", alloc=lambda: AbstractValue.Make(Segmentation()),
            calc=weak(self._calc), prerequisites_of_calc={self.all_input_ports_ticket()})

    @property
    def config(self) -> SegmenterConfig:
        return self._config

    def _calc(self, context, output):
        color = self._color_port.Eval(context)
        depth = self._depth_port.Eval(context)
        X_WC = self._X_WC_port.Eval(context)
        output.set_value(segment_rgbd(color.data, depth.data, X_WC, self._config))
