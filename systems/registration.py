"""Target-shape estimation: ICP and the occlusion-aware TPS-RPM of Algorithm 3 (paper 000,
Section IV-C).

Frames: W world (z up, table top z = 0); B the template's own (bag) frame: origin at the centre
of the bag's bottom face, x along its length, y along its width, z up, top surface at
z = thickness. The template T is given in B; every estimate T_e is expressed in W.

Why the registration runs in the table plane (xy, yaw) and is lifted to 3D afterwards:
the camera looks straight down, so a region is a 2.5-D height map whose xy outline carries all
of the shape information, while its z is one layer height (the target's top). In 3D the
template's points are (nearly) coplanar, which makes the homogeneous matrix [1, v] of the TPS
affine part rank-deficient in z and leaves ICP's roll and pitch unconstrained; and 3D distances
from the target to an occluder lying on it include the layer gap (a bag's thickness, 4 cm > the
1.5 cm ADJREGIONDISTTH), so the paper's "close to an occluding region" tests would never fire
in metric 3D. In xy those tests mean what the paper intends. The 3D result takes z from the
nearest observed point of the region (the median top height where the target is hidden).

Parameters (Table I) in metres. T is the variance of the softassign Gaussian (m^2), so
lambda1 * T and lambda2 * T scale with the squared length exactly as the data term does: Table
I's lambda1 = 12, lambda2 = 0.01 mean the same as in Chui and Rangarajan's unit-normalised
coordinates with t0 = 0.001 m^2 ~ 0.3 bag-size^2 (sqrt(t0) = 3.2 cm), i.e. they are usable
as they are. t0 is not, in this pipeline: TPS-RPM starts from the ICP pose, which is good to
~1 cm; at sqrt(T) = 3.2 cm the soft means of a partly hidden outline are biased towards its
visible part and the template contracts onto it before the temperature drops, and the points
the d1 > d2 rule holds (m_ai = 0) have nothing pulling them back. Default t0 = 1e-4
(sqrt = 1 cm); t0 = TABLE_I_T0 stays selectable and scripts/eval_registration.py shows both.
lambda3: in the plane, y_a = c - lambda3 * n_hat with n_hat ~ +z (the occluder's top) has the
xy of c; only the xy part of n_hat enters, and only where c is an occluder's edge point
(under an occluder the nearest surface point is straight above: c has f(v_a)'s xy, no push,
so a held point does not creep).

Deviation (RegistrationConfig.occluded_target, default "icp"; the paper's rule is "occluder"):
the rows the d1 > d2 rule zeroes keep the same m_ai = 0, but their target is y_a = v_a, the
point's ICP-initialised position, instead of c - lambda3 * n_hat. Why: the fixed set lacks
the target's boundary within ADJREGIONDISTTH of an occluder (line 2), so the template's
outline points in that 15 mm band of *visible* target also satisfy d1 > d2; with y_a = c they
are pulled onto the occluder's edge, and where that edge crosses the bag at a slant the
estimate pinches inwards there (visible true points next to the occluder end up farther from
T_e than ICP leaves them). Holding them at the ICP estimate (which the paper's TPS-RPM starts
from, line 7) keeps what the rule intends, that hidden and edge points are not pulled onto the
visible part, without that pinch; the visible part still bends freely. Holding each such row
at its current f(v_a) instead (no anchor) is not offered: the held points then drift with the
visible part's deformation.
scripts/eval_registration.py measures both rules (config "paper_y_a" is the paper's) against
ICP and plain TPS-RPM, on synthetic bent bags and on simulated piles, with and without
occlusion; its "done-when checks" block gives the figures. Table I's lambda1 = 12 is used as
it is.
The outlier clusters (Chui and Rangarajan: at the centroids, at the initial temperature) keep
Table I's t0 whatever the start temperature.

The parts: systems/templates.py (T), systems/tps_rpm.py (TPS-RPM with the paper's occlusion
modification, hand-written because no library provides it: deterministic annealing,
softassign with outlier row/column via Sinkhorn scaling, thin-plate-spline solve in Chui and
Rangarajan's QR form), systems/rigid_xy.py (the rigid stage: Open3D's FPFH, RANSAC and ICP
through systems/rigid_registration.py), systems/occluded_warp.py (the TPS-RPM stage of
Algorithm 3 with its occluder field), systems/geometry2d.py (transforms and footprints in the
plane). This module holds the config, the estimate, Algorithm 3 and the Drake system.
"""

