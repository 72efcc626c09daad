"""Known-answer tests of systems/grasping.py on synthetic rectangles (4 mm table grid)."""

import numpy as np
import pytest

from pile_retrieval.models.robot import GRIPPER, GripperGeometry
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import (
    GraspConfig,
    GraspFilterBank,
    generate_gripper_filter,
    generate_obst_filter,
)
from pile_retrieval.systems.grasping import (
    GraspCandidates,
    best_bbox,
    edge_responses,
    find_grasps,
    make_grasp,
    obstacle_weighted_area,
    reaching_grasps,
    reduce_to_height,
    reduce_to_image,
    valid_grasp,
    valid_grasp_obst,
)
from pile_retrieval.systems.table_grid import TableGrid

GRID = TableGrid()
CFG = GraspConfig()


@pytest.fixture(scope="module")
def bank():
    return GraspFilterBank(GRID, CFG, GRIPPER)


def rect_img(cx=0.60, cy=0.0, length=0.16, width=0.07, yaw=0.0, z=0.04):
    return reduce_to_image(rectangle_points(cx, cy, length, width, yaw, z), GRID)


def test_reduce_to_image_area_and_height():
    pts = rectangle_points(0.6, 0.0, 0.16, 0.08, 0.0, z=0.04)
    img = reduce_to_image(pts, GRID)
    assert img.shape == GRID.shape and img.dtype == bool
    # 0.16 x 0.08 m at 4 mm per pixel: 40 x 20 pixels.
    assert abs(img.sum() - 40 * 20) <= 2 * (40 + 20)
    h = reduce_to_height(pts, GRID)
    assert np.allclose(h[img], 0.04) and np.all(h[~img] == 0)


def test_gripper_filter_shape_and_normalisation():
    res = GRID.resolution
    K = generate_gripper_filter(np.pi / 3, 0.066, CFG, GRIPPER, res)
    # Point-symmetric (two mirrored fingers), positive centre, negative padding.
    assert np.allclose(K, K[::-1, ::-1], atol=1e-9)
    r = K.shape[0] // 2
    assert K[r, r] > 0 and K.min() < 0
    # The ideal image (object exactly on the positive cells) scores the normaliser: 1.0.
    ideal = (K > 0).astype(float)
    assert np.isclose((K * ideal).sum() / np.clip(K, 0, None).sum(), 1.0)
    obst = generate_obst_filter(np.pi / 3, 0.066, CFG, GRIPPER, res)
    assert obst.min() >= 0 and obst[r, r] == 1.0


def test_validgrasp_accepts_box_across_the_edges_rejects_open_space_and_along(bank):
    img = rect_img()  # 0.16 along x, 0.07 across (y)
    ok, resp = valid_grasp(bank, img, 0.60, 0.0, np.pi / 2, 0.066)  # closing along y: across
    assert ok and resp > 0.95
    ok, resp = valid_grasp(bank, img, 0.75, 0.15, np.pi / 2, 0.066)  # open table
    assert not ok and resp == 0.0
    ok, resp = valid_grasp(bank, img, 0.60, 0.0, 0.0, 0.066)  # closing along x: on the bag
    assert not ok and resp < 0


def test_validgrasp_wants_the_edges_at_the_fingers(bank):
    img = rect_img(width=0.07)
    # A box for a much wider object: the edge bands inside the fingers are empty.
    ok, resp = valid_grasp(bank, img, 0.60, 0.0, np.pi / 2, 0.090)
    assert not ok
    # A box for a narrower object: the object reaches under the fingers.
    ok, resp = valid_grasp(bank, img, 0.60, 0.0, np.pi / 2, 0.042)
    assert not ok
    # A box whose centre is off the middle so that one edge lies under a finger.
    ok, resp = valid_grasp(bank, img, 0.60, 0.02, np.pi / 2, 0.066)
    assert not ok
    # Near the end of the bag the pad overhangs it: the edge bands are half empty.
    ok, resp = valid_grasp(bank, img, 0.60 + 0.08, 0.0, np.pi / 2, 0.066)
    assert not ok


