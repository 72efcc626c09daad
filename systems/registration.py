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
visible part's deformation, which did better on the simulated piles and worse on the
synthetic bags.
scripts/eval_registration.py measures both rules (config "paper_y_a" is the paper's) against
ICP and plain TPS-RPM, on synthetic bent bags and on simulated piles, with and without
occlusion; its "done-when checks" block gives the current figures. Table I's lambda1 = 12 is
kept: the evaluation's figures moved little with other values.
The outlier clusters (Chui and Rangarajan: at the centroids, at the initial temperature) keep
Table I's t0 whatever the start temperature.

Hand-written here, because no library provides them: TPS-RPM with the paper's occlusion
modification (deterministic annealing, softassign with outlier row/column via Sinkhorn
scaling, thin-plate-spline solve in Chui and Rangarajan's QR form). Open3D does the rigid part
(FPFH features, RANSAC, ICP); scipy the KD-trees and the distance transform; OpenCV the
outline contours and polygon fill.
"""

import math
import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from pile_retrieval.systems import checks
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.camera import in_convex_polygon
from pile_retrieval.systems.on_top_graph import ADJ_REGION_DIST_TH
from pile_retrieval.systems.segmentation_types import Region, Segmentation, on_image_edge
from pile_retrieval.systems.table_grid import TableGrid

# Table I's initial temperature (m^2), selectable as RegistrationConfig(t0=TABLE_I_T0).
TABLE_I_T0 = 0.001
METHODS = ("auto", "icp", "tps_rpm", "modified_tps_rpm")


@dataclass
class TargetEstimate:
    """T_e: the estimated full shape of the target."""
    # (N, 3) points of T_e in W (its top surface / outline).
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # Footprint on systems.table_grid.TableGrid (bool image, grid.shape), or None.
    footprint: Optional[np.ndarray] = None
    # Which method produced it: "icp", "tps_rpm", "modified_tps_rpm", "model_icp" (an object's
    # mesh posed on its region, systems/object_pose.py), or "none" (no estimate).
    method: str = "none"
    # Why there is no estimate, or notes on the fit.
    message: str = ""
    # (M, 3) ordered closed outline of T_e in W (the warped template outline).
    outline: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # 3x3 homogeneous 2D transform X_WB (template frame B -> W, xy and yaw) found by the rigid
    # stage (ICP); the TPS warp starts from it. None without an estimate.
    X_WB_xy: Optional[np.ndarray] = None
    # Number of filtered boundary points of r (Alg. 3 line 2) that were the fixed set.
    n_fixed: int = 0
    # Rows of M zeroed by the d1 > d2 rule in the last TPS iteration (modified TPS-RPM only).
    n_occluded: int = 0
    # Wall time of the registration, milliseconds.
    elapsed_ms: float = 0.0
    # A household object target (systems/object_pose.py): the estimated pose of its mesh
    # frame O in W (4x4), and the fraction of the region's points the posed model explains.
    X_WO: Optional[np.ndarray] = None
    fitness: float = 0.0


@dataclass
class RegistrationConfig:
    """Parameters of Algorithm 3. Defaults are the paper's Table I where it gives one; lengths
    in metres, temperatures in square metres (T is the variance of the softassign Gaussian)."""
    # ADJREGIONDISTTH (Table I), m: boundary points of r closer than this in xy to a directly
    # occluding region are dropped from the fixed set (Alg. 3 line 2).
    adj_region_dist_th: float = ADJ_REGION_DIST_TH
    # TPSMINPOINTSTH (Table I): with fewer filtered boundary points rigid ICP runs (line 3).
    tps_min_points_th: int = 15
    # t_0, m^2: initial temperature. Table I says 0.001 (sqrt = 3.2 cm); the default here is
    # 1e-4 (sqrt = 1 cm), see TABLE_I_T0 and the note in the module docstring.
    t0: float = 1e-4
    # Final temperature, m^2 (not in Table I): sqrt = 5 mm, the boundary spacing, as Chui and
    # Rangarajan stop near the squared point spacing.
    t_final: float = 2.5e-5
    # lambda_1 (Table I): bending regularisation, used as lambda1 * T (annealed).
    lambda1: float = 12.0
    # lambda_2 (Table I): affine regularisation (linear part towards the ICP pose), * T.
    lambda2: float = 0.01
    # lambda_3 (Table I), m: y_a = c - lambda3 * n_hat for a movable point nearer an occluder.
    lambda3: float = 0.0098
    # annealRate (Table I): T <- annealRate * T after each temperature.
    anneal_rate: float = 0.98
    # Temperature of the outlier clusters (Chui and Rangarajan keep them at the initial
    # temperature; here Table I's t0, so that a lower start temperature does not make the
    # centroid's outlier cluster compete with real matches), m^2.
    outlier_temperature: float = 0.001
    # y_a of a row with outlier mass: "hold" (Chui and Rangarajan's y_a = sum_i m_ai x_i with
    # the outlier share m_a,K+1 keeping f(v_a): y_a = sum_i m_ai x_i + m_a,K+1 f(v_a)) or
    # "normalise" (y_a = sum_i m_ai x_i / sum_i m_ai, as many implementations do; it pulls
    # unmatched points onto the nearest fixed ones).
    outlier_target: str = "hold"
    # Correspondence/transform updates per temperature (NUMITERATIONS = this x temperatures).
    iterations_per_temperature: int = 1
    # Cap on the number of temperatures (a safety cap; the schedule needs ~183 at 0.98).
    max_temperatures: int = 2000
    # Sinkhorn normalisation: iteration cap and relative tolerance on the column scales.
    sinkhorn_max_iterations: int = 30
    sinkhorn_tol: float = 1e-3
    # Spacing of boundary points (template outline and region boundary), m.
    boundary_spacing: float = 0.005
    # Rigid stage (Open3D): RANSAC on FPFH features of the outline (extruded into a short
    # ribbon so that normals and FPFH are defined), then point-to-point ICP.
    # Height of the ribbon the 2D outlines are extruded to, m.
    ribbon_height: float = 0.01
    # Normal estimation and FPFH radii, m.
    normal_radius: float = 0.012
    fpfh_radius: float = 0.03
    # RANSAC: inlier distance (m), iteration cap, confidence.
    ransac_distance: float = 0.008
    ransac_max_iterations: int = 5000
    ransac_confidence: float = 0.999
    # Initial yaws tried besides RANSAC's (evenly spaced), each with 9 bounding-box-aligned
    # translations; the best `icp_refinements` of them are refined by ICP.
    yaw_hypotheses: int = 72
    icp_refinements: int = 6
    # ICP: correspondence distances of the coarse and the fine pass (outlier rejection), m,
    # and the iteration cap of each pass.
    icp_coarse_distance: float = 0.03
    icp_fine_distance: float = 0.008
    icp_max_iterations: int = 40
    # Hypothesis score: boundary points within this distance of the template outline count
    # as inliers, m.
    score_inlier_distance: float = 0.006
    # Weight of the penalties (region outside T_e, T_e over free table) against the inlier
    # fraction when choosing among rigid hypotheses.
    score_penalty_weight: float = 1.0
    # Seed of Open3D's RANSAC.
    seed: int = 0
    # Region points (and boundary points) more than this below the region's median height
    # are dropped before registering, m (0: keep all).
    top_band: float = 0.025
    # Target y_a of a row zeroed by the d1 > d2 rule: "occluder" (the paper's c - lambda3 *
    # n_hat, c the occluding surface point nearest f(v_a)) or "icp" (v_a itself, the point's
    # ICP-initialised position; TPS-RPM starts from the ICP pose, so V is that estimate).
    occluded_target: str = "icp"
    # Which regions form the occluding point set of the d1 > d2 rule: "all" other regions
    # (as Algorithm 3's input {R} - {r}) or only those "on_top" of the target.
    occluders: str = "all"
    # Which regions count as directly occluding for line 2: "on_top" (Segmentation.on_top of
    # the target; all others when that key is missing) or "all".
    filter_regions: str = "on_top"
    # Resolution of the nearest-occluder lookup grid, m.
    occluder_grid_resolution: float = 0.002
    # T_e points take the z of the nearest region point within this xy radius, m; others the
    # region's median z.
    lift_radius: float = 0.008


class RegistrationError(ValueError):
    """Unusable registration input or config; the message names the field."""


def check_registration_config(cfg: RegistrationConfig) -> None:
    """Raises systems.checks.ConfigError naming the first bad field."""
    checks.at_least(cfg, ("adj_region_dist_th", "t0", "outlier_temperature", "t_final",
                          "lambda1", "boundary_spacing", "ribbon_height", "normal_radius",
                          "fpfh_radius", "ransac_distance", "icp_coarse_distance",
                          "icp_fine_distance", "occluder_grid_resolution"), 0.0, strict=True)
    checks.require(0.0 < cfg.anneal_rate < 1.0, "anneal_rate", cfg.anneal_rate, "(0, 1)")
    checks.require(cfg.t_final < cfg.t0, "t_final", cfg.t_final, f"below t0 = {cfg.t0}")
    checks.at_least(cfg, ("lambda2", "lambda3", "top_band", "lift_radius",
                          "score_inlier_distance", "score_penalty_weight"), 0.0)
    for name in ("iterations_per_temperature", "max_temperatures", "sinkhorn_max_iterations",
                 "icp_max_iterations", "ransac_max_iterations", "tps_min_points_th"):
        checks.require(getattr(cfg, name) >= 1, name, getattr(cfg, name), "an integer >= 1")
    for name in ("yaw_hypotheses", "icp_refinements"):
        checks.require(getattr(cfg, name) >= 0, name, getattr(cfg, name), "an integer >= 0")
    checks.choice(cfg, "outlier_target", ("normalise", "hold"))
    checks.choice(cfg, "occluded_target", ("occluder", "icp"))
    checks.choice(cfg, "occluders", ("all", "on_top"))
    checks.choice(cfg, "filter_regions", ("all", "on_top"))


# ---------------------------------------------------------------------------------------------
# Template T


@dataclass
class Template:
    """The target's known shape in its frame B."""
    # (N, 3) top-surface points in B (top at z = thickness).
    points: np.ndarray
    # (M, 2) ordered closed outline B(T) in B's xy (no repeated first point).
    outline: np.ndarray
    # Height of the top surface above B's origin, m.
    thickness: float


def _resample_closed(poly: np.ndarray, spacing: float) -> np.ndarray:
    """Points every `spacing` metres along a closed polyline (M, 2)."""
    seg = np.roll(poly, -1, axis=0) - poly
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = cum[-1]
    n = max(int(round(total / spacing)), 4)
    s = np.arange(n) * (total / n)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(poly) - 1)
    t = (s - cum[k]) / np.maximum(seg_len[k], 1e-12)
    return poly[k] + t[:, None] * seg[k]


def template_from_size(size, spacing: float = 0.005, corner_radius: float = 0.0,
                       surface_spacing: Optional[float] = None) -> Template:
    """T for a bag (box) of size (length x, width y, thickness z): a grid of top-surface points
    at `surface_spacing` (default `spacing`) plus the outline (a rectangle, optionally with
    rounded corners) at `spacing`, in B. The registration uses the outline only; the surface
    grid is what T_e's points are (evaluations use a finer one: evaluation/registration.py)."""
    size = np.asarray(size, dtype=float).ravel()
    if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise RegistrationError(f"template size must be 3 positive numbers, got {size.tolist()}")
    if not spacing > 0:
        raise RegistrationError(f"template spacing must be > 0, got {spacing}")
    L, W, H = size
    r = float(np.clip(corner_radius, 0.0, 0.5 * min(L, W)))
    hx, hy = 0.5 * L - r, 0.5 * W - r
    if r > 0:
        a = np.linspace(0, 0.5 * np.pi, 9)
        arcs = []
        for cx, cy, a0 in ((hx, hy, 0.0), (-hx, hy, 0.5 * np.pi), (-hx, -hy, np.pi),
                           (hx, -hy, 1.5 * np.pi)):
            arcs.append(np.stack([cx + r * np.cos(a0 + a), cy + r * np.sin(a0 + a)], axis=1))
        poly = np.concatenate(arcs)
    else:
        poly = np.array([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
    outline = _resample_closed(poly, spacing)
    if surface_spacing is not None:
        if not surface_spacing > 0:
            raise RegistrationError(f"template surface_spacing must be > 0, got {surface_spacing}")
        spacing = surface_spacing
    nx, ny = max(int(round(L / spacing)), 1), max(int(round(W / spacing)), 1)
    gx = (np.arange(nx) + 0.5) * (L / nx) - 0.5 * L
    gy = (np.arange(ny) + 0.5) * (W / ny) - 0.5 * W
    gx, gy = np.meshgrid(gx, gy)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    if r > 0:
        q = np.abs(grid) - [hx, hy]
        grid = grid[np.linalg.norm(np.maximum(q, 0), axis=1) <= r]
    top = np.concatenate([grid, outline])
    points = np.column_stack([top, np.full(len(top), H)])
    return Template(points=points, outline=outline, thickness=float(H))


def outline_from_points_xy(xy: np.ndarray, resolution: float, spacing: float,
                           close_px: int = 1) -> np.ndarray:
    """Ordered outer outline (M, 2) of a 2D point set: rasterise at `resolution`, close gaps,
    take OpenCV's largest outer contour, resample at `spacing`. Empty if < 3 points."""
    import cv2
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 3:
        return np.zeros((0, 2))
    lo = xy.min(axis=0) - 3 * resolution
    ij = np.floor((xy - lo) / resolution).astype(np.int64)
    shape = ij.max(axis=0) + 4
    img = np.zeros((shape[1], shape[0]), np.uint8)
    img[ij[:, 1], ij[:, 0]] = 255
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1,) * 2)
        img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, k)
    contours, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    c = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(float)
    poly = lo + (c + 0.5) * resolution
    if len(poly) < 3:
        return poly
    return _resample_closed(poly, spacing)