import time

import numpy as np

from pile_retrieval.systems.geometry2d import apply_xy, downsample_xy, footprint_on_grid
from pile_retrieval.systems.occluded_warp import warp_by_tps_rpm
from pile_retrieval.systems.registration_config import (
    METHODS,
    RegistrationConfig,
    check_registration_config,
)
from pile_retrieval.systems.registration_error import RegistrationError
from pile_retrieval.systems.rigid_xy import rigid_register_xy
from pile_retrieval.systems.segmentation_types import Region, Segmentation, on_image_edge
from pile_retrieval.systems.segmenter_config import ADJ_REGION_DIST_TH
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.target_estimate import TargetEstimate
from pile_retrieval.systems.templates import Template, outline_from_points_xy
from pile_retrieval.systems.user_estimator import UserEstimator

# ---------------------------------------------------------------------------------------------
# Algorithm 3


def _finite_rows(p) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if p.size == 0:
        return np.zeros((0, 3))
    p = p.reshape(-1, p.shape[-1])
    return p[np.all(np.isfinite(p), axis=1)]


def _lift(xy: np.ndarray, region_pts: np.ndarray, radius: float) -> np.ndarray:
    """z for estimate points: the nearest region point's within `radius`, else the median."""
    from scipy.spatial import cKDTree

    z_med = float(np.median(region_pts[:, 2]))
    dist, idx = cKDTree(region_pts[:, :2]).query(xy, distance_upper_bound=radius)
    ok = np.isfinite(dist)
    z = np.full(len(xy), z_med)
    z[ok] = region_pts[idx[ok], 2]
    return np.column_stack([xy, z])


def _no_estimate(
    message: str, grid: TableGrid | None, t_start: float | None = None
) -> TargetEstimate:
    """A TargetEstimate without a shape (method "none"), with an empty footprint on `grid`."""
    return TargetEstimate(
        method="none",
        message=message,
        footprint=np.zeros(grid.shape, bool) if grid else None,
        elapsed_ms=0.0 if t_start is None else 1e3 * (time.perf_counter() - t_start),
    )


def _observed_target(target: Region, cfg: RegistrationConfig) -> tuple:
    """Algorithm 3's input from the target region r: (pts, bnd_xy, why). pts are r's finite
    points near its top (within top_band below its median height), bnd_xy its boundary B(r)
    in the plane thinned to boundary_spacing (the outline of pts where r brings no usable
    boundary); `why` says why there can be no estimate, "" when there can. Boundary points on
    the image's edge are dropped: there the view ends, not the bag."""
    pts = _finite_rows(target.points)
    if pts.shape[1:] != (3,) or len(pts) < 3:
        return (
            pts,
            None,
            (f"no estimate: the target region has {len(pts)} finite points (need >= 3)"),
        )
    bnd = np.asarray(target.boundary, float)
    px = target.boundary_pixels
    if px is not None and len(px) == len(bnd) and len(bnd) and target.mask is not None:
        h, w = target.mask.shape
        px = np.asarray(px)
        if px[:, 0].max() < h and px[:, 1].max() < w:  # pixels of this mask's image
            bnd = bnd[~on_image_edge(px, (h, w))]
    bnd = _finite_rows(bnd)
    if cfg.top_band > 0:
        # The visible top lies at one layer height; pixels far below it (table or side faces
        # that the segmenter gave to the region) would pull the outline outwards.
        z_min = float(np.median(pts[:, 2])) - cfg.top_band
        pts = pts[pts[:, 2] >= z_min]
        if bnd.shape[1:] == (3,):
            bnd = bnd[bnd[:, 2] >= z_min]
    if bnd.shape[1:] != (3,) or len(bnd) < 3:
        bnd_xy = outline_from_points_xy(
            pts[:, :2], 0.5 * cfg.boundary_spacing, cfg.boundary_spacing
        )
    else:
        bnd_xy = downsample_xy(bnd[:, :2], cfg.boundary_spacing)
    if len(bnd_xy) < 3:
        return pts, bnd_xy, f"no estimate: {len(bnd_xy)} boundary points (need >= 3)"
    sv = np.linalg.svd(bnd_xy - bnd_xy.mean(axis=0), compute_uv=False)
    if sv[0] < 1e-9:
        return pts, bnd_xy, "no estimate: the target's boundary points coincide"
    return pts, bnd_xy, ""


