"""The TPS-RPM stage of Algorithm 3 (paper 000, lines 8-13; systems.registration): the
ICP-aligned template warped onto the fixed set, with the d1 > d2 rule's occluder field over
the occluding points and over what lies beyond the camera's view.

Frames: W world, points in the table plane (xy) of W."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pile_retrieval.systems.camera import in_convex_polygon
from pile_retrieval.systems.templates import Template
from pile_retrieval.systems.tps_rpm import OccluderField, occluder_normals, tps_rpm

if TYPE_CHECKING:
    from pile_retrieval.systems.registration_config import RegistrationConfig


def beyond_view(
    pts: np.ndarray, template: Template, view_xy: np.ndarray | None, cfg: RegistrationConfig
) -> np.ndarray:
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


def occluder_field(
    pts: np.ndarray, occ_pts: np.ndarray, template: Template, cfg: RegistrationConfig
) -> OccluderField | None:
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
    field_ = OccluderField(
        near_pts, occluder_normals(near_pts), lo, hi, cfg.occluder_grid_resolution
    )
    return None if field_.empty else field_


def warp_by_tps_rpm(
    run: str,
    template: Template,
    pts: np.ndarray,
    occ_pts: np.ndarray,
    fixed: np.ndarray,
    outline_xy: np.ndarray,
    all_xy: np.ndarray,
    view_xy: np.ndarray | None,
    cfg: RegistrationConfig,
    notes: list,
) -> tuple:
    """Lines 8-13 of Algorithm 3: the ICP-aligned template warped onto the fixed set by TPS-RPM
    ("modified_tps_rpm": with the occluder field of the occluding points and of the template's
    part beyond the view). Returns (method run, all_xy, outline_xy, n_occluded); run "icp"
    and a diverged warp keep the ICP pose (the latter says so in notes and runs as "icp")."""
    if run == "icp":
        return run, all_xy, outline_xy, 0
    field_ = (
        occluder_field(
            pts,
            np.concatenate([occ_pts, beyond_view(pts, template, view_xy, cfg)]),
            template,
            cfg,
        )
        if run == "modified_tps_rpm"
        else None
    )
    res = tps_rpm(outline_xy, fixed, cfg, field_)
    warped = res.transform(all_xy)
    if np.all(np.isfinite(warped)):
        return run, warped, res.fV, res.n_occluded
    notes.append("TPS-RPM diverged: ICP")
    return "icp", all_xy, outline_xy, res.n_occluded
