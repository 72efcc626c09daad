"""The gripper filters of grasp validity (paper 000, Section IV-D, GENERATEGRIPPERFILTER and
GENERATEOBSTFILTER, Fig. 3), their bank over (theta, object width) and its config (GraspConfig).

The filters are kernels on the fixed top-down TableGrid (systems/table_grid.py), drawn from the
gripper's own geometry; systems/grasping.py correlates them with occupancy images.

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

import numpy as np
import scipy.fft as sfft

from pile_retrieval.models.robot import TOP_DOWN_REACH, GripperGeometry
from pile_retrieval.systems import checks
from pile_retrieval.systems.geometry2d import rectangle_corners
from pile_retrieval.systems.table_grid import TableGrid

# Deepest GraspConfig.yield_depth, m: the thinnest sensible bean bag (a finger pressing deeper
# would reach through a neighbour to the table).
MAX_YIELD_DEPTH = 0.03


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
    # another pushes it down and out, so shallow grasps over a lower bag slip more often.
    firm_pad_contact: float = 0.015
    # Fingertips stop this far above the highest support under the fingers, m.
    tip_clearance: float = 0.01
    # ... and no deeper than this below the object's top (at the lower of its two edges), m:
    # the thickest bag the robot expects; an episode takes at most the thickest bag its pile
    # may hold (Scenario.planner_config). Beside a bag lying on others the camera sees the
    # table under the fingers; deeper, the pads would squeeze the bags hidden under it too and
    # carry them off, a target among them. 0 disables.
    max_pad_depth: float = 0.05
    # How far a fingertip may press down into a soft neighbour beside the grasped region, m
    # (Scene.yielding: bean bags give way under a finger, so a bag flush between others can
    # still be grasped across them; the arm presses a lumped bag 6-7 mm at most). 0 disables
    # yielding grasps.
    yield_depth: float = 0.01
    # Sub-samples per pixel side when rasterising the filters (anti-aliasing).
    supersample: int = 4
    # Where a grasp may be: the box centre's distance from the robot base's axis, m (the
    # arm's top-down reach, models.robot.TOP_DOWN_REACH). Poses outside are never valid.
    reach: list[float] = field(default_factory=lambda: list(TOP_DOWN_REACH))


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


def _kernel_uv(
    theta: float,
    cfg: GraspConfig,
    g: GripperGeometry,
    resolution: float,
    radius_px: int | None,
    ss: int,
):
    """_box_uv of a kernel of the bank's radius (radius_px, or the one cfg and g give)."""
    r = _radius_px(cfg, g, resolution) if radius_px is None else radius_px
    return _box_uv(theta, r, resolution, ss)


def generate_gripper_filter(
    theta: float,
    object_width: float,
    cfg: GraspConfig,
    g: GripperGeometry,
    resolution: float,
    radius_px: int | None = None,
) -> np.ndarray:
    """GENERATEGRIPPERFILTER: the (K, K) edge kernel I_{f,e} for closing direction theta and an
    object of width object_width (see the module docstring for its layout). Placement at (x, y)
    is done by correlation, so the kernel is centred."""
    u, v = _kernel_uv(theta, cfg, g, resolution, radius_px, cfg.supersample)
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


def generate_obst_filter(
    theta: float,
    object_width: float,
    cfg: GraspConfig,
    g: GripperGeometry,
    resolution: float,
    radius_px: int | None = None,
) -> np.ndarray:
    """GENERATEOBSTFILTER: the (K, K) non-negative penalty kernel I_{f,o}: 1 inside the gripper
    box (between and under the fingers at opening object_width + 2 * clearance), and
    obst_padding_weight in a ring of obst_padding around it."""
    u, v = _kernel_uv(theta, cfg, g, resolution, radius_px, cfg.supersample)
    au, av = np.abs(u), np.abs(v)
    fo = _finger_out(object_width / 2, cfg, g)
    hw = g.pad_width / 2
    box = (au <= fo) & (av <= hw)
    ring = ~box & (au <= fo + cfg.obst_padding) & (av <= hw + cfg.obst_padding)
    w = box * 1.0 + ring * cfg.obst_padding_weight
    return w.mean(axis=(2, 3))


def finger_filter(
    theta: float,
    object_width: float,
    cfg: GraspConfig,
    g: GripperGeometry,
    resolution: float,
    radius_px: int | None = None,
) -> np.ndarray:
    """Bool (K, K) footprint of the two fingers (where they descend)."""
    u, v = _kernel_uv(theta, cfg, g, resolution, radius_px, 1)
    au, av = np.abs(u[..., 0, 0]), np.abs(v[..., 0, 0])
    a = object_width / 2
    return (au >= a + cfg.clearance) & (au <= _finger_out(a, cfg, g)) & (av <= g.pad_width / 2)


def edge_band_masks(
    theta: float,
    object_width: float,
    cfg: GraspConfig,
    g: GripperGeometry,
    resolution: float,
    radius_px: int | None = None,
) -> np.ndarray:
    """Bool (2, K, K): the edge band inside the +u finger and inside the -u finger."""
    u, v = _kernel_uv(theta, cfg, g, resolution, radius_px, 1)
    u, av = u[..., 0, 0], np.abs(v[..., 0, 0])
    a = object_width / 2
    in_pad = av <= g.pad_width / 2
    return np.stack(
        [in_pad & (u >= a - cfg.edge_band) & (u < a), in_pad & (-u >= a - cfg.edge_band) & (-u < a)]
    )