def _is_collinear(bnd_xy: np.ndarray) -> bool:
    """Whether the boundary points lie (nearly) on a line: then only a rigid fit is defined,
    and the pose along the line is ambiguous."""
    sv = np.linalg.svd(bnd_xy - bnd_xy.mean(axis=0), compute_uv=False)
    return bool(sv[1] < 1e-3 * sv[0])


def _occluding_points(others: list, above: list | None, cfg: RegistrationConfig) -> tuple:
    """(direct, occluding) points of the other regions. `direct` filter the fixed set (line 2):
    the regions on top of r (the indices `above`), or all of them when that is unknown or
    filter_regions is "all". `occluding` are the point set of the d1 > d2 rule: all other
    regions ({R} - {r}), or the direct ones with occluders="on_top"."""
    others_pts = [_finite_rows(r.points) for r in others]
    direct = (
        list(range(len(others))) if (above is None or cfg.filter_regions == "all") else list(above)
    )
    occ_idx = list(range(len(others))) if cfg.occluders == "all" else direct
    direct_pts = np.concatenate([others_pts[i] for i in direct] + [np.zeros((0, 3))])
    occ_pts = np.concatenate([others_pts[i] for i in occ_idx] + [np.zeros((0, 3))])
    return direct_pts, occ_pts


def _fixed_set(bnd_xy: np.ndarray, direct_pts: np.ndarray, adj_region_dist_th: float) -> np.ndarray:
    """Line 2: the boundary points of r farther than ADJREGIONDISTTH (adj_region_dist_th, in
    xy) from every directly occluding point. Next to an occluder r's boundary is where the
    occluder ends, not where the target does, so those points are no evidence of the target's
    outline."""
    if not len(direct_pts):
        return bnd_xy
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(direct_pts[:, :2]).query(bnd_xy, distance_upper_bound=adj_region_dist_th)
    return bnd_xy[~np.isfinite(dist)]


def _method_to_run(
    method: str, n_fixed: int, collinear: bool, cfg: RegistrationConfig, notes: list
) -> str:
    """Line 3: rigid ICP when fewer than TPSMINPOINTSTH fixed points remain (or the boundary
    is a line), else the TPS method asked for ("auto": the modified TPS-RPM). Says why in
    `notes` when it falls back."""
    run = "modified_tps_rpm" if method == "auto" else method
    if run != "icp" and (n_fixed < cfg.tps_min_points_th or collinear):
        notes.append(
            "ICP"
            if collinear
            else f"{n_fixed} filtered boundary points < TPSMINPOINTSTH {cfg.tps_min_points_th}: ICP"
        )
        run = "icp"
    return run


