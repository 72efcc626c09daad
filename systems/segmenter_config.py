"""The segmenter's configuration (SegmenterConfig, with the palette of ColorSpec) and its checks
(check_segmenter_config, check_target_color): the settings of every step of the RGB2D pipeline
in systems.perception. The camera it reads is systems.camera.CameraModel, the target's color a
name in the palette that the segmenter is built with."""

import math
from dataclasses import dataclass, field

from pile_retrieval.systems import checks

# ADJREGIONDISTTH (paper 000, Table I), m: the default of SegmenterConfig.adj_region_dist_th.
# Boundary points of two regions closer than it make them adjacent; registration drops the
# target's boundary points this close to a directly occluding region (the Segmentation carries
# the segmenter's value to it).
ADJ_REGION_DIST_TH = 0.015
# Median filter sizes of the depth (SegmenterConfig.depth_median_px; -1: chosen from the camera,
# 0 and 1: none; OpenCV's float median takes 3 and 5).
DEPTH_MEDIAN_SIZES = (-1, 0, 1, 3, 5)
# The median size a camera with depth noise gets from depth_median_px = -1.
NOISY_DEPTH_MEDIAN_PX = 5
# Distances CLOSEBPOINTS / REGIONPOINTS may use (SegmenterConfig.adjacency_metric).
ADJACENCY_METRICS = ("xy", "xyz")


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
class ShapeTargetConfig:
    """Finding an object target by its shape (systems.shape_target): the known mesh fitted to
    what stands above the table in no bag's region."""

    # The target object's mesh file; config_from_scenario sets it for a household object target
    # (its spec's mesh). "" turns shape finding off (a bag target).
    mesh: str = ""
    # False: the target by its palette color alone.
    enabled: bool = True
    # Candidates: 8-connected pieces of at least this many pixels above min_height in no
    # region but the palette's target region, no wider in the table plane than this many times
    # the object's largest extent (a wall, the drop bin), the largest max_candidates of them.
    min_pixels: int = 150
    max_width_factor: float = 1.5
    max_candidates: int = 3
    # A fit is the target when it explains at least min_fitness of the candidate's points
    # (within object_pose's inlier_distance) and the camera looks past at most max_violation
    # of the posed model's camera-facing surface. Measured on rendered mug piles: the mug's own
    # pieces fit at 0.93-0.98 with violation 0.01-0.07, bag tops, the drop bin and pieces
    # of table-edge clutter at 0.09-0.45 with violation 0.3-0.5; the thresholds sit between.
    min_fitness: float = 0.7
    max_violation: float = 0.2
    # A candidate's pixel whose point lies within this distance of the posed model (m) joins
    # the target's region.
    region_distance: float = 0.008
    # The palette's target region agrees with the shape's fit when at least this fraction of
    # its points lie within 2 x region_distance of the posed model; else the two disagree
    # (Segmentation.target_evidence records it) and a good fit elsewhere is taken.
    agree_min_fraction: float = 0.5
    # Where they agree, the palette's region stands as found unless it holds less than this
    # fraction of the fit's pixels (less than half of the object: a rim seen in the palette's
    # color, the rest lost to the table's color or to sensor noise); then it grows to them.
    grow_below: float = 0.5
    # The candidates' mask is closed by a square of this many pixels (0: not), so pixels
    # without depth (a depth camera's dropouts on dark surfaces) do not cut an object into
    # pieces too small to fit; only pixels with depth give points.
    close_px: int = 5
    # The fit (systems.object_pose): rotations about the vertical tried as ICP starts, and
    # whether FPFH-RANSAC adds a start (a toppled object; costs about a second per candidate).
    yaw_starts: int = 12
    global_start: bool = False
    # Boxes [x_min, y_min, x_max, y_max] in W (metres) where the target is not looked for by
    # shape: a piece whose points' median lies in one is no candidate. config_from_scenario
    # gives the drop bin's, where the robot drops what it removes (bags heaped there fit a mug
    # as well as the mug does).
    exclude_xy: list[list[float]] = field(default_factory=list)