def test_all_pose_search_matches_direct_dot_and_finds_only_straddles(bank):
    img = rect_img()
    cand, _ = edge_responses(bank, img, threshold=-np.inf)
    # FFT correlation equals the direct dot product at sampled poses.
    rng = np.random.default_rng(0)
    for k in rng.choice(len(cand), 25, replace=False):
        theta, s = bank.poses[cand.pose[k]]
        x, y = GRID.to_world_xy(cand.i[k], cand.j[k])
        _, direct = valid_grasp(bank, img, x, y, theta, s)
        assert np.isclose(direct, cand.edge[k], atol=1e-4)
    valid = find_grasps(bank, img)
    assert len(valid) > 0
    theta = bank.poses[valid.pose, 0]
    # Every valid box closes across the bag (within 30 deg of y) and sits inside it.
    assert np.all(np.abs(theta - np.pi / 2) <= np.radians(30) + 1e-9)
    xy = GRID.to_world_xy(valid.i, valid.j)
    assert np.all(np.abs(xy[:, 0] - 0.60) <= 0.08) and np.all(np.abs(xy[:, 1]) <= 0.01)


def test_validgrasp_on_rotated_bag_follows_its_yaw(bank):
    yaw = np.radians(30)
    img = rect_img(yaw=yaw, width=0.085, length=0.14)
    ok, cand = valid_grasp_obst(bank, img, np.zeros_like(img))
    assert ok
    theta = bank.poses[cand.pose[0], 0]
    assert np.isclose(theta, yaw + np.pi / 2, atol=np.radians(16))


def test_validgraspobst_rejects_an_obstacle_inside_the_box(bank):
    img = rect_img()
    free = np.zeros_like(img)
    ok, cand = valid_grasp_obst(bank, img, free)
    assert ok and np.all(cand.obst == 1.0)
    # A 2 cm obstacle on top of the bag at x = 0.60, inside every box centred there.
    obst = reduce_to_image(rectangle_points(0.60, 0.0, 0.02, 0.02, 0.0, 0.06), GRID)
    c = find_grasps(bank, img, obst)
    xy = GRID.to_world_xy(c.i, c.j)
    at = np.abs(xy[:, 0] - 0.60) < 0.006
    assert at.any() and np.all(c.obst[at] < CFG.grasp_obst_th)
    # The bag is still graspable away from it ...
    ok, cand = valid_grasp_obst(bank, img, obst)
    assert ok and np.min(np.abs(GRID.to_world_xy(cand.i, cand.j)[:, 0] - 0.60)) > 0.02
    # ... but not with neighbours pressed against both long sides all along.
    walls = reduce_to_image(
        np.vstack(
            [
                rectangle_points(0.60, 0.05, 0.20, 0.03, 0.0, 0.04),
                rectangle_points(0.60, -0.05, 0.20, 0.03, 0.0, 0.04),
            ]
        ),
        GRID,
    )
    ok, _ = valid_grasp_obst(bank, img, walls)
    assert not ok