def register_target(
    template: Template,
    target: Region,
    others: list,
    on_top: list | None = None,
    cfg: RegistrationConfig = RegistrationConfig(),
    method: str = "auto",
    grid: TableGrid | None = None,
    view_xy: np.ndarray | None = None,
    adj_region_dist_th: float = ADJ_REGION_DIST_TH,
) -> TargetEstimate:
    """Algorithm 3: T_e for the target region r given the other regions (the occluding point
    set {R} - {r}) and the indices into `others` of those lying on top of r (None: unknown,
    all others count as directly occluding); view_xy (Segmentation.view_at the target's
    height) is the part in view: the template may go on beyond it where r is cut by the
    image's edge; adj_region_dist_th is the segmenter's ADJREGIONDISTTH (line 2).

    method: "auto" (the paper: ICP if fewer than TPSMINPOINTSTH filtered boundary points
    remain, else ICP-initialised modified TPS-RPM), "icp" (rigid only), "tps_rpm" (plain
    TPS-RPM, same filtered fixed set and ICP start, without the d1 > d2 rule) or
    "modified_tps_rpm" (as auto; named for evaluations). The TPS methods fall back to ICP under
    the TPSMINPOINTSTH switch; TargetEstimate.method says what ran."""
    t_start = time.perf_counter()
    check_registration_config(cfg)
    if method not in METHODS:
        raise RegistrationError(f"method is {method!r}; allowed values: {', '.join(METHODS)}")
    pts, bnd_xy, why = _observed_target(target, cfg)  # line 1: B(r)
    if why:
        return _no_estimate(why, grid, t_start)
    collinear = _is_collinear(bnd_xy)
    notes = (
        ["collinear boundary: rigid fit only, pose along the line is ambiguous"]
        if collinear
        else []
    )
    direct_pts, occ_pts = _occluding_points(others, on_top, cfg)
    fixed = _fixed_set(bnd_xy, direct_pts, adj_region_dist_th)  # line 2
    # Lines 4 and 7: the rigid stage (RANSAC + ICP), which both branches need: ICP's answer, or
    # TPS-RPM's start. On the filtered boundary when there is enough of it.
    icp_src = fixed if len(fixed) >= cfg.tps_min_points_th else bnd_xy
    support = np.concatenate([pts[:, :2], occ_pts[:, :2]])
    X_WB, _ = rigid_register_xy(template, icp_src, pts[:, :2], support, cfg, view_xy)
    run = _method_to_run(method, len(fixed), collinear, cfg, notes)  # line 3
    outline_xy = apply_xy(X_WB, template.outline)  # V := B(T), ICP-aligned (line 8)
    all_xy = apply_xy(X_WB, template.points[:, :2])
    run, all_xy, outline_xy, n_occ = warp_by_tps_rpm(  # lines 8-13
        run, template, pts, occ_pts, fixed, outline_xy, all_xy, view_xy, cfg, notes
    )
    est = TargetEstimate(
        points=_lift(all_xy, pts, cfg.lift_radius),
        outline=_lift(outline_xy, pts, cfg.lift_radius),
        footprint=footprint_on_grid(outline_xy, grid) if grid is not None else None,
        method=run,
        message="; ".join(notes),
        X_WB_xy=X_WB,
        n_fixed=len(fixed),
        n_occluded=n_occ,
    )
    est.elapsed_ms = 1e3 * (time.perf_counter() - t_start)
    return est


def estimate_from_segmentation(
    template: Template,
    seg: Segmentation,
    cfg: RegistrationConfig = RegistrationConfig(),
    method: str = "auto",
    grid: TableGrid | None = None,
) -> TargetEstimate:
    """register_target on a Segmentation: r = regions[target_index], the others are all the
    other regions; on_top[target_index] (when present) names the directly occluding ones, and
    ADJREGIONDISTTH is the segmentation's."""
    if seg is None or seg.target_index is None:
        return _no_estimate("no estimate: the target is not segmented", grid)
    t = seg.target_index
    if not 0 <= t < len(seg.regions):
        return _no_estimate(
            f"no estimate: Segmentation.target_index {t} is outside 0..{len(seg.regions) - 1}", grid
        )
    others = [r for k, r in enumerate(seg.regions) if k != t]
    remap = {k: (k if k < t else k - 1) for k in range(len(seg.regions)) if k != t}
    on_top = None
    if seg.on_top is not None and t in seg.on_top:
        on_top = [remap[k] for k in seg.on_top[t] if k in remap]
    pts = _finite_rows(seg.regions[t].points)
    view = seg.view_at(float(np.median(pts[:, 2]))) if pts.ndim == 2 and len(pts) else None
    return register_target(
        template, seg.regions[t], others, on_top, cfg, method, grid, view, seg.adj_region_dist_th
    )


# ---------------------------------------------------------------------------------------------
# The Drake system


class TargetShapeEstimator(UserEstimator):
    """Input "segmentation" (abstract Segmentation); output "target_estimate" (abstract
    TargetEstimate), computed on demand (cached until the segmentation changes; the port
    plumbing of systems.user_estimator.UserEstimator): estimate_from_segmentation.

    Constructor: a Template, or a bag size [length, width, thickness] (m); the config; the
    TableGrid of the footprint; the method (see register_target)."""

    def __init__(
        self,
        template: Template | None = None,
        bag_size=None,
        config: RegistrationConfig = RegistrationConfig(),
        grid: TableGrid = TableGrid(),
        method: str = "auto",
    ):
        check_registration_config(config)
        if method not in METHODS:
            raise RegistrationError(
                f"TargetShapeEstimator method is {method!r}; allowed values: {', '.join(METHODS)}"
            )
        super().__init__(bag_size=bag_size, config=config, grid=grid, template=template)
        self._method = method

    def estimate(self, segmentation: Segmentation) -> TargetEstimate:
        return estimate_from_segmentation(
            self.template, segmentation, self.config, self._method, self.grid
        )