@dataclass
class SegmenterConfig:
    # Which segmenter builds the segmentation: "rgb2d" (RGB2D, systems.perception), or a
    # plug-in (diagrams/plugins.py): "package.module:Class", "path/to/file.py:Class" (relative
    # to the scenario file) or an entry point of the group pile_retrieval.segmenters. A plug-in's
    # config_type may subclass SegmenterConfig to add fields of its own to this mapping. The
    # segmenter itself does not read it.
    name: str = "rgb2d"
    # The colors of the objects of interest (foreground); everything else is background.
    colors: list[ColorSpec] = field(default_factory=list)
    # A real sensor's depth (camera.noise other than "ideal"; the ideal camera's images have no
    # holes and no noise, and none of these changes them). Pixels without valid depth (0, NaN,
    # inf, outside the depth range) within depth_fill_px pixels of a valid one take the nearest
    # valid pixel's depth for the image steps (depth edges, slopes, region masks; 0 disables);
    # they get no 3D point. depth_median_px: the depth is median-filtered over this many pixels
    # square (3 or 5) before heights, edges and points are taken from it; 0 or 1 disables; -1
    # chooses from the camera: 5 for a sensor with depth noise, 0 for the ideal camera
    # (config_from_scenario resolves it).
    depth_fill_px: float = 6.0
    depth_median_px: int = -1
    # Filled pixels join the nearest region of their own color, or, darker than
    # hole_dark_luminance (0..1: a side face in shade), the nearest region; else they are
    # background; after the depth refinement (their filled depth does not decide). False: the
    # depth steps decide.
    hole_by_color: bool = True
    hole_dark_luminance: float = 0.15
    # The table plane fitted (RANSAC, then least squares) to the points within table_fit_band
    # (m) of z = 0, inliers within table_fit_tol (m), and the camera pose corrected so that it
    # lies at z = 0 (a calibration error tilts and lifts it), when at least table_fit_min_points
    # points (of every 4th row and column) are on it and it lies more than table_fit_min_offset
    # (m) from z = 0 within a metre of its centre; 0 disables. The ideal camera at its true pose
    # sees the table within 0.1 mm of z = 0 and is left as it is.
    table_fit_band: float = 0.03
    table_fit_tol: float = 0.004
    table_fit_min_points: int = 500
    table_fit_min_offset: float = 0.0005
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
    # The brightness term's weight for a segment darker than the palette color; negative (the
    # default): color_brightness_weight. Give 0.1 with drawn lights, beside table_rgb. A face
    # turned from a directional light is darker than the table the white balance is taken
    # from by a factor nothing in the image bounds (two lights at
    # 45-90 deg elevation leave faces tilted 30 deg away at under 40 % of the table's
    # brightness); at 0.1 a segment of a palette color's hue (chord 0.1) matches it down to
    # e^-2 (14 %) of its brightness, at 0.25 only down to 45 %. Brighter segments keep
    # color_brightness_weight: a face turned to the light is at most 1 / sin(elevation) as
    # bright as the table. Measured on 30 dev piles (seed 4410) under randomized lights and the
    # d435 camera: mean IoU 0.921 -> 0.943 (0.933 at 0.12, 0.943 at 0.08, 0.937 at 0.05); the
    # ideal camera's 0.952 -> 0.953. On the 100 seed-2027 piles under the ideal camera it
    # costs 0.959 -> 0.956 (6 piles, 0.975 -> 0.936 on them: a shaded part of a bag matched
    # its color and split off as a region of its own), so it is off unless given.
    color_dark_weight: float = -1.0
    # A channel at the image's full scale (color_matching.saturated_pixels) in most of a
    # segment's pixels counts only as a lower bound in its color's distance (color_distance's
    # censored): an orange's red clipped under a warm light, then scaled down by the table's
    # white balance, reads as yellow otherwise. Dev piles, d435 world: 0.938 -> 0.943.
    color_censor_saturated: bool = True
    # The table's nominal RGB in [0, 1]: given, segments' colors are matched after a white
    # balance estimated from the table's pixels (those at most min_height above it): a colored
    # or dim light's cast and brightness undone; empty: as the camera gives them.
    table_rgb: list[float] = field(default_factory=list)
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
    # Pixels above min_height that no region holds, farther than this (px) from every region
    # and in pieces of min_region_pixels or more, are an unexplained obstacle
    # (Segmentation.unexplained: a wall, anything of no palette color); negative: none is.
    unexplained_margin_px: int = 3
    # TOPADJACENTREGION (paper 000, Table I): boundary points of two regions closer than
    # ADJREGIONDISTTH make them adjacent; points of a region within REGIONINSIDEDISTTH of its
    # close boundary points are the ones whose centroid heights are compared. Registration's
    # fixed set (Alg. 3 line 2) reads the same ADJREGIONDISTTH (Segmentation.adj_region_dist_th).
    adj_region_dist_th: float = ADJ_REGION_DIST_TH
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
    # Shape prior on the on-top graph (systems.footprint_prior): a bag is a box no larger than
    # footprint_bag_size (length, width, m; empty: bag_max_size; config_from_scenario gives the
    # largest bag the pile may hold), so a region r_i seen shorter or narrower goes on under what
    # hides it by at most that much. A higher neighbour r lies on r_i only where r's footprint
    # (the convex hull of its points) overlaps r_i's, grown up to that bag towards r, by
    # footprint_min_overlap (m^2): one that even the largest bag under it would not reach under
    # lies beside it (on a third bag). Measured on the 30 dev piles (seed 4410; 2 cm^2 chosen
    # on them: 1 cm^2 keeps more false pairs, 5 cm^2 loses true ones), on-top precision strict
    # / with the (0, 5) cm^2 band don't-care, recall unchanged, mean IoU unchanged: ideal
    # camera 0.709 -> 0.755 / 0.813 -> 0.841, d435 world 0.728 -> 0.768 / 0.860 -> 0.892.
    # Off: the decisions are no better. NBO on dev piles 0-19 (ideal camera, 1 trial): 20/20
    # either way, the same actions on 19; pile 0 takes 10 instead of 5 (two pairs dropped at the
    # first decision, both false in truth, change its grasp, which slips, not misses).
    footprint_prior: bool = False
    footprint_bag_size: list[float] = field(default_factory=list)
    footprint_min_overlap: float = 2e-4
    # Side faces: pixels steeper than this slope (dz per horizontal metre; 0 disables) above
    # min_height join, whatever their color, the region they hang from (see grow_side_faces):
    # largest depth step between neighbouring pixels on a face (m) and widest face (px).
    side_min_slope: float = 1.5
    side_max_step: float = 0.025
    side_max_px: int = 16
    # A face hangs below its edge: a side pixel lies within drop / side_min_slope of the edge
    # pixel its region came from in the table plane, plus this (m; pixels' footprint and a
    # rounded edge), so no region runs along another's face (a wall a bag lies against).
    side_offset_tol: float = 0.004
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
    # never "close"; in the table plane they are. The paper's thin, soft bags drape to the one
    # below.
    adjacency_metric: str = "xy"
    # An object target found by its shape as well as its color (ShapeTargetConfig).
    target_shape: ShapeTargetConfig = field(default_factory=ShapeTargetConfig)