def template_from_mesh(vertices: np.ndarray, triangles: np.ndarray, spacing: float = 0.005,
                       X_BM: Optional[np.ndarray] = None) -> Template:
    """T for an object mesh (vertices in its frame M, z up; X_BM an optional 4x4 pose of M in
    B): the surface seen from above (the highest sampled point per `spacing` cell, via Open3D's
    uniform surface sampling) and the outline of its top-down silhouette. B's origin is put at
    the centre of the silhouette's bounding box on the mesh's lowest z."""
    import open3d as o3d
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(triangles, dtype=np.int32)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or f.ndim != 2 or f.shape[1] != 3:
        raise RegistrationError("template mesh needs (N, 3) vertices and (F, 3) triangles")
    if X_BM is not None:
        v = v @ np.asarray(X_BM)[:3, :3].T + np.asarray(X_BM)[:3, 3]
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v),
                                     o3d.utility.Vector3iVector(f))
    area = mesh.get_surface_area()
    n = int(np.clip(20 * area / spacing ** 2, 1000, 200000))
    pts = np.asarray(mesh.sample_points_uniformly(number_of_points=n).points)
    cell = np.floor(pts[:, :2] / spacing).astype(np.int64)
    order = np.lexsort((-pts[:, 2], cell[:, 1], cell[:, 0]))
    cs = cell[order]
    first = np.ones(len(cs), bool)
    first[1:] = np.any(cs[1:] != cs[:-1], axis=1)
    top = pts[order[first]]
    outline = outline_from_points_xy(pts[:, :2], spacing / 2, spacing)
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    centre = np.array([*(0.5 * (lo + hi)), pts[:, 2].min()])
    top = top - centre
    outline = outline - centre[:2]
    return Template(points=np.concatenate([top, np.column_stack(
        [outline, np.full(len(outline), top[:, 2].max())])]), outline=outline,
        thickness=float(top[:, 2].max()))