def test_obstacle_response_normalisation(bank):
    # An obstacle exactly as large as one finger footprint inside the box -> about 0; a quarter
    # of it -> about 0.75 (GRASPOBSTTH).
    p = bank.pose_index(0.0, 0.066)
    i, j = 80, 75
    cand = GraspCandidates(np.array([p]), np.array([i]), np.array([j]), np.ones(1), np.ones(1))
    n = int(round(bank.finger_area_px))
    blob = np.zeros(GRID.shape, bool)
    blob[i - 1 : i + 2, j - n // 6 : j - n // 6 + 8] = True  # 24 px between the fingers
    a = obstacle_weighted_area(bank, blob, cand)
    assert np.isclose(
        1 - a[0] / bank.finger_area_px, 1 - blob.sum() / bank.finger_area_px, atol=0.02
    )
    assert 1 - a[0] / bank.finger_area_px < 0.1
    quarter = np.zeros(GRID.shape, bool)
    quarter[i - 1 : i + 1, j - 1 : j + 2] = True  # 6 px = a quarter of 24
    a = obstacle_weighted_area(bank, quarter, cand)
    assert abs((1 - a[0] / bank.finger_area_px) - 0.75) < 0.02


def test_best_bbox_prefers_the_uncovered_end(bank):
    te = rect_img(length=0.20)  # x in [0.50, 0.70]
    # Another bag covers the left half of T_e (and more).
    other = reduce_to_image(rectangle_points(0.55, 0.0, 0.10, 0.16, 0.0, 0.08), GRID)
    star, overlap = best_bbox(bank, te, other)
    x, _ = GRID.to_world_xy(star.i[0], star.j[0])
    assert x >= 0.625 and overlap == 0.0  # box + ring clear of x <= 0.60
    assert star.edge[0] >= CFG.grasp_quality_th


def test_make_grasp_pose_width_and_height(bank):
    img = rect_img()
    height = reduce_to_height(rectangle_points(0.60, 0.0, 0.16, 0.07, 0.0, 0.04), GRID)
    ok, cand = valid_grasp_obst(bank, img, np.zeros_like(img))
    g = make_grasp(bank, cand, 0, height)
    R = g.X_WG.rotation().matrix()
    assert np.allclose(R[:, 2], [0, 0, -1])  # approach down
    assert np.allclose(R[:, 1], [np.cos(g.theta), np.sin(g.theta), 0])  # closing direction
    assert np.isclose(np.linalg.det(R), 1.0)
    assert abs(abs(R[1, 1]) - 1) < 0.05  # across the bag: closing ~ along y
    p = g.X_WG.translation()
    assert np.isclose(p[2], CFG.tip_clearance + GRIPPER.tip_offset)
    assert np.isclose(g.width, g.object_width + 2 * CFG.clearance) and g.width <= 0.11
    assert g.object_width <= 0.07 <= g.object_width + 2 * CFG.edge_tolerance + 1e-9
    # On a support 5 cm high the fingertips stop above it.
    support = np.full(GRID.shape, 0.05)
    g2 = make_grasp(bank, cand, 0, height + 0.05, support)
    assert np.isclose(g2.X_WG.translation()[2], 0.05 + CFG.tip_clearance + GRIPPER.tip_offset)
    assert g.corners_W.shape == (4, 2)


def test_bad_config_is_one_clear_error():
    with pytest.raises(ConfigError, match="field 'min_object_width'"):
        GraspFilterBank(GRID, GraspConfig(min_object_width=0.01), GRIPPER)
    with pytest.raises(ConfigError, match="max_opening 0.04"):
        GraspFilterBank(GRID, GraspConfig(), GripperGeometry(max_opening=0.04))
    with pytest.raises(ConfigError, match="field 'max_pad_depth'.*firm_pad_contact"):
        GraspFilterBank(GRID, GraspConfig(max_pad_depth=0.01), GRIPPER)


def test_the_filters_are_drawn_from_the_gripper():
    # A wider gripper makes a bank that takes wider objects, with the same filters below.
    wide = GraspFilterBank(GRID, CFG, GripperGeometry(max_opening=0.15))
    bank = GraspFilterBank(GRID, CFG, GRIPPER)
    assert wide.widths.max() > bank.widths.max() + 0.03
    assert wide.widths.max() <= 0.15 - 2 * CFG.clearance + 1e-9
    thick = GripperGeometry(finger_size=[0.03, 0.02, 0.08])
    assert GraspFilterBank(GRID, CFG, thick).finger_area_px > bank.finger_area_px


def test_pads_must_reach_both_edges(bank):
    # A bag draped over a support on its -y side: that side's top is at 0.12 m, the +y side
    # droops to 0.05 m. A support 0.09 m high under the -y finger holds the fingertips at
    # 0.10 m, above the drooping side: no valid grasp there. Level, the same bag is graspable.
    img = rect_img()
    xs, ys = GRID.pixel_centers()
    level = np.where(img, 0.12, 0.0)
    droop = np.where(img, np.where(ys < 0, 0.12, 0.05), 0.0)
    support = np.where((ys < -0.035) & (ys > -0.10), 0.09, 0.0)
    free = np.zeros_like(img)
    ok, cand = valid_grasp_obst(bank, img, free, level, support)
    assert ok
    ok, _ = valid_grasp_obst(bank, img, free, droop, support)
    assert not ok
    # Without the support both fingers go down to the table: the drooping bag is graspable.
    ok, _ = valid_grasp_obst(bank, img, free, droop, None)
    assert ok


def test_reaching_grasps_measure_how_deep_the_pads_get(bank):
    # A bag 0.07 m high lying on a lower bag (top 0.046 m) that reaches out under both
    # fingers: the fingertips stop tip_clearance above it, so the pads hold 1.4 cm of the bag:
    # enough to reach (>= min_pad_contact), not firm.
    img = rect_img()
    height = np.where(img, 0.07, 0.0)
    cand = find_grasps(bank, img)
    assert len(cand)
    contact, reach, firm = reaching_grasps(bank, cand, height, np.where(img, 0.0, 0.046))
    assert np.allclose(contact, 0.07 - 0.046 - CFG.tip_clearance, atol=1e-9)
    assert reach.all() and not firm.any()
    # On the table they hold as much of it as max_pad_depth lets them.
    contact, reach, firm = reaching_grasps(bank, cand, height, None)
    assert np.allclose(contact, CFG.max_pad_depth) and firm.all()
    # A support as high as the bag leaves the pads nothing to hold: none reaches.
    _, reach, firm = reaching_grasps(bank, cand, height, np.where(img, 0.0, 0.07))
    assert not reach.any() and not firm.any()


def test_the_fingers_stop_a_bag_thickness_below_its_top_over_what_the_camera_cannot_see(bank):
    # A bag's top at 0.10 m: it lies on bags hidden under it, and beside it the camera sees the
    # table. The fingertips stop max_pad_depth (the thickest bag, 5 cm) below its top, not
    # tip_clearance above the table, so the pads squeeze that bag and not the ones under it.
    img = rect_img()
    height = np.where(img, 0.10, 0.0)
    ok, cand = valid_grasp_obst(bank, img, np.zeros_like(img), height, np.zeros_like(height))
    assert ok
    g = make_grasp(bank, cand, 0, height, np.zeros_like(height))
    assert g.z_support == 0.0 and np.isclose(g.pad_contact, CFG.max_pad_depth)
    assert np.isclose(g.X_WG.translation()[2], 0.10 - CFG.max_pad_depth + GRIPPER.tip_offset)
    # A visible support higher than that still stops them first.
    support = np.where(img, 0.0, 0.07)
    g = make_grasp(bank, cand, 0, height, support)
    assert np.isclose(g.pad_contact, 0.10 - 0.07 - CFG.tip_clearance)
    # Without the bound (0) they go down to the table.
    deep = GraspFilterBank(GRID, GraspConfig(max_pad_depth=0.0), GRIPPER)
    g = make_grasp(deep, cand, 0, height, np.zeros_like(height))
    assert np.isclose(g.pad_contact, 0.10 - CFG.tip_clearance)
    assert np.isclose(g.X_WG.translation()[2], CFG.tip_clearance + GRIPPER.tip_offset)


def test_firm_grasps_come_before_shallow_ones(bank):
    # A bag (top 0.07 m) whose -x half lies on a lower bag reaching out under the fingers on
    # both sides (top 0.046 m): there the fingertips stop at 0.056 m and the pads reach 1.4 cm
    # down the bag (valid, not firm); over the +x half they go down to the table. The grasp
    # nearest the middle would take the shallow side; the firm ones come first.
    img = rect_img()
    xs, ys = GRID.pixel_centers()
    height = np.where(img, 0.07, 0.0)
    support = np.where((xs < 0.60) & (xs > 0.50) & (np.abs(ys) < 0.10) & ~img, 0.046, 0.0)
    free = np.zeros_like(img)
    ok, cand = valid_grasp_obst(bank, img, free, height, support)
    assert ok
    first = make_grasp(bank, cand, 0, height, support)
    assert first.pad_contact >= CFG.firm_pad_contact and first.z_support == 0.0
    assert first.x > 0.60
    # Without the preference the first grasp is a shallow one, still above the 1 cm minimum.
    flat = GraspFilterBank(GRID, GraspConfig(firm_pad_contact=0.0), GRIPPER)
    ok, cand = valid_grasp_obst(flat, img, free, height, support)
    shallow = make_grasp(flat, cand, 0, height, support)
    assert CFG.min_pad_contact <= shallow.pad_contact < CFG.firm_pad_contact
    assert np.isclose(shallow.z_support, 0.046)
