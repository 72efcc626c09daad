"""Registration (Algorithm 3): known answers for the TPS-RPM warp, the rigid ICP, the paper's
d1 > d2 rule, the degenerate inputs and the TargetShapeEstimator system."""

import helpers
import numpy as np
import pytest

from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.geometry2d import apply_xy, chamfer, footprint_on_grid, h2, iou
from pile_retrieval.systems.registration import (
    TargetEstimate,
    TargetShapeEstimator,
    estimate_from_segmentation,
    register_target,
)
from pile_retrieval.systems.registration_config import METHODS, RegistrationConfig
from pile_retrieval.systems.registration_error import RegistrationError
from pile_retrieval.systems.rigid_xy import rigid_register_xy
from pile_retrieval.systems.segmentation_types import Region, Segmentation
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.templates import Template, template_from_size
from pile_retrieval.systems.tps_rpm import OccluderField, correspondence, tps_kernel, tps_rpm

BAG = (0.16, 0.11, 0.04)


def rect_points(size_xy, spacing, X_WO=np.eye(3), z=0.04):
    L, W = size_xy
    gx, gy = np.meshgrid(
        np.arange(-L / 2 + spacing / 2, L / 2, spacing),
        np.arange(-W / 2 + spacing / 2, W / 2, spacing),
    )
    xy = apply_xy(X_WO, np.stack([gx.ravel(), gy.ravel()], 1))
    return np.column_stack([xy, np.full(len(xy), z)])


def boundary_of(pts, res=0.0025):
    """Region boundary as a segmenter reports it: raster minus its erosion."""
    import cv2

    xy = pts[:, :2]
    lo = xy.min(axis=0) - 3 * res
    ij = np.floor((xy - lo) / res).astype(int)
    img = np.zeros(ij.max(axis=0) + 4, np.uint8)
    img[ij[:, 0], ij[:, 1]] = 1
    img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    ii, jj = np.nonzero(img & ~cv2.erode(img, np.ones((3, 3), np.uint8)))
    b = lo + (np.stack([ii, jj], 1) + 0.5) * res
    return np.column_stack([b, np.full(len(b), pts[:, 2].mean())])


def region(i, pts):
    return helpers.region(i, pts, boundary=boundary_of(pts))


def occluded_scene(X_WB, occluder_offset):
    """A flat target bag at X_WB and one bag lying over part of it (offset in the target's
    frame). Returns (segmentation, true target points)."""
    full = rect_points(BAG[:2], 0.0025, X_WB)
    X_WO = X_WB @ h2(0.3, occluder_offset)
    occ = rect_points(BAG[:2], 0.003, X_WO, z=0.08)
    p_O = apply_xy(np.linalg.inv(X_WO), full[:, :2])
    hidden = (np.abs(p_O[:, 0]) <= BAG[0] / 2) & (np.abs(p_O[:, 1]) <= BAG[1] / 2)
    seg = Segmentation(
        regions=[region(0, full[~hidden]), region(1, occ)], target_index=0, on_top={0: [1], 1: []}
    )
    return seg, full, hidden.mean()


def test_template_from_size():
    t = template_from_size(BAG, 0.005)
    assert np.allclose(t.points[:, 2], BAG[2])
    # The outline is ordered, closed and spaced at about 5 mm along the 0.54 m perimeter.
    step = np.linalg.norm(np.diff(np.vstack([t.outline, t.outline[:1]]), axis=0), axis=1)
    assert abs(len(t.outline) - 108) <= 1 and np.all(np.abs(step - 0.005) < 1e-3)
    assert np.allclose(np.abs(t.outline).max(axis=0), [0.08, 0.055])
    with pytest.raises(RegistrationError, match="size"):
        template_from_size([0.1, -1, 0.04])