# ---------------------------------------------------------------------------------------------
# Small geometry helpers


def tps_kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2D thin-plate-spline kernel U(r) = r^2 log r between rows of a (N, 2) and b (K, 2)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    r2 = a @ (-2.0 * b.T)
    r2 += np.einsum("ij,ij->i", a, a)[:, None]
    r2 += np.einsum("ij,ij->i", b, b)[None, :]
    np.maximum(r2, 1e-300, out=r2)  # U(0) = 0: r2 log r2 -> 0
    u = np.log(r2)
    u *= r2
    u *= 0.5
    return u


def _rot2(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _h2(yaw: float, t) -> np.ndarray:
    X = np.eye(3)
    X[:2, :2] = _rot2(yaw)
    X[:2, 2] = t
    return X


def apply_xy(X: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Applies a 3x3 homogeneous 2D transform to (N, 2) points."""
    return xy @ X[:2, :2].T + X[:2, 2]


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
    ji = np.stack([(outline_xy[:, 0] - grid.x0) / grid.resolution - 0.5,
                   (outline_xy[:, 1] - grid.y0) / grid.resolution - 0.5], axis=1)
    pts = np.round(ji * (1 << shift)).astype(np.int32)
    cv2.fillPoly(img, [pts.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=shift)
    return img.astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    u = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / u) if u else 0.0


# ---------------------------------------------------------------------------------------------
# Nearest occluding point lookup (for the d1 > d2 rule)


class OccluderField:
    """The occluding surface seen from above, for the d1 > d2 rule: for any xy, the nearest
    point c of the occluders' top surface and the xy part of its normal n_hat. Precomputed on a
    grid with scipy's Euclidean distance transform, so the TPS-RPM inner loop does a table
    lookup instead of a KD-tree query.

    The occluders are treated as a surface (their points rasterised and closed over one cell),
    not as loose samples: under an occluder the nearest surface point lies straight above, so
    c has the query's own xy and d2 = 0; beside it, c is the nearest point of its outline.
    Treating them as samples would make c jump by up to half the sample spacing at every
    iteration, and the held points would random-walk."""

    def __init__(self, points: np.ndarray, normals: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, resolution: float):
        import cv2
        from scipy.ndimage import distance_transform_edt
        self.res = float(resolution)
        self.lo = np.asarray(lo, float)
        shape = np.maximum(np.ceil((np.asarray(hi) - self.lo) / self.res).astype(int), 1) + 1
        self.shape = (int(shape[0]), int(shape[1]))  # (nx, ny)
        self.empty = len(points) == 0
        if self.empty:
            return
        ij = np.floor((points[:, :2] - self.lo) / self.res).astype(np.int64)
        ok = np.all((ij >= 0) & (ij < shape), axis=1)
        if not ok.any():
            self.empty = True
            return
        rep = np.full(self.shape, -1, np.int64)
        rep[ij[ok, 0], ij[ok, 1]] = np.nonzero(ok)[0]
        occ = cv2.morphologyEx((rep >= 0).astype(np.uint8), cv2.MORPH_CLOSE,
                               np.ones((3, 3), np.uint8)).astype(bool)
        # Nearest occupied cell of every cell (itself when occupied), and the nearest sampled
        # point (for its normal).
        _, (ni, nj) = distance_transform_edt(~occ, return_indices=True)
        _, (ri, rj) = distance_transform_edt(rep < 0, return_indices=True)
        nearest_rep = rep[ri, rj][ni, nj].ravel()
        centre = self.lo + (np.stack([ni.ravel(), nj.ravel()], 1) + 0.5) * self.res
        self.inside = np.ascontiguousarray(occ.ravel())
        self.c = np.ascontiguousarray(centre)
        self.n = np.ascontiguousarray(normals[nearest_rep, :2])
        self.ny = self.shape[1]
        self.hi_ij = np.array(self.shape) - 1

    def nearest(self, xy: np.ndarray):
        """(c_xy, n_xy, squared xy distance d2^2) of the nearest occluding surface point to
        each xy (n_xy is zero where xy lies under an occluder)."""
        ij = np.floor((xy - self.lo) * (1.0 / self.res)).astype(np.int64)
        np.clip(ij, 0, self.hi_ij, out=ij)
        flat = ij[:, 0] * self.ny + ij[:, 1]
        inside = self.inside[flat]
        c = self.c[flat]
        n = self.n[flat]
        c[inside] = xy[inside]
        n[inside] = 0.0
        dd = xy - c
        return c, n, np.einsum("ij,ij->i", dd, dd)


def occluder_normals(points: np.ndarray, radius: float = 0.015) -> np.ndarray:
    """Open3D normals of the occluding points, oriented towards +z (the camera is above)."""
    import open3d as o3d
    if len(points) < 3:
        return np.tile([0.0, 0.0, 1.0], (len(points), 1))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=20))
    pc.orient_normals_to_align_with_direction(np.array([0.0, 0.0, 1.0]))
    n = np.asarray(pc.normals)
    bad = ~np.all(np.isfinite(n), axis=1)
    n[bad] = [0.0, 0.0, 1.0]
    return n


# ---------------------------------------------------------------------------------------------
# TPS-RPM (Chui and Rangarajan 2003) with the paper's occlusion modification


@dataclass
class TpsResult:
    # (N, 2) f(V): the warped movable points.
    fV: np.ndarray
    # (3, 2) affine part d (row 0 translation, rows 1-2 the linear map) of f(v) = [1 v] d + U w.
    d: np.ndarray
    # (N, 2) warp coefficients w.
    w: np.ndarray
    # (N, 2) the movable points V the spline is defined on.
    V: np.ndarray
    # Number of transformation updates (NUMITERATIONS) and of Sinkhorn sweeps in total.
    iterations: int = 0
    sinkhorn_sweeps: int = 0
    # Rows zeroed by the d1 > d2 rule in the last iteration.
    n_occluded: int = 0

    def transform(self, u: np.ndarray) -> np.ndarray:
        """f(u) for any (P, 2) points u."""
        return np.column_stack([np.ones(len(u)), u]) @ self.d + tps_kernel(u, self.V) @ self.w


class _SingleThreadBlas:
    """Runs numpy's OpenBLAS on one thread inside the block. TPS-RPM does hundreds of tiny
    matrix products, for which OpenBLAS's thread start-up costs more than the arithmetic (on a
    loaded machine with few cores it multiplies the registration's time). Found through
    /proc/self/maps and ctypes; does nothing where that fails."""
    _fns = None

    @classmethod
    def _load(cls):
        if cls._fns is None:
            import ctypes
            cls._fns = []
            try:
                with open("/proc/self/maps") as f:
                    libs = {ln.split()[-1] for ln in f if "openblas" in ln.lower()
                            and ln.rstrip().endswith(".so") or ".so." in ln and "openblas" in ln}
                for path in sorted(libs):
                    lib = ctypes.CDLL(path)
                    for pre in ("scipy_openblas_", "openblas_"):
                        for suf in ("64_", ""):
                            try:
                                get = getattr(lib, f"{pre}get_num_threads{suf}")
                                put = getattr(lib, f"{pre}set_num_threads{suf}")
                            except AttributeError:
                                continue
                            cls._fns.append((get, put))
                            break
                        else:
                            continue
                        break
            except OSError:
                cls._fns = []
        return cls._fns

    def __enter__(self):
        self._saved = []
        for get, put in self._load():
            self._saved.append((put, int(get())))
            put(1)
        return self

    def __exit__(self, *exc):
        for put, n in self._saved:
            put(n)
        return False


def _softassign(fV, X, Xm2T, xsq, x_c, T, cfg, occluders, b, buf, V0=None):
    """Lines 10-11 of Algorithm 3: the softassign (Sinkhorn scaling form, M = diag(a) K diag(b)
    is never formed; `buf` ends holding K) and the new fixed point set Y. Returns
    (Y, b, mod, number of modified rows, Sinkhorn sweeps); mod marks the d1 > d2 rows."""
    inv_T = 1.0 / T
    inv_t0 = 1.0 / cfg.outlier_temperature
    lam3 = cfg.lambda3
    tol = cfg.sinkhorn_tol
    n_occ = sweeps = 0
    mod = None
    c = n = None
    # Squared distances |f(v_a) - x_i|^2 (N, K) into the reused buffer.
    np.matmul(fV, Xm2T, out=buf)
    fsq = np.einsum("ij,ij->i", fV, fV)
    buf += fsq[:, None]
    buf += xsq
    if occluders is not None:
        d1sq = buf.min(axis=1)
        c, n, d2sq = occluders.nearest(fV)
        mod = d1sq > d2sq
        n_occ = int(mod.sum())
    # Softassign kernel (1/T) exp(-|x - f(v)|^2 / 2T) and the outlier column / row.
    buf *= -0.5 * inv_T
    np.exp(buf, out=buf)
    buf *= inv_T
    dc = fV - x_c
    # (+1e-300: a row or column without any mass still gets a finite Sinkhorn scale.)
    k_col = inv_t0 * np.exp(-0.5 * inv_t0 * np.einsum("ij,ij->i", dc, dc)) + 1e-300
    dr = X - fV.mean(axis=0)
    k_row = inv_t0 * np.exp(-0.5 * inv_t0 * np.einsum("ij,ij->i", dr, dr)) + 1e-300
    if n_occ:
        buf[mod] = 0.0  # the d1 > d2 rule: m_ai = 0 for all i
    # Sinkhorn: rows 1..N over K+1 columns, columns 1..K over N+1 rows (the outlier
    # row and column are not normalised: their scales stay 1). Warm-started b.
    for s in range(cfg.sinkhorn_max_iterations):
        a = 1.0 / (buf @ b + k_col)
        b_new = 1.0 / (a @ buf + k_row)
        sweeps += 1
        conv = np.max(np.abs(b_new - b) / b_new) < tol
        b = b_new
        if conv:
            break
    # New fixed point set Y.
    den = buf @ b
    if cfg.outlier_target == "hold":
        # y_a = sum_i m_ai x_i + m_a,K+1 f(v_a): the outlier share keeps the point in place.
        a = 1.0 / (den + k_col)
        Y = a[:, None] * (buf @ (b[:, None] * X)) + (a * k_col)[:, None] * fV
    else:
        Y = (buf @ (b[:, None] * X)) / np.maximum(den, 1e-300)[:, None]
        lost = den < 1e-200
        if lost.any():
            Y[lost] = fV[lost]
    if n_occ:
        if cfg.occluded_target == "occluder" or V0 is None:
            Y[mod] = c[mod] - lam3 * n[mod]  # the paper's y_a = c - lambda3 * n_hat
        else:
            # "icp": y_a = v_a, the point's own ICP-initialised position (see
            # RegistrationConfig.occluded_target): the rule's rows keep the rigid estimate.
            Y[mod] = V0[mod]
    return Y, b, mod, n_occ, sweeps


def correspondence(fV: np.ndarray, X: np.ndarray, T: float, cfg: RegistrationConfig,
                   occluders: Optional[OccluderField] = None, iterations: int = 1,
                   V0: Optional[np.ndarray] = None):
    """One correspondence step at temperature T, materialised for inspection: returns
    (M (N+1, K+1) with the outlier row and column last, Y (N, 2), mod (N,) bool or None).
    Runs `iterations` warm-started softassigns (as the annealing would at a fixed T). V0: the
    movable points' ICP-initialised positions (occluded_target "icp"; default fV)."""
    fV = np.ascontiguousarray(fV, float)
    V0 = fV if V0 is None else np.ascontiguousarray(V0, float)
    X = np.ascontiguousarray(X, float)
    buf = np.empty((len(fV), len(X)))
    b = np.ones(len(X))
    for _ in range(max(int(iterations), 1)):
        Y, b, mod, _, _ = _softassign(fV, X, np.ascontiguousarray(-2.0 * X.T),
                                      np.einsum("ij,ij->i", X, X), X.mean(axis=0), T, cfg,
                                      occluders, b, buf, V0)
    inv_t0 = 1.0 / cfg.outlier_temperature
    dc = fV - X.mean(axis=0)
    k_col = inv_t0 * np.exp(-0.5 * inv_t0 * np.einsum("ij,ij->i", dc, dc)) + 1e-300
    dr = X - fV.mean(axis=0)
    k_row = inv_t0 * np.exp(-0.5 * inv_t0 * np.einsum("ij,ij->i", dr, dr)) + 1e-300
    a = 1.0 / (buf @ b + k_col)
    M = np.zeros((len(fV) + 1, len(X) + 1))
    M[:-1, :-1] = a[:, None] * buf * b[None, :]
    M[:-1, -1] = a * k_col
    M[-1, :-1] = k_row * b
    return M, Y, mod


def tps_rpm(V: np.ndarray, X: np.ndarray, cfg: RegistrationConfig,
            occluders: Optional[OccluderField] = None) -> TpsResult:
    """TPS-RPM from movable V (N, 2) to fixed X (K, 2), starting from the identity (V is
    expected to be ICP-aligned already). With `occluders`, Algorithm 3's modification: a row
    whose warped point f(v_a) is nearer an occluding point than any fixed point (d1 > d2) gets
    m_ai = 0 for all i and the target y_a = c - lambda3 * n_hat.

    Deterministic annealing T = t0 ... t_final (x anneal_rate), iterations_per_temperature
    updates each. Softassign in Sinkhorn scaling form: M = diag(a) K diag(b) with an outlier row
    and column (Chui and Rangarajan's outlier clusters at the centroids, fixed temperature t0),
    so that M itself is never formed; y_a = sum_i m_ai x_i / sum_i m_ai. TPS update in the QR
    form: with [1 V] = [Q1 Q2] [R; 0], w = Q2 gamma and gamma = (Q2' Phi Q2 + lambda1 T I)^-1
    Q2' Y, evaluated through one eigendecomposition of Q2' Phi Q2 done before the loop;
    d from (R'R + lambda2 T E) d = R' Q1' (Y - Phi w) + lambda2 T E d_I, with E regularising the
    linear part only (translation stays free)."""
    with _SingleThreadBlas():
        return _tps_rpm(V, X, cfg, occluders)


def _tps_rpm(V, X, cfg, occluders):
    V = np.ascontiguousarray(V, dtype=float)
    X = np.ascontiguousarray(X, dtype=float)
    N, K = len(V), len(X)
    if N < 4 or K < 1:
        raise RegistrationError(f"TPS-RPM needs >= 4 movable and >= 1 fixed points, got {N}, {K}")
    Vh = np.column_stack([np.ones(N), V])
    Phi = tps_kernel(V, V)
    Q, R = np.linalg.qr(Vh, mode="complete")
    Q1, Q2, R = Q[:, :3], Q[:, 3:], R[:3]
    if abs(np.linalg.det(R)) < 1e-12:
        raise RegistrationError("TPS-RPM movable points are collinear")
    S, U = np.linalg.eigh(Q2.T @ Phi @ Q2)
    P = Q2 @ U
    Pt = np.ascontiguousarray(P.T)
    PhiP = Phi @ P
    RtR = R.T @ R
    RtQ1t = R.T @ Q1.T
    E = np.diag([0.0, 1.0, 1.0])
    dI = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    d = dI.copy()
    coef = np.zeros((N - 3, 2))
    fV = V.copy()

    Xm2T = np.ascontiguousarray(-2.0 * X.T)
    xsq = np.einsum("ij,ij->i", X, X)
    x_c = X.mean(axis=0)
    buf = np.empty((N, K))
    b = np.ones(K)
    n_temp = int(math.ceil(math.log(cfg.t_final / cfg.t0) / math.log(cfg.anneal_rate))) + 1
    n_temp = min(max(n_temp, 1), cfg.max_temperatures)
    T = cfg.t0
    iters = sweeps = n_occ = 0
    for _ in range(n_temp):
        lam1 = cfg.lambda1 * T
        lam2 = cfg.lambda2 * T
        # Inverse of the bending block for this temperature: diag(1 / (S + lambda1 T)).
        inv_s = 1.0 / (S + lam1)
        A = RtR + lam2 * E
        rhs_reg = lam2 * dI
        for _ in range(cfg.iterations_per_temperature):
            Y, b, mod, n_occ, sw = _softassign(fV, X, Xm2T, xsq, x_c, T, cfg, occluders, b, buf,
                                               V)
            sweeps += sw
            # Transformation update (d, w).
            coef = (Pt @ Y) * inv_s[:, None]
            Phiw = PhiP @ coef
            d = np.linalg.solve(A, RtQ1t @ (Y - Phiw) + rhs_reg)
            fV = Vh @ d + Phiw
            iters += 1
        T *= cfg.anneal_rate
    return TpsResult(fV=fV, d=d, w=P @ coef, V=V, iterations=iters, sinkhorn_sweeps=sweeps,
                     n_occluded=n_occ)


# ---------------------------------------------------------------------------------------------
# Rigid registration in the plane with Open3D (RANSAC on FPFH + ICP)


def _ribbon(xy: np.ndarray, cfg: RegistrationConfig):
    """The outline extruded into a short vertical ribbon (3 layers): a 3D surface on which
    Open3D's normals (in-plane contour normals) and FPFH features are well defined."""
    import open3d as o3d
    h = cfg.ribbon_height
    pts = np.concatenate([np.column_stack([xy, np.full(len(xy), z)])
                          for z in (0.0, 0.5 * h, h)])
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.normal_radius,
                                                             max_nn=30))
    centre = np.array([*xy.mean(axis=0), 0.5 * h])
    pc.orient_normals_towards_camera_location(centre)
    return pc


