"""Grasp validity by edge-detecting gripper filters (paper 000, Section IV-D, Algorithms 4-5,
Eq. 2-3, Fig. 3).

Everything happens on the fixed top-down TableGrid (systems/table_grid.py, 4 mm per pixel):
a point set is reduced to an occupancy image (REDUCETOIMAGE), a bank of gripper filters (one per
orientation theta and per object width s) is correlated with it by FFT, so every (x, y) of every
(theta, s) is scored at once, and the scores are normalised so that Table I's thresholds read as
fractions of an ideal response.

Frames: W world (z up, table top z = 0); G gripper (origin between the finger pads at the pad
centre, +z the approach direction, pointing DOWN into the table for these top-down grasps, +y the
closing direction). A grasp pose on the grid is (x, y, theta): the box centre in W and the angle
of the closing direction from W's +x axis, theta in [0, pi).

The gripper filters are hand-written (no library builds them). The edge filters are correlated
densely with the object image by FFT (scipy.fft, one batched transform for the whole bank over a
window around the object); the obstacle filter is evaluated only at the poses that pass
VALIDGRASP, as one batched dot product (numpy einsum over sliding windows).

Filter layout, in the box frame (u along the closing direction, v along the jaw), for an object of
width s (a = s / 2) and the opening s + 2 * clearance (fingers' inner faces at |u| = a + clearance):

    |u| <  a - edge_band                    centre_weight  (object present between the fingers)
    a - edge_band <= |u| < a                +1             (object present just inside each edge)
    a <= |u| < a + edge_tolerance            0             (where the edge may lie: sensing slack)
    a + edge_tolerance <= |u| < finger_out  -1             (object absent where a finger descends)
    finger_out <= |u| < finger_out + pad    -padding_weight (padding outside the fingers)
  (all of the above for |v| <= pad_width / 2; finger_out = a + clearance + finger_thickness),
  plus -padding_weight beside the fingers (pad_width / 2 < |v| <= pad_width / 2 + pad,
  a + edge_tolerance <= |u| < finger_out + pad).

So the kernel is a step-edge detector at each finger's inner side; an object whose two edges
fall in the tolerance bands of some width s of the bank scores 1.0.

Normalisation (what the thresholds mean):
- edge response (VALIDGRASP, GRASPQUALITYTH = 0.8) = dot(I_e, K_e) / sum(K_e > 0): 1.0 is the best
  any image can score (all positive cells full, all negative cells empty); 0.8 means e.g. that
  a fifth of the edge bands is missing or the object reaches under the fingers by that much.
- obstacle response (VALIDGRASPOBST, GRASPOBSTTH = 0.75) = 1 - dot(I_o, K_o) / A_finger, clipped
  to [0, 1], with K_o = 1 inside the gripper box (between and under the fingers) and
  obst_padding_weight in a ring of obst_padding around it, A_finger = one finger's footprint in
  pixels: 1.0 is an obstacle-free box, 0.0 an obstacle as large as a whole finger footprint;
  0.75 tolerates at most a quarter of a finger footprint of obstacle inside the box.
- overlap (Eq. 1-2) = dot(I_o, K_o) * resolution^2, in m^2: the same weighted area.
"""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import scipy.fft as sfft
from pydrake.math import RigidTransform, RotationMatrix

from pile_retrieval.models.robot import TOP_DOWN_REACH, GripperGeometry
from pile_retrieval.systems import checks
from pile_retrieval.systems.geometry2d import rectangle_corners
from pile_retrieval.systems.table_grid import TableGrid