def test_tps_rpm_recovers_known_tps_warp():
    """A known TPS (affine + warp through 6 control points, 6-8 mm displacements) applied to
    the template outline is recovered: the warped outline lies within 1 mm (mean) and 2.5 mm
    (max) of the true one, and every point within 6 mm of its own true image (TPS-RPM matches
    shapes, so points may slide along the outline by part of the 5 mm spacing)."""
    V = template_from_size(BAG, 0.005).outline + [0.6, 0.0]
    ctrl = np.array(
        [[-0.08, 0.05], [0.08, 0.05], [0.0, 0.0], [-0.08, -0.05], [0.08, -0.05], [0.0, 0.055]]
    ) + [0.6, 0.0]
    disp = np.array(
        [
            [0.006, -0.004],
            [0.0, 0.007],
            [0.002, 0.002],
            [-0.005, 0.0],
            [0.004, 0.006],
            [0.0, -0.008],
        ]
    )
    Ch = np.column_stack([np.ones(6), ctrl])
    K = tps_kernel(ctrl, ctrl)
    A = np.block([[K, Ch], [Ch.T, np.zeros((3, 3))]])
    sol = np.linalg.solve(A, np.vstack([ctrl + disp, np.zeros((3, 2))]))
    w, d = sol[:6], sol[6:]
    X = np.column_stack([np.ones(len(V)), V]) @ d + tps_kernel(V, ctrl) @ w
    assert np.abs(X - V).max() > 0.006  # the warp is not trivial
    res = tps_rpm(V, X, RegistrationConfig())
    from scipy.spatial import cKDTree

    dense = np.vstack(
        [
            X[k] + np.linspace(0, 1, 20)[:, None] * (X[(k + 1) % len(X)] - X[k])
            for k in range(len(X))
        ]
    )
    to_curve, _ = cKDTree(dense).query(res.fV)
    err = np.linalg.norm(res.fV - X, axis=1)
    assert to_curve.mean() < 1e-3 and to_curve.max() < 2.5e-3, (to_curve.mean(), to_curve.max())
    assert err.max() < 6e-3, err.max()
    before, _ = cKDTree(dense).query(V)
    assert before.mean() > 3e-3
    # transform() reproduces fV on V itself.
    assert np.allclose(res.transform(V), res.fV, atol=1e-9)


def test_icp_recovers_rigid_motion_of_asymmetric_shape():
    # An L-shaped template (no symmetry, so the pose is unique).
    poly = np.array([[0, 0], [0.12, 0], [0.12, 0.04], [0.04, 0.04], [0.04, 0.10], [0, 0.10]])
    from pile_retrieval.systems.templates import resample_closed

    outline = resample_closed(poly, 0.004)
    pts = np.column_stack([outline, np.full(len(outline), 0.03)])
    tpl = Template(points=pts, outline=outline, thickness=0.03)
    X_true = h2(2.0, [0.62, -0.05])
    b = apply_xy(X_true, outline)
    X_WB, _ = rigid_register_xy(tpl, b, b, b, RegistrationConfig())
    yaw = np.arctan2(X_WB[1, 0], X_WB[0, 0])
    assert abs(np.angle(np.exp(1j * (yaw - 2.0)))) < np.radians(0.5)
    assert np.linalg.norm(X_WB[:2, 2] - X_true[:2, 2]) < 1e-3


def test_d1_greater_than_d2_rule_zeroes_rows_and_sets_targets():
    """Movable points on a line y = 0; fixed points at x <= 0.03; an occluder covers
    x in [0.06, 0.10]. Rows nearer the occluder than any fixed point get m_ai = 0 for every
    fixed i and y_a = c - lambda3 * n_hat (c: under the occluder the point itself, beside it
    the occluder's edge): the paper's targets, occluded_target="occluder"; with "icp" (the
    default) y_a is the row's ICP-initialised position v_a instead, the rows are the same."""
    cfg = RegistrationConfig(occluded_target="occluder")
    fV = np.array([[0.0, 0], [0.01, 0], [0.02, 0], [0.035, 0], [0.052, 0], [0.07, 0], [0.09, 0]])
    X = np.array([[0.0, 0.001], [0.01, 0.001], [0.02, 0.001], [0.03, 0.001]])
    gx, gy = np.meshgrid(np.arange(0.06, 0.1001, 0.002), np.arange(-0.02, 0.0201, 0.002))
    occ = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.08)])
    tilt = np.array([0.6, 0.0, 0.8])  # occluder normals tilted towards +x
    field = OccluderField(
        occ, np.tile(tilt, (len(occ), 1)), np.array([-0.05, -0.05]), np.array([0.15, 0.05]), 0.002
    )
    M, Y, mod = correspondence(fV, X, 1e-4, cfg, field, iterations=5)
    expected = np.array([False, False, False, False, True, True, True])
    assert np.array_equal(mod, expected)
    assert np.all(M[:-1][mod, :-1] == 0.0)
    assert np.all(M[:-1][~mod, :-1].sum(axis=1) > 0.01)
    assert np.allclose(M[:-1].sum(axis=1), 1.0)  # rows normalised (outlier column included)
    # Under the occluder: the point itself (n_hat's xy is not used there).
    assert np.allclose(Y[5:], fV[5:])
    # Beside it (x = 0.052: d1 = 22 mm > d2 = 8 mm): the occluder's edge minus lambda3 n_xy.
    assert abs(Y[4, 0] - (0.06 - cfg.lambda3 * 0.6)) < 1.5e-3 and abs(Y[4, 1]) < 1.5e-3
    # occluded_target="icp": the same rows, held at their ICP-initialised positions V0.
    V0 = fV + [0.003, -0.002]
    M2, Y2, mod2 = correspondence(
        fV, X, 1e-4, RegistrationConfig(occluded_target="icp"), field, iterations=5, V0=V0
    )
    assert np.array_equal(mod2, expected) and np.all(M2[:-1][mod2, :-1] == 0.0)
    assert np.allclose(Y2[mod2], V0[mod2]) and np.allclose(Y2[~mod2], Y[~mod2])
    with pytest.raises(ConfigError, match="occluded_target"):
        register_target(
            template_from_size(BAG),
            region(0, rect_points(BAG[:2], 0.003)),
            [],
            cfg=RegistrationConfig(occluded_target="nearest"),
        )
    # Without occluders nothing is modified.
    _, _, none = correspondence(fV, X, 1e-4, cfg, None)
    assert none is None