def _yaw_of(T4: np.ndarray) -> Optional[np.ndarray]:
    """The 3x3 xy-yaw transform nearest a 4x4 rigid transform, or None if it flips z."""
    if T4[2, 2] < 0.5:
        return None
    yaw = math.atan2(T4[1, 0] - T4[0, 1], T4[0, 0] + T4[1, 1])
    return _h2(yaw, T4[:2, 3])


def _to4(X3: np.ndarray) -> np.ndarray:
    T4 = np.eye(4)
    T4[:2, :2] = X3[:2, :2]
    T4[:2, 3] = X3[:2, 2]
    return T4


class _RigidScorer:
    """Scores hypotheses X_BR (region in W -> template frame B), many at once by raster
    lookups: the fraction of the region's boundary points within `tol` of the template outline,
    minus (weighted) the fraction of region points outside the template and the fraction of the
    template lying over free table (where no region at all was observed, within the view
    polygon view_xy when one is given: beyond it nothing can be observed)."""

    def __init__(self, template: Template, boundary_xy: np.ndarray, region_xy: np.ndarray,
                 support_xy: np.ndarray, cfg: RegistrationConfig,
                 view_xy: Optional[np.ndarray] = None):
        import cv2
        from scipy.ndimage import distance_transform_edt
        self.cfg = cfg
        rng = np.random.default_rng(cfg.seed)

        def sub(p, n):
            return p if len(p) <= n else p[rng.choice(len(p), n, replace=False)]

        self.boundary = sub(boundary_xy, 150)
        self.region = sub(region_xy, 200)
        self.t_pts = sub(template.points[:, :2], 200)
        # Template rasters in B: occupancy and distance to the outline (2 mm cells).
        self.t_res = 0.002
        self.t_lo = template.outline.min(axis=0) - 0.05
        shape = np.ceil((template.outline.max(axis=0) + 0.05 - self.t_lo) / self.t_res)
        shape = shape.astype(int) + 1
        occ = np.zeros((shape[1], shape[0]), np.uint8)
        poly = np.round((template.outline - self.t_lo) / self.t_res * 16).astype(np.int32)
        cv2.fillPoly(occ, [poly.reshape(-1, 1, 2)], 1, shift=4)
        self.t_occ = occ.T.astype(bool)
        line = np.ones_like(occ)
        cv2.polylines(line, [poly.reshape(-1, 1, 2)], True, 0, shift=4)
        self.t_dist = distance_transform_edt(line.T) * self.t_res
        # Support raster in W: anything observed (any region), dilated by two 4 mm cells.
        self.s_res = 0.004
        if len(support_xy):
            self.s_lo = support_xy.min(axis=0) - 0.02
            ij = np.floor((support_xy - self.s_lo) / self.s_res).astype(int)
            img = np.zeros(ij.max(axis=0) + 6, np.uint8)
            img[ij[:, 0], ij[:, 1]] = 1
            self.s_img = cv2.dilate(img, np.ones((5, 5), np.uint8)).astype(bool)
        else:
            self.s_img = None
        self.view_xy = None if view_xy is None else np.asarray(view_xy, float)

    @staticmethod
    def _lookup(img, lo, res, x, y, fill):
        """img at the cells of the points (x, y) (same-shape arrays); `fill` outside."""
        i = np.floor((x - lo[0]) * (1.0 / res)).astype(np.int64)
        j = np.floor((y - lo[1]) * (1.0 / res)).astype(np.int64)
        ok = (i >= 0) & (i < img.shape[0]) & (j >= 0) & (j < img.shape[1])
        flat = np.where(ok, i * img.shape[1] + j, 0)
        out = img.ravel()[flat]
        return np.where(ok, out, fill)

    def __call__(self, yaw: np.ndarray, t: np.ndarray, tol: float) -> np.ndarray:
        """Scores of the hypotheses p_B = R(yaw) p_W + t, yaw (H,), t (H, 2)."""
        c, s_ = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        tx, ty = t[:, :1], t[:, 1:]

        def fwd(p):
            return c * p[:, 0] - s_ * p[:, 1] + tx, s_ * p[:, 0] + c * p[:, 1] + ty

        d = self._lookup(self.t_dist, self.t_lo, self.t_res, *fwd(self.boundary), np.inf)
        inl = np.mean(d < tol, axis=1)
        outside = 1.0 - np.mean(self._lookup(self.t_occ, self.t_lo, self.t_res,
                                             *fwd(self.region), False), axis=1)
        free = np.zeros(len(yaw))
        if self.s_img is not None:
            # p_W = R^T (p_B - t)
            qx, qy = self.t_pts[:, 0] - tx, self.t_pts[:, 1] - ty
            wx, wy = c * qx + s_ * qy, -s_ * qx + c * qy
            seen = self._lookup(self.s_img, self.s_lo, self.s_res, wx, wy, False)
            if self.view_xy is not None:
                seen = seen | ~in_convex_polygon(np.stack([wx, wy], -1), self.view_xy)
            free = 1.0 - np.mean(seen, axis=1)
        return inl - self.cfg.score_penalty_weight * (outside + free)