def check_segmenter_config(cfg: SegmenterConfig) -> None:
    """Raises systems.checks.ConfigError naming the first bad field."""
    checks.choice(cfg, "adjacency_metric", ADJACENCY_METRICS)
    _check_sizes(cfg)
    _check_thresholds(cfg)
    _check_counts(cfg)
    _check_colors(cfg)
    try:
        check_shape_target_config(cfg.target_shape)
    except checks.ConfigError as e:
        raise e.within("target_shape") from None


def check_shape_target_config(c: ShapeTargetConfig) -> None:
    """Raises systems.checks.ConfigError naming the first bad field of a ShapeTargetConfig."""
    for name in ("min_pixels", "max_candidates", "yaw_starts"):
        v = getattr(c, name)
        checks.require(isinstance(v, int) and v >= 1, name, v, "an integer >= 1")
    checks.require(
        isinstance(c.close_px, int) and c.close_px >= 0, "close_px", c.close_px, "an integer >= 0"
    )
    checks.at_least(c, ("max_width_factor", "region_distance"), 0.0, strict=True)
    for name in ("min_fitness", "max_violation", "agree_min_fraction", "grow_below"):
        checks.in_range(c, name, 0.0, 1.0)
    for box in c.exclude_xy:
        ok = len(box) == 4 and all(math.isfinite(v) for v in box)
        ok = ok and box[0] < box[2] and box[1] < box[3]
        checks.require(ok, "exclude_xy", box, "boxes [x_min, y_min, x_max, y_max], min < max")