def test_loops_are_capped():
    V = template_from_size(BAG, 0.005).outline
    cfg = RegistrationConfig(
        t0=1e-3, max_temperatures=7, iterations_per_temperature=2, sinkhorn_max_iterations=3
    )
    res = tps_rpm(V, V + 0.002, cfg)
    assert res.iterations == 14 and res.sinkhorn_sweeps <= 14 * 3


@pytest.mark.parametrize("offset", [[-0.07, 0.02], [0.0, 0.06]])
def test_modified_tps_rpm_keeps_the_hidden_part(offset):
    """Almost half of a flat target hidden under a bag: the modified TPS-RPM (auto) and ICP
    keep the full shape (Chamfer < 3 mm, IoU > 0.85); plain TPS-RPM is worse than the
    modified one, and with normalised targets (outlier_target="normalise") it pulls the
    template onto the visible part (> 6 mm)."""
    X_WB = h2(0.4, [0.6, 0.0])
    seg, full, hidden = occluded_scene(X_WB, offset)
    assert 0.3 < hidden < 0.6
    grid = TableGrid()
    tpl = template_from_size(BAG, 0.005)
    true_fp = footprint_on_grid(apply_xy(X_WB, tpl.outline), grid)
    cd = {}
    for method, target in (
        ("auto", "hold"),
        ("icp", "hold"),
        ("tps_rpm", "hold"),
        ("tps_rpm", "normalise"),
    ):
        est = estimate_from_segmentation(
            tpl, seg, RegistrationConfig(outlier_target=target), method, grid
        )
        assert est.method == {"auto": "modified_tps_rpm"}.get(method, method)
        cd[method, target] = 1e3 * chamfer(est.points, full)
        if method in ("auto", "icp"):
            assert cd[method, target] < 3.0 and iou(est.footprint, true_fp) > 0.85, cd
        if method == "auto":
            assert est.n_occluded > 10
    assert cd["auto", "hold"] < cd["tps_rpm", "hold"], cd
    assert cd["tps_rpm", "normalise"] > 6.0, cd


def _target_only(pts):
    return Segmentation(
        regions=[helpers.region(0, pts)],
        target_index=0,
    )


@pytest.mark.parametrize(
    "case", ["empty", "three", "collinear", "all_nan", "some_nan", "few_boundary"]
)
def test_degenerate_inputs_fall_back_or_say_no_estimate(case):
    tpl = template_from_size(BAG, 0.005)
    grid = TableGrid()
    good = rect_points(BAG[:2], 0.0025, h2(0.2, [0.6, 0.0]))
    pts = {
        "empty": np.zeros((0, 3)),
        "three": np.array([[0.6, 0.0, 0.04], [0.61, 0.0, 0.04], [0.6, 0.01, 0.04]]),
        "collinear": np.column_stack(
            [np.linspace(0.55, 0.65, 40), np.zeros(40), np.full(40, 0.04)]
        ),
        "all_nan": np.full((50, 3), np.nan),
        "some_nan": np.where(np.arange(len(good))[:, None] % 7 == 0, np.nan, good),
        "few_boundary": rect_points((0.012, 0.012), 0.0025, h2(0.0, [0.6, 0.0])),
    }[case]
    est = estimate_from_segmentation(tpl, _target_only(pts), RegistrationConfig(), "auto", grid)
    assert isinstance(est, TargetEstimate)
    assert est.footprint is not None and est.footprint.shape == grid.shape
    if case in ("empty", "all_nan"):
        assert est.method == "none" and "no estimate" in est.message
        assert len(est.points) == 0
    elif case == "some_nan":
        assert est.method == "modified_tps_rpm" and np.all(np.isfinite(est.points))
        assert chamfer(est.points, good[np.all(np.isfinite(good), 1)]) < 0.004
    else:
        assert est.method in ("icp", "none")
        assert np.all(np.isfinite(est.points))
        if est.method == "icp":
            assert est.message  # says why it fell back