@dataclass
class GraspConfig:
    # Number of closing-direction angles over [0, 180) degrees.
    num_thetas: int = 12
    # Narrowest object width the bank looks for, m (>= 2 * edge_band).
    min_object_width: float = 0.03
    # Gap between an object edge and a finger pad before closing, per side, m (the scripted
    # planner's width_margin / 2). Widest graspable object: max_opening - 2 * clearance.
    clearance: float = 0.01
    # Band just inside each expected edge that must be full, m.
    edge_band: float = 0.012
    # Zero-weight band just outside each expected edge (where the edge may lie), m. The bank's
    # width step is 2 * edge_tolerance, so any object width is matched by one of its filters.
    edge_tolerance: float = 0.006
    # Weight of the box centre between the two edge bands.
    center_weight: float = 0.25
    # Negative padding around the fingers in the gripper filter: width (m) and weight.
    padding: float = 0.012
    padding_weight: float = 0.5
    # Ring around the gripper box penalised by the obstacle filter: width (m) and weight.
    obst_padding: float = 0.010
    obst_padding_weight: float = 0.25
    # Table I.
    grasp_quality_th: float = 0.8
    grasp_obst_th: float = 0.75
    # Choosing among valid grasps: score = edge + obstacle response - centroid_weight * distance
    # (m) of the box centre from the region's centroid (prefer lifting a bag near its middle:
    # held 3-5 cm off it a bag pivots between the pads, hangs 30 deg tilted and is set down
    # 6-9 cm off its place). 10: 3 cm off costs 0.3 of a score of at most 2.
    centroid_weight: float = 10.0
    # The pads must reach at least this far below the object's top at each of its two edges
    # (where the fingers squeeze it), m: rejects boxes whose one finger is held high by a
    # support while the object's other side droops below the fingertips.
    min_pad_contact: float = 0.01
    # Grasps whose pads reach at least this far below the object's top at both edges are taken
    # before shallower ones, m (0 disables). A pad that squeezes only the top of a bag lying on
    # another pushes it down and out: on dev piles, grasps over a lower bag reaching less than
    # 1.5 cm slipped 8 times in 29, deeper ones 3 in 68.
    firm_pad_contact: float = 0.015
    # Fingertips stop this far above the highest support under the fingers, m.
    tip_clearance: float = 0.01
    # ... and no deeper than this below the object's top (at the lower of its two edges), m:
    # the thickest bag the robot expects; an episode takes at most the thickest bag its pile
    # may hold (Scenario.planner_config). Beside a bag lying on others the camera sees the
    # table under the fingers; deeper, the pads would squeeze the bags hidden under it too and
    # carry them off, a target among them. 0 disables.
    max_pad_depth: float = 0.05
    # Sub-samples per pixel side when rasterising the filters (anti-aliasing).
    supersample: int = 4
    # Where a grasp may be: the box centre's distance from the robot base's axis, m (the
    # arm's top-down reach, models.robot.TOP_DOWN_REACH). Poses outside are never valid.
    reach: list[float] = field(default_factory=lambda: list(TOP_DOWN_REACH))


# ------------------------------------------------------------------------------------------
# REDUCETOIMAGE


def reduce_to_image(points_W: np.ndarray, grid: TableGrid, dilate_px: int = 1) -> np.ndarray:
    """REDUCETOIMAGE: orthographic top-down occupancy (bool, grid.shape) of points in W on the
    table grid (grid.resolution = 4 mm per pixel by default)."""
    return grid.occupancy(_finite(points_W), dilate_px=dilate_px)


def reduce_to_height(points_W: np.ndarray, grid: TableGrid) -> np.ndarray:
    """Top-down height image (float, grid.shape): the highest z per pixel, 0 where empty."""
    return grid.height(_finite(points_W))


def _finite(points_W) -> np.ndarray:
    p = np.asarray(points_W, dtype=float).reshape(-1, 3)
    return p[np.isfinite(p).all(axis=1)]


# ------------------------------------------------------------------------------------------
# GENERATEGRIPPERFILTER / GENERATEOBSTFILTER


def _finger_out(a: float, cfg: GraspConfig, g: GripperGeometry) -> float:
    return a + cfg.clearance + g.finger_thickness


def filter_radius(cfg: GraspConfig, g: GripperGeometry) -> float:
    """Half-diagonal (m) of the largest filter of the bank."""
    a = max_object_width(cfg, g) / 2
    pad = max(cfg.padding, cfg.obst_padding)
    half_u = _finger_out(a, cfg, g) + pad
    half_v = g.pad_width / 2 + pad
    return float(np.hypot(half_u, half_v))


def max_object_width(cfg: GraspConfig, g: GripperGeometry) -> float:
    """Widest object the bank looks for: the opening less the clearance on both sides, m."""
    return g.max_opening - 2 * cfg.clearance


def _box_uv(theta: float, radius_px: int, resolution: float, ss: int):
    """Sub-sample coordinates (u, v) in the box frame of a (2r+1)^2 kernel: shape (K, K, ss, ss).
    Kernel rows grow with W's y, columns with W's x (as TableGrid)."""
    o = (np.arange(ss) + 0.5) / ss - 0.5
    d = np.arange(-radius_px, radius_px + 1, dtype=float)
    y = (d[:, None, None, None] + o[None, None, :, None]) * resolution
    x = (d[None, :, None, None] + o[None, None, None, :]) * resolution
    c, s = np.cos(theta), np.sin(theta)
    u = x * c + y * s
    v = -x * s + y * c
    return u, v