def rigid_register_xy(template: Template, boundary_xy: np.ndarray, region_xy: np.ndarray,
                      support_xy: np.ndarray, cfg: RegistrationConfig,
                      view_xy: Optional[np.ndarray] = None) -> tuple:
    """X_WB (3x3, template frame B -> W in the plane) from the region's boundary points
    (partial, in W) to the template outline. Registers the partial region into the full
    template (every region point has a counterpart there, not vice versa) and inverts.

    Hypotheses: Open3D RANSAC on FPFH features, plus a grid of yaws (yaw_hypotheses) each with
    nine translations that put the rotated region's bounding box at the template's corners,
    edges or centre (a partly hidden bag shows one end or one side). All are scored at once
    by raster lookups (_RigidScorer, loose tolerance); the best few and RANSAC's are refined by
    Open3D point-to-point ICP (coarse then fine correspondence distance: the outlier
    rejection) and rescored. Returns (X_WB, score)."""
    import open3d as o3d
    reg = o3d.pipelines.registration
    src = _ribbon(boundary_xy, cfg)
    tgt = _ribbon(template.outline, cfg)
    refine = []
    if len(boundary_xy) >= 3:
        feat = o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.fpfh_radius, max_nn=60)
        f_src = reg.compute_fpfh_feature(src, feat)
        f_tgt = reg.compute_fpfh_feature(tgt, feat)
        o3d.utility.random.seed(int(cfg.seed))
        res = reg.registration_ransac_based_on_feature_matching(
            src, tgt, f_src, f_tgt, False, cfg.ransac_distance,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
             reg.CorrespondenceCheckerBasedOnDistance(cfg.ransac_distance)],
            reg.RANSACConvergenceCriteria(cfg.ransac_max_iterations, cfg.ransac_confidence))
        X = _yaw_of(np.asarray(res.transformation))
        if X is not None:
            refine.append(X)
    score = _RigidScorer(template, boundary_xy, region_xy, support_xy, cfg, view_xy)
    # The grid of hypotheses, scored together.
    yaws = 2 * np.pi * np.arange(cfg.yaw_hypotheses) / cfg.yaw_hypotheses
    c, s_ = np.cos(yaws), np.sin(yaws)
    q = np.einsum("hij,nj->hni", np.stack([np.stack([c, -s_], -1), np.stack([s_, c], -1)], -2),
                  boundary_xy)
    qlo, qhi = q.min(axis=1), q.max(axis=1)
    tlo, thi = template.outline.min(axis=0), template.outline.max(axis=0)
    options = np.stack([tlo - qlo, thi - qhi, 0.5 * (tlo + thi) - 0.5 * (qlo + qhi)], 1)
    ix, iy = np.meshgrid(np.arange(3), np.arange(3))
    ts = np.stack([options[:, ix.ravel(), 0], options[:, iy.ravel(), 1]], -1)  # (H, 9, 2)
    Y = np.repeat(yaws, 9)
    Tt = ts.reshape(-1, 2)
    coarse = score(Y, Tt, 2.0 * cfg.score_inlier_distance)
    for k in np.argsort(-coarse)[:cfg.icp_refinements]:
        refine.append(_h2(Y[k], Tt[k]))
    if not refine:  # no RANSAC result and no grid: centroids on each other
        refine.append(_h2(0.0, template.outline.mean(axis=0) - boundary_xy.mean(axis=0)))
    best, best_s = None, -np.inf
    p2p = reg.TransformationEstimationPointToPoint(False)
    for X0 in refine:
        T4 = _to4(X0)
        for dist in (cfg.icp_coarse_distance, cfg.icp_fine_distance):
            r = reg.registration_icp(src, tgt, dist, T4, p2p, reg.ICPConvergenceCriteria(
                max_iteration=cfg.icp_max_iterations))
            if len(r.correspondence_set) >= 3:
                T4 = np.asarray(r.transformation)
        X = _yaw_of(T4)
        if X is None:
            continue
        yaw = math.atan2(X[1, 0], X[0, 0])
        sc = float(score(np.array([yaw]), X[None, :2, 2], cfg.score_inlier_distance)[0])
        if sc > best_s:
            best, best_s = X, sc
    if best is None:
        best = refine[-1]
    return np.linalg.inv(best), best_s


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