def test_no_target_and_bad_arguments():
    tpl = template_from_size(BAG, 0.005)
    est = estimate_from_segmentation(tpl, Segmentation(), RegistrationConfig())
    assert est.method == "none" and "not segmented" in est.message
    est = estimate_from_segmentation(tpl, Segmentation(regions=[], target_index=3))
    assert est.method == "none" and "target_index" in est.message
    with pytest.raises(RegistrationError, match="method"):
        register_target(tpl, region(0, rect_points(BAG[:2], 0.003)), [], method="cpd")
    with pytest.raises(ConfigError, match="anneal_rate"):
        TargetShapeEstimator(bag_size=BAG, config=RegistrationConfig(anneal_rate=1.5))
    assert set(METHODS) == {"auto", "icp", "tps_rpm", "modified_tps_rpm"}


def test_target_shape_estimator_system():
    from pydrake.common.value import AbstractValue  # noqa: F401  (pydrake is available)

    grid = TableGrid()
    system = TargetShapeEstimator(bag_size=BAG, grid=grid)
    assert system.get_name() == "target_estimator"
    assert system.get_input_port(0).get_name() == "segmentation"
    assert system.get_output_port(0).get_name() == "target_estimate"
    context = system.CreateDefaultContext()
    X_WB = h2(-0.3, [0.58, 0.05])
    seg, full, _ = occluded_scene(X_WB, [0.07, -0.01])
    system.get_input_port(0).FixValue(context, seg)
    est = system.get_output_port(0).Eval(context)
    assert isinstance(est, TargetEstimate)
    assert est.method == "modified_tps_rpm"
    assert est.footprint.shape == grid.shape and est.footprint.dtype == bool
    tpl = template_from_size(BAG, 0.005)
    true_fp = footprint_on_grid(apply_xy(X_WB, tpl.outline), grid)
    assert iou(est.footprint, true_fp) > 0.85
    assert 1e3 * chamfer(est.points, full) < 4.0
    # No target: a clear 'no estimate'.
    system.get_input_port(0).FixValue(context, Segmentation())
    assert system.get_output_port(0).Eval(context).method == "none"


def _bend(xy, sag, half_len=BAG[0] / 2):
    """A known in-plane bend of the bag (frame B): the long axis bows sideways by `sag` at the
    ends (y += sag (x / half_len)^2): a banana-shaped outline."""
    return np.column_stack([xy[:, 0], xy[:, 1] + sag * (xy[:, 0] / half_len) ** 2])


@pytest.mark.parametrize("sag, offset", [(0.016, [0.07, 0.03]), (0.016, [0.0, 0.06])])
def test_modified_tps_rpm_recovers_in_plane_bend_under_occlusion(sag, offset):
    """A bag bent in the table plane (ends 16 mm sideways: the centre line's tangent turns by
    22 deg at each end) with about half of it under another bag. Rigid ICP cannot bend; the
    modified TPS-RPM recovers the outline better (outline Chamfer at least 0.3 mm lower and
    the footprint IoU higher), and plain TPS-RPM, without the d1 > d2 rule, is worse than it."""
    X_WB = h2(0.5, [0.6, 0.02])
    tpl = template_from_size(BAG, 0.005)
    full = rect_points(BAG[:2], 0.0025, np.eye(3))
    full = np.column_stack([apply_xy(X_WB, _bend(full[:, :2], sag)), full[:, 2]])
    true_outline = apply_xy(X_WB, _bend(tpl.outline, sag))
    dense_outline = np.vstack(
        [
            true_outline[k]
            + np.linspace(0, 1, 5, endpoint=False)[:, None]
            * (true_outline[(k + 1) % len(true_outline)] - true_outline[k])
            for k in range(len(true_outline))
        ]
    )
    X_WO = X_WB @ h2(0.2, offset)
    occ = rect_points(BAG[:2], 0.003, X_WO, z=0.08)
    p_O = apply_xy(np.linalg.inv(X_WO), full[:, :2])
    hidden = (np.abs(p_O[:, 0]) <= BAG[0] / 2) & (np.abs(p_O[:, 1]) <= BAG[1] / 2)
    assert 0.4 < hidden.mean() < 0.6, hidden.mean()
    seg = Segmentation(
        regions=[region(0, full[~hidden]), region(1, occ)], target_index=0, on_top={0: [1], 1: []}
    )
    grid = TableGrid()
    true_fp = footprint_on_grid(true_outline, grid)
    res = {}
    for method in ("icp", "tps_rpm", "modified_tps_rpm"):
        est = estimate_from_segmentation(tpl, seg, RegistrationConfig(), method, grid)
        assert est.method == method
        res[method] = (
            1e3 * chamfer(est.outline[:, :2], dense_outline),
            iou(est.footprint, true_fp),
        )
    assert res["modified_tps_rpm"][0] < res["icp"][0] - 0.3, res
    assert res["modified_tps_rpm"][1] > res["icp"][1], res
    assert res["modified_tps_rpm"][0] < res["tps_rpm"][0], res