def _radius_px(cfg: GraspConfig, g: GripperGeometry, resolution: float) -> int:
    return int(np.ceil(filter_radius(cfg, g) / resolution + 0.5))


def generate_gripper_filter(theta: float, object_width: float, cfg: GraspConfig, g: GripperGeometry,
                            resolution: float, radius_px: Optional[int] = None) -> np.ndarray:
    """GENERATEGRIPPERFILTER: the (K, K) edge kernel I_{f,e} for closing direction theta and an
    object of width object_width (see the module docstring for its layout). Placement at (x, y)
    is done by correlation, so the kernel is centred."""
    r = _radius_px(cfg, g, resolution) if radius_px is None else radius_px
    u, v = _box_uv(theta, r, resolution, cfg.supersample)
    au, av = np.abs(u), np.abs(v)
    a = object_width / 2
    fo = _finger_out(a, cfg, g)
    hw = g.pad_width / 2
    in_pad = av <= hw
    beside = (av > hw) & (av <= hw + cfg.padding)
    w = np.zeros_like(u)
    w[in_pad & (au < a - cfg.edge_band)] = cfg.center_weight
    w[in_pad & (au >= a - cfg.edge_band) & (au < a)] = 1.0
    w[in_pad & (au >= a + cfg.edge_tolerance) & (au < fo)] = -1.0
    w[in_pad & (au >= fo) & (au < fo + cfg.padding)] = -cfg.padding_weight
    w[beside & (au >= a + cfg.edge_tolerance) & (au < fo + cfg.padding)] = -cfg.padding_weight
    return w.mean(axis=(2, 3))


def generate_obst_filter(theta: float, object_width: float, cfg: GraspConfig, g: GripperGeometry,
                         resolution: float, radius_px: Optional[int] = None) -> np.ndarray:
    """GENERATEOBSTFILTER: the (K, K) non-negative penalty kernel I_{f,o}: 1 inside the gripper
    box (between and under the fingers at opening object_width + 2 * clearance), and
    obst_padding_weight in a ring of obst_padding around it."""
    r = _radius_px(cfg, g, resolution) if radius_px is None else radius_px
    u, v = _box_uv(theta, r, resolution, cfg.supersample)
    au, av = np.abs(u), np.abs(v)
    fo = _finger_out(object_width / 2, cfg, g)
    hw = g.pad_width / 2
    box = (au <= fo) & (av <= hw)
    ring = ~box & (au <= fo + cfg.obst_padding) & (av <= hw + cfg.obst_padding)
    w = box * 1.0 + ring * cfg.obst_padding_weight
    return w.mean(axis=(2, 3))


def finger_filter(theta: float, object_width: float, cfg: GraspConfig, g: GripperGeometry, resolution: float,
                  radius_px: Optional[int] = None) -> np.ndarray:
    """Bool (K, K) footprint of the two fingers (where they descend)."""
    r = _radius_px(cfg, g, resolution) if radius_px is None else radius_px
    u, v = _box_uv(theta, r, resolution, 1)
    au, av = np.abs(u[..., 0, 0]), np.abs(v[..., 0, 0])
    a = object_width / 2
    return (au >= a + cfg.clearance) & (au <= _finger_out(a, cfg, g)) & \
        (av <= g.pad_width / 2)


def edge_band_masks(theta: float, object_width: float, cfg: GraspConfig, g: GripperGeometry, resolution: float,
                    radius_px: Optional[int] = None) -> np.ndarray:
    """Bool (2, K, K): the edge band inside the +u finger and inside the -u finger."""
    r = _radius_px(cfg, g, resolution) if radius_px is None else radius_px
    u, v = _box_uv(theta, r, resolution, 1)
    u, av = u[..., 0, 0], np.abs(v[..., 0, 0])
    a = object_width / 2
    in_pad = av <= g.pad_width / 2
    return np.stack([in_pad & (u >= a - cfg.edge_band) & (u < a),
                     in_pad & (-u >= a - cfg.edge_band) & (-u < a)])


# ------------------------------------------------------------------------------------------
# The filter bank and the all-poses search


@dataclass
class GraspCandidates:
    """Grasp poses of one region, one row per pose (arrays of equal length)."""
    # Index into GraspFilterBank.poses (theta, object width).
    pose: np.ndarray
    # Grid pixel of the box centre.
    i: np.ndarray
    j: np.ndarray
    # Normalised edge response (VALIDGRASP) and obstacle response (VALIDGRASPOBST).
    edge: np.ndarray
    obst: np.ndarray

    def __len__(self) -> int:
        return len(self.pose)

    def take(self, sel) -> "GraspCandidates":
        return GraspCandidates(self.pose[sel], self.i[sel], self.j[sel], self.edge[sel],
                               self.obst[sel])


