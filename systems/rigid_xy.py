"""The rigid stage of Algorithm 3 (lines 4 and 7, paper 000): the target region's boundary
registered to the template outline in the table plane (xy, yaw). Hypotheses from RANSAC on
FPFH features (systems/rigid_registration.py, on the outlines extruded into a ribbon) and from a
grid of yaws, scored by raster lookups, the best refined by ICP and rescored.
"""

import math
from typing import TYPE_CHECKING

import numpy as np

from pile_retrieval.systems.camera import in_convex_polygon
from pile_retrieval.systems.geometry2d import h2, to4, yaw_of
from pile_retrieval.systems.rigid_registration import (
    estimate_normals,
    fpfh,
    icp,
    point_cloud,
    ransac,
)
from pile_retrieval.systems.templates import Template

if TYPE_CHECKING:
    from pile_retrieval.systems.registration_config import RegistrationConfig


def ribbon(xy: np.ndarray, cfg: "RegistrationConfig"):
    """The outline extruded into a short vertical ribbon (3 layers): a 3D surface on which
    Open3D's normals (in-plane contour normals, oriented towards the ribbon's centre) and FPFH
    features are well defined. The cloud, with its normals."""
    h = cfg.ribbon_height
    pts = np.concatenate([np.column_stack([xy, np.full(len(xy), z)]) for z in (0.0, 0.5 * h, h)])
    pc = point_cloud(pts)
    centre = np.array([*xy.mean(axis=0), 0.5 * h])
    estimate_normals(pc, cfg.rigid.preprocess, orient_towards=centre)
    return pc


class _RigidScorer:
    """Scores hypotheses X_BR (region in W -> template frame B), many at once by raster
    lookups: the fraction of the region's boundary points within `tol` of the template outline,
    minus (weighted) the fraction of region points outside the template and the fraction of the
    template lying over free table (where no region at all was observed, within the view
    polygon view_xy when one is given: beyond it nothing can be observed)."""

    def __init__(
        self,
        template: Template,
        boundary_xy: np.ndarray,
        region_xy: np.ndarray,
        support_xy: np.ndarray,
        cfg: "RegistrationConfig",
        view_xy: np.ndarray | None = None,
    ):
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
            self.s_img: np.ndarray | None = cv2.dilate(img, np.ones((5, 5), np.uint8)).astype(bool)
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

        def fwd(p) -> tuple[np.ndarray, np.ndarray]:
            return c * p[:, 0] - s_ * p[:, 1] + tx, s_ * p[:, 0] + c * p[:, 1] + ty

        d = self._lookup(self.t_dist, self.t_lo, self.t_res, *fwd(self.boundary), np.inf)
        inl = np.mean(d < tol, axis=1)
        outside = 1.0 - np.mean(
            self._lookup(self.t_occ, self.t_lo, self.t_res, *fwd(self.region), False), axis=1
        )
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


def _grid_hypotheses(
    template: Template, boundary_xy: np.ndarray, score: _RigidScorer, cfg: "RegistrationConfig"
) -> list:
    """The best icp_refinements of a grid of yaws (yaw_hypotheses), each with nine
    translations that put the rotated region's bounding box at the template's corners, edges
    or centre (a partly hidden bag shows one end or one side), scored together (loose
    tolerance). 3x3 transforms X_BR."""
    yaws = 2 * np.pi * np.arange(cfg.yaw_hypotheses) / cfg.yaw_hypotheses
    c, s_ = np.cos(yaws), np.sin(yaws)
    q = np.einsum(
        "hij,nj->hni", np.stack([np.stack([c, -s_], -1), np.stack([s_, c], -1)], -2), boundary_xy
    )
    qlo, qhi = q.min(axis=1), q.max(axis=1)
    tlo, thi = template.outline.min(axis=0), template.outline.max(axis=0)
    options = np.stack([tlo - qlo, thi - qhi, 0.5 * (tlo + thi) - 0.5 * (qlo + qhi)], 1)
    ix, iy = np.meshgrid(np.arange(3), np.arange(3))
    ts = np.stack([options[:, ix.ravel(), 0], options[:, iy.ravel(), 1]], -1)  # (H, 9, 2)
    Y = np.repeat(yaws, 9)
    Tt = ts.reshape(-1, 2)
    coarse = score(Y, Tt, 2.0 * cfg.score_inlier_distance)
    return [h2(Y[k], Tt[k]) for k in np.argsort(-coarse)[: cfg.icp_refinements]]


def _best_refined(src, tgt, starts: list, score: _RigidScorer, cfg: "RegistrationConfig") -> tuple:
    """Each start X_BR (3x3) refined by ICP (coarse then fine pass: the outlier rejection),
    projected onto xy-yaw and rescored; (the best, its score), the last start if none holds."""
    best, best_s = None, -np.inf
    for X0 in starts:
        T4, _ = icp(src, tgt, to4(X0), cfg.rigid.refine)
        X = yaw_of(T4)
        if X is None:
            continue
        yaw = math.atan2(X[1, 0], X[0, 0])
        sc = float(score(np.array([yaw]), X[None, :2, 2], cfg.score_inlier_distance)[0])
        if sc > best_s:
            best, best_s = X, sc
    return (starts[-1] if best is None else best), best_s


def rigid_register_xy(
    template: Template,
    boundary_xy: np.ndarray,
    region_xy: np.ndarray,
    support_xy: np.ndarray,
    cfg: "RegistrationConfig",
    view_xy: np.ndarray | None = None,
) -> tuple:
    """X_WB (3x3, template frame B -> W in the plane) from the region's boundary points
    (partial, in W) to the template outline. Registers the partial region into the full
    template (every region point has a counterpart there, not vice versa) and inverts.

    Hypotheses: Open3D RANSAC on FPFH features (cfg.rigid.ransac, seeded with cfg.seed), plus
    the grid of _grid_hypotheses, all scored by raster lookups (_RigidScorer); RANSAC's and the
    best few are refined by ICP (cfg.rigid.refine) and rescored. Returns (X_WB, score)."""
    src = ribbon(boundary_xy, cfg)
    tgt = ribbon(template.outline, cfg)
    starts = []
    if len(boundary_xy) >= 3:
        pre = cfg.rigid.preprocess
        res = ransac(src, tgt, fpfh(src, pre), fpfh(tgt, pre), cfg.rigid.ransac, cfg.seed)
        X = yaw_of(np.asarray(res.transformation))
        if X is not None:
            starts.append(X)
    score = _RigidScorer(template, boundary_xy, region_xy, support_xy, cfg, view_xy)
    starts += _grid_hypotheses(template, boundary_xy, score, cfg)
    if not starts:  # no RANSAC result and no grid: centroids on each other
        starts.append(h2(0.0, template.outline.mean(axis=0) - boundary_xy.mean(axis=0)))
    best, best_s = _best_refined(src, tgt, starts, score, cfg)
    return np.linalg.inv(best), best_s