def _no_estimate(message: str, grid: Optional[TableGrid],
                 t_start: Optional[float] = None) -> TargetEstimate:
    """A TargetEstimate without a shape (method "none"), with an empty footprint on `grid`."""
    return TargetEstimate(method="none", message=message,
                          footprint=np.zeros(grid.shape, bool) if grid else None,
                          elapsed_ms=0.0 if t_start is None
                          else 1e3 * (time.perf_counter() - t_start))


def _observed_target(target: Region, cfg: RegistrationConfig) -> tuple:
    """Algorithm 3's input from the target region r: (pts, bnd_xy, why). pts are r's finite
    points near its top (within top_band below its median height), bnd_xy its boundary B(r)
    in the plane thinned to boundary_spacing (the outline of pts where r brings no usable
    boundary); `why` says why there can be no estimate, "" when there can. Boundary points on
    the image's edge are dropped: there the view ends, not the bag."""
    pts = _finite_rows(target.points)
    if pts.shape[1:] != (3,) or len(pts) < 3:
        return pts, None, (f"no estimate: the target region has {len(pts)} finite points "
                           "(need >= 3)")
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
        bnd_xy = outline_from_points_xy(pts[:, :2], 0.5 * cfg.boundary_spacing,
                                        cfg.boundary_spacing)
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