@dataclass
class Grasp:
    """A grasp chosen on one region, ready for pick and place."""
    # Pose of the gripper frame G in W (see the module docstring for G).
    X_WG: RigidTransform
    # Jaw opening before closing (distance between the finger pads), m.
    width: float
    # Box centre in W (m) and closing-direction angle from W's +x (rad, [0, pi)).
    x: float
    y: float
    theta: float
    # Width of the object between the fingers the filter matched, m.
    object_width: float
    # Normalised responses (1.0 = ideal).
    response: float
    obstacle_response: float
    # Region top (90th percentile of its heights in the box) and support under the fingers, m.
    z_top: float = 0.0
    z_support: float = 0.0
    # How far the pads reach below the region's top at its lower edge (pad_contact), m.
    pad_contact: float = 0.0
    # (4, 2) xy in W of the gripper box footprint corners (for figures).
    corners_W: np.ndarray = field(default_factory=lambda: np.zeros((4, 2)))


def check_grasp_config(cfg: GraspConfig, g: GripperGeometry) -> None:
    """Raises systems.checks.ConfigError naming the first bad GraspConfig field."""
    checks.require(cfg.num_thetas >= 1, "num_thetas", cfg.num_thetas, "an integer >= 1")
    checks.at_least(cfg, ("min_object_width", "edge_band", "edge_tolerance", "supersample"),
                    0.0, strict=True)
    checks.at_least(cfg, ("clearance", "padding", "obst_padding", "min_pad_contact",
                          "firm_pad_contact",
                          "tip_clearance", "centroid_weight", "max_pad_depth"), 0.0)
    checks.require(cfg.max_pad_depth == 0 or cfg.max_pad_depth >= max(cfg.min_pad_contact,
                                                                      cfg.firm_pad_contact),
                   "max_pad_depth", cfg.max_pad_depth,
                   f"0 (off) or at least min_pad_contact and firm_pad_contact "
                   f"({max(cfg.min_pad_contact, cfg.firm_pad_contact)})")
    checks.require(cfg.min_object_width >= 2 * cfg.edge_band, "min_object_width",
                   cfg.min_object_width, f">= 2 * edge_band = {2 * cfg.edge_band}")
    checks.require(max_object_width(cfg, g) >= cfg.min_object_width, "clearance", cfg.clearance,
                   f"at most (gripper max_opening {g.max_opening} - min_object_width "
                   f"{cfg.min_object_width}) / 2")
    for name in ("grasp_quality_th", "grasp_obst_th"):
        checks.in_range(cfg, name, 0.0, 1.0)
    checks.require(len(cfg.reach) == 2 and 0 <= cfg.reach[0] < cfg.reach[1], "reach", cfg.reach,
                   "two distances 0 <= near < far, m")