# ------------------------------------------------------------------------------------------
# The filter bank


def check_grasp_config(cfg: GraspConfig, g: GripperGeometry) -> None:
    """Raises systems.checks.ConfigError naming the first bad GraspConfig field."""
    checks.require(cfg.num_thetas >= 1, "num_thetas", cfg.num_thetas, "an integer >= 1")
    checks.at_least(
        cfg, ("min_object_width", "edge_band", "edge_tolerance", "supersample"), 0.0, strict=True
    )
    checks.at_least(
        cfg,
        (
            "clearance",
            "padding",
            "obst_padding",
            "min_pad_contact",
            "firm_pad_contact",
            "tip_clearance",
            "centroid_weight",
            "max_pad_depth",
        ),
        0.0,
    )
    checks.in_range(cfg, "yield_depth", 0.0, MAX_YIELD_DEPTH)
    checks.require(
        cfg.max_pad_depth == 0
        or cfg.max_pad_depth >= max(cfg.min_pad_contact, cfg.firm_pad_contact),
        "max_pad_depth",
        cfg.max_pad_depth,
        f"0 (off) or at least min_pad_contact and firm_pad_contact "
        f"({max(cfg.min_pad_contact, cfg.firm_pad_contact)})",
    )
    checks.require(
        cfg.min_object_width >= 2 * cfg.edge_band,
        "min_object_width",
        cfg.min_object_width,
        f">= 2 * edge_band = {2 * cfg.edge_band}",
    )
    checks.require(
        max_object_width(cfg, g) >= cfg.min_object_width,
        "clearance",
        cfg.clearance,
        f"at most (gripper max_opening {g.max_opening} - min_object_width "
        f"{cfg.min_object_width}) / 2",
    )
    for name in ("grasp_quality_th", "grasp_obst_th"):
        checks.in_range(cfg, name, 0.0, 1.0)
    checks.require(
        len(cfg.reach) == 2 and 0 <= cfg.reach[0] < cfg.reach[1],
        "reach",
        cfg.reach,
        "two distances 0 <= near < far, m",
    )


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
        self.edge_filters = np.stack(
            [generate_gripper_filter(t, s, cfg, g, res, r) for t, s in self.poses]
        )
        self.obst_filters = np.stack(
            [generate_obst_filter(t, s, cfg, g, res, r) for t, s in self.poses]
        ).astype(np.float32)
        self.finger_masks = np.stack([finger_filter(t, s, cfg, g, res, r) for t, s in self.poses])
        # The two edge bands (object side of each finger), for the pad-contact check.
        self.band_masks = np.stack([edge_band_masks(t, s, cfg, g, res, r) for t, s in self.poses])
        # Normalisers (see the module docstring).
        self.edge_norm = np.clip(self.edge_filters, 0, None).sum(axis=(1, 2))
        self.finger_area_px = g.finger_thickness * g.pad_width / res**2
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
                self.edge_filters[:, ::-1, ::-1].astype(np.float32), s=shape, workers=-1
            )
        return shape

    def correlate(self, window: np.ndarray) -> np.ndarray:
        """Correlation of an (h, w) window with every edge filter: (P, h, w), 'same' alignment
        (response at pixel (i, j) = sum_d K[d] window[(i, j) + d])."""
        h, w = window.shape
        shape = self.window_shape(h, w)
        F = sfft.rfft2(window.astype(np.float32), s=shape, workers=-1)
        full = sfft.irfft2(self._fft_cache[shape] * F[None], s=shape, workers=-1)
        r = self.radius_px
        return full[:, r : r + h, r : r + w]

    def max_at(
        self,
        img: np.ndarray,
        masks: np.ndarray,
        pose: np.ndarray,
        i: np.ndarray,
        j: np.ndarray,
        empty: float = 0.0,
    ) -> np.ndarray:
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

    def correlate_at(
        self,
        img: np.ndarray,
        filters: np.ndarray,
        pose: np.ndarray,
        i: np.ndarray,
        j: np.ndarray,
        chunk: int = 2048,
    ) -> np.ndarray:
        """sum_d filters[pose][d] * img[(i, j) + d] at a list of poses and grid pixels (the
        sparse counterpart of correlate, for the few poses that pass VALIDGRASP)."""
        r = self.radius_px
        K = 2 * r + 1
        pad = np.pad(img.astype(np.float32), r)
        views = np.lib.stride_tricks.sliding_window_view(pad, (K, K))
        out = np.empty(len(pose))
        for s0 in range(0, len(pose), chunk):
            sl = slice(s0, s0 + chunk)
            out[sl] = np.einsum(
                "nab,nab->n", views[i[sl], j[sl]], filters[pose[sl]].astype(np.float32, copy=False)
            )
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
        pad[i : i + 2 * r + 1, j : j + 2 * r + 1] = kernel
        return pad[r : r + H, r : r + W]

    def pose_index(self, theta: float, object_width: float) -> int:
        """Nearest pose of the bank (theta modulo pi)."""
        dt = np.abs(((self.poses[:, 0] - theta) + np.pi / 2) % np.pi - np.pi / 2)
        dw = np.abs(self.poses[:, 1] - object_width)
        return int(np.argmin(dt * 10 + dw))