def test_a_target_cut_by_the_image_edge_is_estimated_whole():
    # A bag lies across the image's edge (y = -0.49, the first image row): 4.5 of its 11 cm
    # width are in view. The visible part's centroid is 3.2 cm off the bag's centre. The
    # boundary points along the edge are where the view ends (dropped), and what lies beyond
    # the view is neither free table (rigid score) nor held onto the visible part (the d1 > d2
    # rule): the estimate's centre lies within 1 cm of the bag's.
    from pile_retrieval.systems.image_filters import label_boundary

    res, x0, y_edge = 0.0025, 0.15, -0.49
    X_WB = h2(0.1, (0.33, -0.50))
    H, W = 56, 160
    ii, jj = np.mgrid[0:H, 0:W]
    xy = np.stack([x0 + (jj + 0.5) * res, y_edge + (ii + 0.5) * res], -1)
    p_B = apply_xy(np.linalg.inv(X_WB), xy.reshape(-1, 2)).reshape(H, W, 2)
    mask = (np.abs(p_B[..., 0]) <= BAG[0] / 2) & (np.abs(p_B[..., 1]) <= BAG[1] / 2)
    pix = np.argwhere(mask)
    pts = np.column_stack([xy[mask], np.full(len(pix), 0.04)])
    bmask = label_boundary(np.where(mask, 0, -1))
    bpix = np.argwhere(bmask)
    bnd = np.column_stack([xy[bmask], np.full(len(bpix), 0.04)])
    r = Region(
        id=0,
        mask=mask,
        points=pts,
        boundary=bnd,
        mean_rgb=np.zeros(3),
        pixels=pix,
        boundary_pixels=bpix,
    )
    assert r.cut_by_image_border and np.hypot(*(pts[:, :2].mean(0) - (0.33, -0.50))) > 0.025
    view = np.array(
        [
            [x0, y_edge],
            [x0 + W * res, y_edge],
            [x0 + W * res, y_edge + H * res],
            [x0, y_edge + H * res],
        ]
    )
    seg = Segmentation(
        regions=[r],
        target_index=0,
        on_top={0: []},
        view_xy=view,
        camera_position=np.array([0.3, 0.0, 1e6]),
    )
    tpl = template_from_size(BAG, RegistrationConfig().boundary_spacing)
    for method in ("icp", "modified_tps_rpm"):
        te = estimate_from_segmentation(tpl, seg, RegistrationConfig(), method=method)
        assert te.method == method
        c = te.points[:, :2].mean(0)
        assert np.hypot(c[0] - 0.33, c[1] + 0.50) < 0.01, (method, c)


def test_the_fixed_set_uses_the_segmentations_adjregiondistth():
    """Alg. 3 line 2 drops the target's boundary points within the segmenter's ADJREGIONDISTTH
    (Segmentation.adj_region_dist_th) of the bag on it: a wider band leaves fewer fixed points."""
    import dataclasses

    seg, _, _ = occluded_scene(h2(0.4, [0.6, 0.0]), [0.0, 0.06])
    tpl = template_from_size(BAG, 0.005)
    n_fixed = [
        estimate_from_segmentation(
            tpl, dataclasses.replace(seg, adj_region_dist_th=th), RegistrationConfig(), "icp"
        ).n_fixed
        for th in (0.005, seg.adj_region_dist_th, 0.03)
    ]
    assert n_fixed[0] > n_fixed[1] > n_fixed[2] > 0, n_fixed