class GraspFilterBank:
    """All gripper, obstacle and finger filters for a discrete set of (theta, object width),
    built once, with their FFTs cached per image-window shape. The filters are drawn from the
    gripper's own geometry (models.robot.GripperGeometry: opening, finger thickness, pad width)."""

    def __init__(self, grid: TableGrid, config: GraspConfig, gripper: GripperGeometry):
        check_grasp_config(config, gripper)
        cfg = config
        self.grid = grid
        self.config = cfg
        self.gripper = g = gripper
        res = grid.resolution
        self.thetas = np.arange(cfg.num_thetas) * np.pi / cfg.num_thetas
        step = 2 * cfg.edge_tolerance
        self.widths = np.arange(cfg.min_object_width, max_object_width(cfg, g) + 1e-9, step)
        # poses[p] = (theta, object width)
        self.poses = np.array([(t, s) for t in self.thetas for s in self.widths])
        self.radius_px = _radius_px(cfg, g, res)
        r = self.radius_px
        self.edge_filters = np.stack([generate_gripper_filter(t, s, cfg, g, res, r)
                                      for t, s in self.poses])
        self.obst_filters = np.stack([generate_obst_filter(t, s, cfg, g, res, r)
                                      for t, s in self.poses]).astype(np.float32)
        self.finger_masks = np.stack([finger_filter(t, s, cfg, g, res, r)
                                      for t, s in self.poses])
        # The two edge bands (object side of each finger), for the pad-contact check.
        self.band_masks = np.stack([edge_band_masks(t, s, cfg, g, res, r)
                                    for t, s in self.poses])
        # Normalisers (see the module docstring).
        self.edge_norm = np.clip(self.edge_filters, 0, None).sum(axis=(1, 2))
        self.finger_area_px = g.finger_thickness * g.pad_width / res ** 2
        # Pixels where a grasp's box centre may be (the arm's reach).
        xs, ys = grid.pixel_centers()
        r = np.hypot(xs, ys)
        self.reach_mask = (r >= cfg.reach[0]) & (r <= cfg.reach[1])
        self._fft_cache: dict = {}
        for n in (64, 96, 128):  # precompute the usual windows
            self.window_shape(n, n)

    def __len__(self) -> int:
        return len(self.poses)

    def window_shape(self, h: int, w: int):
        """FFT shape for an (h, w) window, with the edge filters' spectra cached for it (a few
        shapes only: windows are rounded up to multiples of 32 pixels)."""
        K = 2 * self.radius_px + 1
        shape = (sfft.next_fast_len(h + K - 1, real=True), sfft.next_fast_len(w + K - 1, real=True))
        if shape not in self._fft_cache:
            if len(self._fft_cache) >= 32:
                self._fft_cache.pop(next(iter(self._fft_cache)))
            # Correlation = convolution with the flipped kernel.
            self._fft_cache[shape] = sfft.rfft2(
                self.edge_filters[:, ::-1, ::-1].astype(np.float32), s=shape, workers=-1)
        return shape

    def correlate(self, window: np.ndarray) -> np.ndarray:
        """Correlation of an (h, w) window with every edge filter: (P, h, w), 'same' alignment
        (response at pixel (i, j) = sum_d K[d] window[(i, j) + d])."""
        h, w = window.shape
        shape = self.window_shape(h, w)
        F = sfft.rfft2(window.astype(np.float32), s=shape, workers=-1)
        full = sfft.irfft2(self._fft_cache[shape] * F[None], s=shape, workers=-1)
        r = self.radius_px
        return full[:, r:r + h, r:r + w]

    def max_at(self, img: np.ndarray, masks: np.ndarray, pose: np.ndarray, i: np.ndarray,
               j: np.ndarray, empty: float = 0.0) -> np.ndarray:
        """max of img over masks[pose] placed at each (i, j) (`empty` where nothing is set)."""
        r = self.radius_px
        K = 2 * r + 1
        pad = np.pad(img.astype(np.float32), r, constant_values=empty)
        views = np.lib.stride_tricks.sliding_window_view(pad, (K, K))
        out = np.empty(len(pose))
        for s0 in range(0, len(pose), 1024):
            sl = slice(s0, s0 + 1024)
            v = np.where(masks[pose[sl]], views[i[sl], j[sl]], -np.inf)
            out[sl] = v.max(axis=(1, 2))
        out[~np.isfinite(out)] = empty
        return out

    def correlate_at(self, img: np.ndarray, filters: np.ndarray, pose: np.ndarray,
                     i: np.ndarray, j: np.ndarray, chunk: int = 2048) -> np.ndarray:
        """sum_d filters[pose][d] * img[(i, j) + d] at a list of poses and grid pixels (the
        sparse counterpart of correlate, for the few poses that pass VALIDGRASP)."""
        r = self.radius_px
        K = 2 * r + 1
        pad = np.pad(img.astype(np.float32), r)
        views = np.lib.stride_tricks.sliding_window_view(pad, (K, K))
        out = np.empty(len(pose))
        for s0 in range(0, len(pose), chunk):
            sl = slice(s0, s0 + chunk)
            out[sl] = np.einsum("nab,nab->n", views[i[sl], j[sl]],
                                filters[pose[sl]].astype(np.float32, copy=False))
        return out

    # -- geometry of one pose ------------------------------------------------------------------
    def box_corners(self, x: float, y: float, theta: float, object_width: float) -> np.ndarray:
        """(4, 2) xy in W of the gripper box footprint (fingers' outer faces x pad width)."""
        fo = _finger_out(object_width / 2, self.config, self.gripper)
        return rectangle_corners(x, y, 2 * fo, self.gripper.pad_width, theta)

    def place(self, kernel: np.ndarray, i: int, j: int) -> np.ndarray:
        """A (K, K) kernel pasted into a grid-shaped image centred on pixel (i, j)."""
        r = self.radius_px
        H, W = self.grid.shape
        pad = np.zeros((H + 2 * r, W + 2 * r), dtype=kernel.dtype)
        pad[i:i + 2 * r + 1, j:j + 2 * r + 1] = kernel
        return pad[r:r + H, r:r + W]

    def pose_index(self, theta: float, object_width: float) -> int:
        """Nearest pose of the bank (theta modulo pi)."""
        dt = np.abs(((self.poses[:, 0] - theta) + np.pi / 2) % np.pi - np.pi / 2)
        dw = np.abs(self.poses[:, 1] - object_width)
        return int(np.argmin(dt * 10 + dw))