def _occluding_points(others: list, above: Optional[list], cfg: RegistrationConfig) -> tuple:
    """(direct, occluding) points of the other regions. `direct` filter the fixed set (line 2):
    the regions on top of r (the indices `above`), or all of them when that is unknown or
    filter_regions is "all". `occluding` are the point set of the d1 > d2 rule: all other
    regions ({R} - {r}), or the direct ones with occluders="on_top"."""
    others_pts = [_finite_rows(r.points) for r in others]
    direct = list(range(len(others))) if (above is None or cfg.filter_regions == "all") \
        else list(above)
    occ_idx = list(range(len(others))) if cfg.occluders == "all" else direct
    direct_pts = np.concatenate([others_pts[i] for i in direct] + [np.zeros((0, 3))])
    occ_pts = np.concatenate([others_pts[i] for i in occ_idx] + [np.zeros((0, 3))])
    return direct_pts, occ_pts


def _fixed_set(bnd_xy: np.ndarray, direct_pts: np.ndarray, cfg: RegistrationConfig) -> np.ndarray:
    """Line 2: the boundary points of r farther than ADJREGIONDISTTH (in xy) from every directly
    occluding point. Next to an occluder r's boundary is where the occluder ends, not where the
    target does, so those points are no evidence of the target's outline."""
    if not len(direct_pts):
        return bnd_xy
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(direct_pts[:, :2]).query(bnd_xy, distance_upper_bound=cfg.adj_region_dist_th)
    return bnd_xy[~np.isfinite(dist)]


def _method_to_run(method: str, n_fixed: int, collinear: bool, cfg: RegistrationConfig,
                   notes: list) -> str:
    """Line 3: rigid ICP when fewer than TPSMINPOINTSTH fixed points remain (or the boundary
    is a line), else the TPS method asked for ("auto": the modified TPS-RPM). Says why in
    `notes` when it falls back."""
    run = "modified_tps_rpm" if method == "auto" else method
    if run != "icp" and (n_fixed < cfg.tps_min_points_th or collinear):
        notes.append("ICP" if collinear else f"{n_fixed} filtered boundary points < "
                     f"TPSMINPOINTSTH {cfg.tps_min_points_th}: ICP")
        run = "icp"
    return run


def _beyond_view(pts: np.ndarray, template: Template, view_xy: Optional[np.ndarray],
                 cfg: RegistrationConfig) -> np.ndarray:
    """(K, 3) points at the target's height filling what lies out of view (outside view_xy)
    around the target, on the occluder grid: for the d1 > d2 rule the image's edge hides the
    bag as an occluder does, so template points beyond it keep their rigid fit instead of
    being pulled onto the part in view. Empty without a view or with nothing out of view."""
    if view_xy is None or not len(pts):
        return np.zeros((0, 3))
    margin = float(np.ptp(template.outline, axis=0).max())
    lo = pts[:, :2].min(axis=0) - margin
    hi = pts[:, :2].max(axis=0) + margin
    step = 2.0 * cfg.occluder_grid_resolution
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], step), np.arange(lo[1], hi[1], step))
    xy = np.stack([gx.ravel(), gy.ravel()], 1)
    xy = xy[~in_convex_polygon(xy, view_xy)]
    return np.column_stack([xy, np.full(len(xy), float(np.median(pts[:, 2])))])