def check_target_color(cfg: SegmenterConfig, target_color: str) -> None:
    """Raises systems.checks.ConfigError unless target_color is "" (no target), a name in
    cfg.colors, or any name with an empty palette."""
    names = [c.name for c in cfg.colors]
    if target_color and names:
        checks.require(target_color in names, "target_color", target_color, ", ".join(names))


def _check_sizes(cfg: SegmenterConfig) -> None:
    """The two-number range and bag size."""
    checks.length(cfg, "workspace_z", 2)
    checks.length(cfg, "bag_max_size", 2)
    checks.require(
        not cfg.footprint_bag_size
        or (len(cfg.footprint_bag_size) == 2 and all(v > 0 for v in cfg.footprint_bag_size)),
        "footprint_bag_size",
        cfg.footprint_bag_size,
        "[] or a positive length and width, m",
    )
    checks.require(
        all(v > 0 for v in cfg.bag_max_size),
        "bag_max_size",
        cfg.bag_max_size,
        "a positive length and width, m",
    )


def _check_thresholds(cfg: SegmenterConfig) -> None:
    """The real-valued settings: positive ones, then non-negative ones."""
    checks.at_least(
        cfg,
        (
            "fh_sigma",
            "fh_k",
            "log_sigma_px",
            "color_max_dist",
            "adj_region_dist_th",
            "region_inside_dist_th",
        ),
        0.0,
        strict=True,
    )
    checks.choice(cfg, "depth_median_px", DEPTH_MEDIAN_SIZES)
    checks.at_least(
        cfg,
        (
            "depth_fill_px",
            "table_fit_band",
            "table_fit_tol",
            "table_fit_min_offset",
            "depth_step_min",
            "color_brightness_weight",
            "merge_max_px",
            "on_top_min_dz",
            "side_min_slope",
            "side_max_step",
            "side_offset_tol",
            "adj_max_gap_px",
            "crease_merge_max_dz",
            "bag_max_thickness",
            "footprint_min_overlap",
        ),
        0.0,
    )


def _check_counts(cfg: SegmenterConfig) -> None:
    """The integer settings: non-negative, fh_downscale at least 1."""
    for name in (
        "fh_min_size",
        "fh_downscale",
        "min_region_pixels",
        "min_region_points",
        "side_max_px",
        "tilted_max_px",
        "table_fit_min_points",
    ):
        checks.require(
            getattr(cfg, name) >= (1 if name == "fh_downscale" else 0),
            name,
            getattr(cfg, name),
            "a non-negative integer (fh_downscale >= 1)",
        )


def _check_colors(cfg: SegmenterConfig) -> None:
    """The palette: RGB in [0, 1], each name once; the table's color: none or RGB in (0, 1]."""
    checks.require(
        not cfg.table_rgb or (len(cfg.table_rgb) == 3 and all(0 < v <= 1 for v in cfg.table_rgb)),
        "table_rgb",
        cfg.table_rgb,
        "[] or 3 numbers in (0, 1]",
    )
    names = [c.name for c in cfg.colors]
    for i, c in enumerate(cfg.colors):
        checks.require(
            len(c.rgb) == 3 and all(0.0 <= v <= 1.0 for v in c.rgb),
            f"colors[{i}].rgb",
            c.rgb,
            "3 numbers in [0, 1]",
        )
        checks.require(
            bool(c.name) and c.name not in names[:i],
            f"colors[{i}].name",
            c.name,
            "a name given once",
        )