def _window_of(bank: GraspFilterBank, img: np.ndarray):
    """(i0, j0, h, w, (bi0, bi1, bj0, bj1)) of the search window around img's occupied bbox,
    or None when img is empty."""
    rows = np.flatnonzero(img.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(img.any(axis=0))
    bi0, bi1, bj0, bj1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    r = bank.radius_px
    h = -(-(bi1 - bi0 + 2 * r) // 32) * 32
    w = -(-(bj1 - bj0 + 2 * r) // 32) * 32
    i0 = (bi0 + bi1) // 2 - h // 2
    j0 = (bj0 + bj1) // 2 - w // 2
    return i0, j0, h, w, (bi0, bi1, bj0, bj1)


def _crop(img: np.ndarray, i0: int, j0: int, h: int, w: int) -> np.ndarray:
    out = np.zeros((h, w), dtype=float)
    H, W = img.shape
    si0, sj0, si1, sj1 = max(i0, 0), max(j0, 0), min(i0 + h, H), min(j0 + w, W)
    if si1 > si0 and sj1 > sj0:
        out[si0 - i0:si1 - i0, sj0 - j0:sj1 - j0] = img[si0:si1, sj0:sj1]
    return out


def edge_responses(bank: GraspFilterBank, object_img: np.ndarray, threshold: float = None):
    """Normalised edge responses of every (x, y, theta, s) with the box centre inside the
    object's bounding box and within the arm's reach (GraspConfig.reach). Returns
    (GraspCandidates with obst = 1, window) keeping only edge >= threshold (GRASPQUALITYTH by
    default; pass -inf for all)."""
    th = bank.config.grasp_quality_th if threshold is None else threshold
    win = _window_of(bank, object_img)
    empty = GraspCandidates(*(np.zeros(0, dtype=int),) * 3, np.zeros(0), np.zeros(0))
    if win is None:
        return empty, None
    i0, j0, h, w, (bi0, bi1, bj0, bj1) = win
    maps = bank.correlate(_crop(object_img, i0, j0, h, w))
    maps = maps[:, bi0 - i0:bi1 - i0, bj0 - j0:bj1 - j0] / bank.edge_norm[:, None, None]
    p, di, dj = np.nonzero(maps >= th)
    ok = bank.reach_mask[di + bi0, dj + bj0]
    p, di, dj = p[ok], di[ok], dj[ok]
    edge = maps[p, di, dj]
    cand = GraspCandidates(p, di + bi0, dj + bj0, edge, np.ones_like(edge))
    return cand, win


def obstacle_weighted_area(bank: GraspFilterBank, obstacle_img: np.ndarray,
                           cand: GraspCandidates) -> np.ndarray:
    """dot(I_o, I_{f,o}) in (weighted) pixels at each candidate pose."""
    if len(cand) == 0 or not obstacle_img.any():
        return np.zeros(len(cand))
    a = bank.correlate_at(obstacle_img, bank.obst_filters, cand.pose, cand.i, cand.j)
    return np.clip(a, 0, None)


def find_grasps(bank: GraspFilterBank, object_img: np.ndarray,
                obstacle_img: Optional[np.ndarray] = None) -> GraspCandidates:
    """All poses that pass VALIDGRASP on object_img, with their obstacle responses against
    obstacle_img (1.0 when there is none)."""
    cand, _ = edge_responses(bank, object_img)
    if obstacle_img is not None and len(cand):
        a = obstacle_weighted_area(bank, obstacle_img, cand)
        cand.obst = np.clip(1.0 - a / bank.finger_area_px, 0.0, 1.0)
    return cand


def valid_grasp(bank: GraspFilterBank, object_img: np.ndarray, x: float, y: float,
                theta: float, object_width: float) -> tuple[bool, float]:
    """VALIDGRASP (Alg. 4) at one pose: response = dot(I_e, I_{f,e}) normalised; returns
    (response >= GRASPQUALITYTH, response). The pose is snapped to the bank and the grid."""
    p = bank.pose_index(theta, object_width)
    i, j = bank.grid.to_pixel(np.array([[x, y, 0.0]]))
    K = bank.place(bank.edge_filters[p], int(i[0]), int(j[0]))
    resp = float((K * object_img).sum() / bank.edge_norm[p])
    return resp >= bank.config.grasp_quality_th, resp


def fingertip_heights(bank: GraspFilterBank, cand: GraspCandidates, height_img: np.ndarray,
                      support_height_img: Optional[np.ndarray] = None) -> tuple:
    """(z_support, z_tip, z_edge) per candidate, m: the highest support under the two fingers
    (table z = 0); where the fingertips stop: tip_clearance above it, and at most max_pad_depth
    below z_edge; z_edge, the object's top at its lower edge (min over the two edge bands of
    the object's highest point in the band)."""
    z_support = np.zeros(len(cand))
    if support_height_img is not None and len(cand):
        z_support = np.maximum(0.0, bank.max_at(support_height_img, bank.finger_masks,
                                                cand.pose, cand.i, cand.j))
    tops = [bank.max_at(height_img, bank.band_masks[:, side], cand.pose, cand.i, cand.j)
            for side in (0, 1)] if len(cand) else [np.zeros(0)] * 2
    z_edge = np.minimum(tops[0], tops[1])
    z_tip = z_support + bank.config.tip_clearance
    if bank.config.max_pad_depth > 0:
        z_tip = np.maximum(z_tip, z_edge - bank.config.max_pad_depth)
    return z_support, z_tip, z_edge


def pad_contact(bank: GraspFilterBank, cand: GraspCandidates, height_img: np.ndarray,
                support_height_img: Optional[np.ndarray] = None) -> np.ndarray:
    """How far (m) the pads reach below the object's top at its lower edge, per candidate:
    z_edge - z_tip (fingertip_heights)."""
    if len(cand) == 0:
        return np.zeros(0)
    _, z_tip, z_edge = fingertip_heights(bank, cand, height_img, support_height_img)
    return z_edge - z_tip


def grasp_score(bank: GraspFilterBank, object_img: np.ndarray, cand: GraspCandidates,
                centre: Optional[np.ndarray] = None) -> np.ndarray:
    """Preference among valid grasps: edge + obstacle response - centroid_weight * distance (m)
    of the box centre from the object's centre: `centre` (a grid pixel (i, j), e.g. of the
    object's estimated full shape) or the centroid of object_img. A grasp near the centre
    carries the object without it pivoting between the pads."""
    if len(cand) == 0:
        return cand.edge + cand.obst
    if centre is None:
        ii, jj = np.nonzero(object_img)
        if len(ii) == 0:
            return cand.edge + cand.obst
        centre = (ii.mean(), jj.mean())
    d = np.hypot(cand.i - centre[0], cand.j - centre[1]) * bank.grid.resolution
    return cand.edge + cand.obst - bank.config.centroid_weight * d


def valid_grasp_obst(bank: GraspFilterBank, object_img: np.ndarray,
                     obstacle_img: np.ndarray, height_img: Optional[np.ndarray] = None,
                     support_height_img: Optional[np.ndarray] = None
                     ) -> tuple[bool, GraspCandidates]:
    """VALIDGRASPOBST (Alg. 5): is there a pose valid on object_img (edge >= GRASPQUALITYTH)
    whose obstacle response on obstacle_img is >= GRASPOBSTTH (and, given the object's height
    image, whose pads reach min_pad_contact below its top at both edges)? Returns (answer, the
    passing poses sorted best first: the firm ones (reaching_grasps) before the others, each by
    grasp_score)."""
    cand = find_grasps(bank, object_img, obstacle_img)
    ok = cand.take(cand.obst >= bank.config.grasp_obst_th)
    firm = np.zeros(len(ok), bool)
    if height_img is not None and len(ok):
        _, reach, firm = reaching_grasps(bank, ok, height_img, support_height_img)
        ok, firm = ok.take(reach), firm[reach]
    order = np.lexsort((-grasp_score(bank, object_img, ok), ~firm))
    ok = ok.take(order)
    return len(ok) > 0, ok


def reaching_grasps(bank: GraspFilterBank, cand: GraspCandidates, height_img: np.ndarray,
                    support_height_img: Optional[np.ndarray] = None) -> tuple:
    """The one test of how deep the pads get, for VALIDGRASPOBST and the planners' Scene:
    (pad_contact of each candidate, m; whether its pads reach min_pad_contact below the
    object's top at both edges; whether they also reach firm_pad_contact, a firm hold: every
    reaching grasp when firm_pad_contact is 0)."""
    contact = pad_contact(bank, cand, height_img, support_height_img)
    reach = contact >= bank.config.min_pad_contact
    return contact, reach, reach & (contact >= bank.config.firm_pad_contact)


def best_bbox(bank: GraspFilterBank, te_img: np.ndarray, others_img: np.ndarray):
    """*BBox (Eq. 2-3): among poses valid on T_e (VALIDGRASP on te_img, no obstacles), the one
    with least overlap with the other regions (weighted area of others_img under the obstacle
    filter). Ties go to the higher edge response. Returns (GraspCandidates of length 1 with
    obst = overlap in m^2 replaced by its response, overlap m^2), or (None, None)."""
    cand, _ = edge_responses(bank, te_img)
    if len(cand) == 0:
        return None, None
    a = obstacle_weighted_area(bank, others_img, cand)
    # Round to 1e-6 px so that float noise does not beat the tie-break.
    k = np.lexsort((-cand.edge, np.round(a, 6)))[0]
    best = cand.take(np.array([k]))
    best.obst = np.clip(1.0 - a[[k]] / bank.finger_area_px, 0.0, 1.0)
    return best, float(a[k] * bank.grid.resolution ** 2)


def overlap_with_pose(bank: GraspFilterBank, img: np.ndarray, pose: int, i: int, j: int) -> float:
    """Overlap (m^2) of an occupancy image with the (weighted) obstacle filter at one pose."""
    K = bank.place(bank.obst_filters[pose], i, j)
    return float((K * img).sum() * bank.grid.resolution ** 2)


def pose_footprint(bank: GraspFilterBank, pose: int, i: int, j: int) -> np.ndarray:
    """Bool grid image of the obstacle filter's support (gripper box + ring) at one pose."""
    return bank.place(bank.obst_filters[pose], i, j) > 0


# ------------------------------------------------------------------------------------------
# From a grid pose to a 3D grasp


def X_WG_top_down(x: float, y: float, z: float, theta: float) -> RigidTransform:
    """G at p_WG = (x, y, z): +z_G = -z_W (approach down), +y_G = (cos theta, sin theta, 0)
    (closing direction), +x_G = y_G x z_G."""
    c, s = np.cos(theta), np.sin(theta)
    R_WG = np.array([[-s, c, 0.0],
                     [c, s, 0.0],
                     [0.0, 0.0, -1.0]])
    return RigidTransform(RotationMatrix(R_WG), [x, y, z])


def make_grasp(bank: GraspFilterBank, cand: GraspCandidates, k: int,
               height_img: np.ndarray, support_height_img: Optional[np.ndarray] = None,
               contact: Optional[float] = None) -> Grasp:
    """The 3D grasp of candidate k of a region: the fingertips stop tip_clearance above the
    highest support (table z = 0, or the regions below given by support_height_img) under the
    two finger footprints, no deeper than max_pad_depth below the region's top
    (fingertip_heights), and G (the pad centre) is the gripper's tip_offset above them.
    height_img (the region's own heights) feeds Grasp.z_top and, unless the caller already has
    it (`contact`), Grasp.pad_contact."""
    cfg = bank.config
    p, i, j = int(cand.pose[k]), int(cand.i[k]), int(cand.j[k])
    theta, s = bank.poses[p]
    x, y = bank.grid.to_world_xy(i, j)
    box = pose_footprint(bank, p, i, j) & (height_img > 0)
    heights = height_img[box] if box.any() else height_img[height_img > 0]
    z_top = float(np.percentile(heights, 90)) if len(heights) else 0.0
    z_support, z_tip, z_edge = (float(v[0]) for v in fingertip_heights(
        bank, cand.take(np.array([k])), height_img, support_height_img))
    z = z_tip + bank.gripper.tip_offset
    return Grasp(
        X_WG=X_WG_top_down(float(x), float(y), z, float(theta)),
        width=float(min(s + 2 * cfg.clearance, bank.gripper.max_opening)),
        x=float(x), y=float(y), theta=float(theta), object_width=float(s),
        response=float(cand.edge[k]), obstacle_response=float(cand.obst[k]),
        z_top=z_top, z_support=z_support,
        pad_contact=float(contact if contact is not None else z_edge - z_tip),
        corners_W=bank.box_corners(float(x), float(y), float(theta), float(s)))