def _occluder_field(pts: np.ndarray, occ_pts: np.ndarray, template: Template,
                    cfg: RegistrationConfig) -> Optional[OccluderField]:
    """The d1 > d2 rule's lookup of the occluding surface, over the occluding points that can
    matter: within the template's size plus 10 cm of the target's points. None without any."""
    if not len(occ_pts):
        return None
    margin = 0.1 + float(np.ptp(template.outline, axis=0).max())
    lo = pts[:, :2].min(axis=0) - margin
    hi = pts[:, :2].max(axis=0) + margin
    near_pts = occ_pts[np.all((occ_pts[:, :2] >= lo) & (occ_pts[:, :2] <= hi), axis=1)]
    if not len(near_pts):
        return None
    field_ = OccluderField(near_pts, occluder_normals(near_pts), lo, hi,
                           cfg.occluder_grid_resolution)
    return None if field_.empty else field_


def register_target(template: Template, target: Region, others: list,
                    on_top: Optional[list] = None, cfg: RegistrationConfig = RegistrationConfig(),
                    method: str = "auto", grid: Optional[TableGrid] = None,
                    view_xy: Optional[np.ndarray] = None) -> TargetEstimate:
    """Algorithm 3: T_e for the target region r given the other regions (the occluding point
    set {R} - {r}) and the indices into `others` of those lying on top of r (None: unknown,
    all others count as directly occluding); view_xy (Segmentation.view_at the target's
    height) is the part in view: the template may go on beyond it where r is cut by the
    image's edge.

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
    notes = ["collinear boundary: rigid fit only, pose along the line is ambiguous"] \
        if collinear else []
    direct_pts, occ_pts = _occluding_points(others, on_top, cfg)
    fixed = _fixed_set(bnd_xy, direct_pts, cfg)  # line 2
    # Lines 4 and 7: the rigid stage (RANSAC + ICP), which both branches need: ICP's answer, or
    # TPS-RPM's start. On the filtered boundary when there is enough of it.
    icp_src = fixed if len(fixed) >= cfg.tps_min_points_th else bnd_xy
    support = np.concatenate([pts[:, :2], occ_pts[:, :2]])
    X_WB, _ = rigid_register_xy(template, icp_src, pts[:, :2], support, cfg, view_xy)
    run = _method_to_run(method, len(fixed), collinear, cfg, notes)  # line 3
    outline_xy = apply_xy(X_WB, template.outline)  # V := B(T), ICP-aligned (line 8)
    all_xy = apply_xy(X_WB, template.points[:, :2])
    n_occ = 0
    if run != "icp":  # lines 8-13
        field_ = _occluder_field(pts, np.concatenate([occ_pts, _beyond_view(pts, template,
                                                                            view_xy, cfg)]),
                                 template, cfg) if run == "modified_tps_rpm" else None
        res = tps_rpm(outline_xy, fixed, cfg, field_)
        n_occ = res.n_occluded
        warped = res.transform(all_xy)
        if np.all(np.isfinite(warped)):
            all_xy, outline_xy = warped, res.fV
        else:
            notes.append("TPS-RPM diverged: ICP")
            run = "icp"
    est = TargetEstimate(
        points=_lift(all_xy, pts, cfg.lift_radius),
        outline=_lift(outline_xy, pts, cfg.lift_radius),
        footprint=footprint_on_grid(outline_xy, grid) if grid is not None else None,
        method=run, message="; ".join(notes), X_WB_xy=X_WB, n_fixed=len(fixed),
        n_occluded=n_occ)
    est.elapsed_ms = 1e3 * (time.perf_counter() - t_start)
    return est


def estimate_from_segmentation(template: Template, seg: Segmentation,
                               cfg: RegistrationConfig = RegistrationConfig(),
                               method: str = "auto",
                               grid: Optional[TableGrid] = None) -> TargetEstimate:
    """register_target on a Segmentation: r = regions[target_index], the others are all the
    other regions; on_top[target_index] (when present) names the directly occluding ones."""
    if seg is None or seg.target_index is None:
        return _no_estimate("no estimate: the target is not segmented", grid)
    t = seg.target_index
    if not 0 <= t < len(seg.regions):
        return _no_estimate(f"no estimate: Segmentation.target_index {t} is outside "
                            f"0..{len(seg.regions) - 1}", grid)
    others = [r for k, r in enumerate(seg.regions) if k != t]
    remap = {k: (k if k < t else k - 1) for k in range(len(seg.regions)) if k != t}
    on_top = None
    if seg.on_top is not None and t in seg.on_top:
        on_top = [remap[k] for k in seg.on_top[t] if k in remap]
    pts = _finite_rows(seg.regions[t].points)
    view = seg.view_at(float(np.median(pts[:, 2]))) if pts.ndim == 2 and len(pts) else None
    return register_target(template, seg.regions[t], others, on_top, cfg, method, grid, view)


# ---------------------------------------------------------------------------------------------
# The Drake system


class TargetShapeEstimator(LeafSystem):
    """Input "segmentation" (abstract Segmentation); output "target_estimate" (abstract
    TargetEstimate), computed on demand (cached until the segmentation changes).

    Constructor: a Template, or a bag size [length, width, thickness] (m); the config; the
    TableGrid of the footprint; the method (see register_target)."""

    def __init__(self, template: Optional[Template] = None, bag_size=None,
                 config: RegistrationConfig = RegistrationConfig(),
                 grid: TableGrid = TableGrid(), method: str = "auto"):
        super().__init__()
        self.set_name("target_estimator")
        check_registration_config(config)
        if method not in METHODS:
            raise RegistrationError(
                f"TargetShapeEstimator method is {method!r}; allowed values: {', '.join(METHODS)}")
        if template is None:
            if bag_size is None:
                raise RegistrationError("TargetShapeEstimator needs a template or a bag_size")
            template = template_from_size(bag_size, config.boundary_spacing)
        self._template = template
        self._config = config
        self._grid = grid
        self._method = method
        self._segmentation = self.DeclareAbstractInputPort(
            name="segmentation", model_value=AbstractValue.Make(Segmentation()))
        self._estimate = self.DeclareAbstractOutputPort(
            name="target_estimate", alloc=lambda: AbstractValue.Make(TargetEstimate()),
            calc=weak(self._calc), prerequisites_of_calc={self._segmentation.ticket()})

    def segmentation_input_port(self):
        return self._segmentation

    def target_estimate_output_port(self):
        return self._estimate

    def _calc(self, context, output):
        seg = self._segmentation.Eval(context)
        output.set_value(estimate_from_segmentation(
            self._template, seg, self._config, self._method, self._grid))
