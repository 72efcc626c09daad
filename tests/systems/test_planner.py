"""Known-answer tests of the planners (systems/scene.py, nbo.py, baseline.py, planner.py) on
hand-built scenes of flat rectangular bags.

The branch scene (top view, x to the right; heights of the top faces in brackets):

    T  target  x in [0.50, 0.70], |y| <= 0.035  (0.04)   lies under A and B
    A          x in [0.50, 0.57], |y| <= 0.09   (0.08)   across T's left end
    B          x in [0.60, 0.67], |y| <= 0.09   (0.08)   across T's right part
    C          x in [0.615, 0.655], |y| <= 0.09 (0.12)   along B, on top of it

T shows only x in [0.57, 0.60] and [0.67, 0.70]. *BBox on T_e is at T's right end (its
padding touches only B), so Eq. 1 picks the branch T-B-C, and B (with C on it) is not
graspable: NBO removes C. The baseline removes the largest free top region, A. (After
removing A the whole left end of T is free: tests/truth/test_oracle.py finds one removal.)
"""

import dataclasses
import json

import numpy as np
import pytest
from helpers import planner_decision, region

from pile_retrieval.diagrams.recording import decision_info
from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.baseline import baseline_plan
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.geometry2d import in_rotated_rectangle, rectangle_points
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.nbo import blockers, branches, build_tree, nbo_plan
from pile_retrieval.systems.plan_types import Exclusion, Exclusions, PlanDecision, PlannerConfig
from pile_retrieval.systems.planner import BaselinePlanner, NextBestOption
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.scene import Scene, bag_ends
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid

GRID = TableGrid()
T = (0.50, 0.70, -0.035, 0.035)
A = (0.50, 0.57, -0.09, 0.09)
B = (0.60, 0.67, -0.09, 0.09)
C = (0.615, 0.655, -0.09, 0.09)
IA, IB, IC, IT = 0, 1, 2, 3


@pytest.fixture(scope="module")
def bank():
    return GraspFilterBank(GRID, GraspConfig(), GRIPPER)


def box_pts(x0, x1, y0, y1, z):
    return rectangle_points((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0, z)


def minus(pts, *boxes):
    keep = np.ones(len(pts), bool)
    for x0, x1, y0, y1 in boxes:
        keep &= ~((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1))
    return pts[keep]


def branch_segmentation(with_target=True) -> Segmentation:
    regs = [
        region(IA, box_pts(*A, 0.08), "A"),
        region(IB, minus(box_pts(*B, 0.08), C), "B"),
        region(IC, box_pts(*C, 0.12), "C"),
    ]
    on_top = {IA: [], IB: [IC], IC: []}
    if not with_target:
        return Segmentation(regions=regs, target_index=None, on_top=on_top)
    regs.append(region(IT, minus(box_pts(*T, 0.04), A, B), "T"))
    on_top[IT] = [IA, IB]
    return Segmentation(regions=regs, target_index=IT, on_top=on_top)


def full_estimate() -> TargetEstimate:
    return TargetEstimate(points=box_pts(*T, 0.04), method="icp")


# -- the tree -----------------------------------------------------------------------------------


def test_build_tree_bfs_without_cycles():
    # 0 <- 1, 0 <- 2, 1 <- 3, 2 <- 3, 3 <- 1 (a cycle 1 -> 3 -> 1), 3 <- 4
    on_top = {0: [1, 2], 1: [3], 2: [3], 3: [1, 4], 4: []}
    nodes = build_tree(on_top, 0)
    bs = sorted(branches(nodes))
    assert bs == [[0, 1, 3, 4], [0, 2, 3, 1], [0, 2, 3, 4]]
    for b in bs:
        assert len(set(b)) == len(b)
    assert [n.region for n in nodes[:3]] == [0, 1, 2]  # breadth first


def test_build_tree_respects_the_node_cap():
    on_top = {i: [k for k in range(6) if k != i] for i in range(6)}  # everything on everything
    assert len(build_tree(on_top, 0, max_nodes=50)) <= 50


# -- NBO and baseline -----------------------------------------------------------------------------


def test_nbo_eq1_picks_the_first_graspable_region_on_the_best_branch(bank):
    seg = branch_segmentation()
    scene = Scene.from_segmentation(seg, bank)
    assert scene.graspable(IT) is None and scene.graspable(IB) is None
    assert scene.graspable(IA) is not None and scene.graspable(IC) is not None
    d = nbo_plan(scene, IT, full_estimate())
    assert d.region_index == IC and d.bag_name == "C" and not d.is_target
    assert d.nbo.branch == [IT, IB, IC]
    assert d.nbo.branches[0][:2] == ([IT, IB, IC], IC) and d.nbo.branches[0][2] > 0
    assert d.nbo.branches[1][:2] == ([IT, IA], IA) and d.nbo.branches[1][2] == 0.0
    assert d.nbo.overlaps[IA] == 0.0 and d.nbo.overlaps[IB] > 0 and d.nbo.overlaps[IC] == 0.0
    assert d.nbo.best_bbox is not None and d.nbo.best_bbox.x > 0.65  # T's right end
    assert d.ok and d.grasp.response >= 0.8 and d.grasp.obstacle_response >= 0.75
    assert "Eq. 1" in d.reason
    assert {(r, p) for r, p in d.nbo.tree} == {(IT, None), (IA, IT), (IB, IT), (IC, IB)}


def test_nbo_without_estimate_uses_the_region_itself(bank):
    # T_e = the visible target: its valid boxes lie at x in [0.67, 0.70], again B's side.
    d = nbo_plan(Scene.from_segmentation(branch_segmentation(), bank), IT, None)
    assert d.region_index == IC


def test_an_unseen_target_is_sought_under_the_highest_free_top_region(bank):
    # Free top regions: A, the largest, at 0.08 m, and C, lying on B, at 0.12 m.
    seg = branch_segmentation(with_target=False)
    for d in (
        nbo_plan(Scene.from_segmentation(seg, bank), None),
        baseline_plan(Scene.from_segmentation(seg, bank), None),
    ):
        assert d.region_index == IC and "not seen: highest" in d.reason
    paper = PlannerConfig(unseen_target_order="area")  # REGIONWITHMAXAREA
    for d in (
        nbo_plan(Scene.from_segmentation(seg, bank), None, None, paper),
        baseline_plan(Scene.from_segmentation(seg, bank), None, paper),
    ):
        assert d.region_index == IA and "not seen: largest" in d.reason
    with pytest.raises(ConfigError, match="field 'unseen_target_order'.*allowed values: area"):
        BaselinePlanner(PlannerConfig(unseen_target_order="largest"), GRIPPER, GRID)


def test_a_decision_gives_the_bag_ends_on_its_long_axis_far_first(bank):
    # A 0.14 x 0.07 m bag along y; its grasp moved 4 cm from its middle towards -y.
    seg = Segmentation(
        regions=[region(0, box_pts(0.57, 0.64, -0.07, 0.07, 0.04), "T")],
        target_index=0,
        on_top={0: []},
    )
    scene = Scene.from_segmentation(seg, bank)
    d = nbo_plan(scene, 0)
    assert d.ok and d.ends_W.shape == (2, 3)
    np.testing.assert_allclose(sorted(d.ends_W[:, 1]), [-0.07, 0.07], atol=0.006)
    g = dataclasses.replace(d.grasp, y=-0.04)
    ends = bag_ends(scene, 0, g)
    np.testing.assert_allclose(ends[:, :2], [[d.grasp.x, 0.07], [d.grasp.x, -0.07]], atol=0.006)
    g = dataclasses.replace(d.grasp, y=0.04)
    np.testing.assert_allclose(bag_ends(scene, 0, g)[:, 1], [-0.07, 0.07], atol=0.006)


def test_nbo_and_baseline_take_a_graspable_target(bank):
    seg = Segmentation(
        regions=[
            region(0, box_pts(*T, 0.04), "T"),
            region(1, box_pts(0.50, 0.60, 0.10, 0.18, 0.04), "D"),
        ],
        target_index=0,
        on_top={0: [], 1: []},
    )
    for d in (
        nbo_plan(Scene.from_segmentation(seg, bank), 0),
        baseline_plan(Scene.from_segmentation(seg, bank), 0),
    ):
        assert d.region_index == 0 and d.is_target and d.ok


def test_baseline_takes_the_largest_free_top_region(bank):
    d = baseline_plan(Scene.from_segmentation(branch_segmentation(), bank), IT)
    assert d.region_index == IA and d.ok and "largest" in d.reason


def test_baseline_skips_an_ungraspable_largest_top_region(bank):
    # W is the largest top region but 0.15 m wide both ways: wider than the gripper opens.
    seg = Segmentation(
        regions=[
            region(0, box_pts(0.45, 0.60, 0.05, 0.20, 0.04), "W"),
            region(1, box_pts(0.65, 0.79, -0.20, -0.12, 0.04), "S"),
            region(2, box_pts(0.62, 0.72, 0.00, 0.05, 0.04), "X"),
        ],
        target_index=None,
        on_top={0: [], 1: [], 2: []},
    )
    d = baseline_plan(Scene.from_segmentation(seg, bank), None)
    assert d.region_index == 1 and "not graspable" in d.reason


def test_no_graspable_region_gives_no_grasp(bank):
    seg = Segmentation(
        regions=[region(0, box_pts(0.45, 0.60, 0.05, 0.20, 0.04), "W")],
        target_index=None,
        on_top={0: []},
    )
    d = nbo_plan(Scene.from_segmentation(seg, bank), None)
    assert not d.ok and d.region_index is None and d.grasp is None


def packed_end_of_row() -> Segmentation:
    # Three bags packed side by side along their long sides, 5 mm apart, the target T (5 cm
    # high) at one end of the row, its neighbours lower (2.5 cm): a grasp across a bag needs
    # finger room on both long sides and along it the bag is longer than the jaws open, so
    # VALIDGRASPOBST accepts no pose on any region, although over the lower neighbour the pads
    # would still reach T's side.
    return Segmentation(
        regions=[
            region(0, box_pts(0.53, 0.67, -0.1325, -0.0475, 0.05), "T"),
            region(1, box_pts(0.53, 0.67, -0.0425, 0.0425, 0.025), "X"),
            region(2, box_pts(0.53, 0.67, 0.0475, 0.1325, 0.025), "Y"),
        ],
        target_index=0,
        on_top={0: [], 1: [], 2: []},
    )


def test_without_any_valid_grasp_nor_push_the_least_obstructed_one_is_tried(bank):
    # With no yielding grasp or push allowed, the planners do not give up: they try the grasp
    # VALIDGRASPOBST comes closest to accepting.
    seg = packed_end_of_row()
    config = PlannerConfig(grasp=dataclasses.replace(bank.config, yield_depth=0.0))
    config.push.enabled = False
    flat = GraspFilterBank(bank.grid, config.grasp, bank.gripper)
    scene = Scene.from_segmentation(seg, flat)
    assert all(scene.graspable(k) is None for k in range(3))
    for plan in (nbo_plan, baseline_plan):
        d = plan(Scene.from_segmentation(seg, flat), 0, config=config)
        assert d.ok and d.region_index == 0 and d.is_target, d.reason
        assert "least obstructed" in d.reason
        assert d.grasp.obstacle_response < bank.config.grasp_obst_th
        assert abs(d.grasp.X_WG.translation()[1] + 0.09) < 0.03  # on T


def test_without_any_valid_grasp_a_yielding_grasp_comes_first_then_a_push(bank):
    seg = packed_end_of_row()
    for plan in (nbo_plan, baseline_plan):
        d = plan(Scene.from_segmentation(seg, bank), 0)
        assert d.ok and d.is_target and "yielding grasp" in d.reason, d.reason
        assert d.grasp.yielding > 0
    config = PlannerConfig(grasp=dataclasses.replace(bank.config, yield_depth=0.0))
    flat = GraspFilterBank(bank.grid, config.grasp, bank.gripper)
    for plan in (nbo_plan, baseline_plan):
        d = plan(Scene.from_segmentation(seg, flat), 0, config=config)
        assert d.is_push and not d.ok and "push" in d.reason, d.reason
        assert 0 in d.push.graspable  # predicted to make the target graspable


def test_a_bag_cut_by_the_image_border_is_left_alone_but_the_target_is_not(bank):
    # A region reaching the image's last column may go on out of view. A bag there is left
    # alone; the target there (set down off its place at the edge of the view) is still tried.
    def seen(reg, max_col):
        reg.mask = np.zeros((480, 640), bool)
        reg.pixels = np.array([[240, 300], [250, max_col]])
        return reg

    t = seen(region(0, box_pts(0.55, 0.67, -0.035, 0.035, 0.04), "T"), 600)
    x = seen(region(1, box_pts(0.45, 0.59, 0.10, 0.185, 0.04), "X"), 639)
    assert x.cut_by_image_border and not t.cut_by_image_border
    scene = Scene.from_segmentation(
        Segmentation(regions=[t, x], target_index=None, on_top={0: [], 1: []}), bank
    )
    assert scene.leave_alone(1) and not scene.leave_alone(0)
    d = nbo_plan(scene, None)
    assert d.ok and d.region_index == 0  # the larger bag X is cut: T is taken
    t.pixels = np.array([[240, 300], [250, 639]])
    seg = Segmentation(regions=[t], target_index=0, on_top={0: []})
    for plan in (nbo_plan, baseline_plan):
        d = plan(Scene.from_segmentation(seg, bank), 0)
        assert d.ok and d.is_target


# -- the LeafSystems ------------------------------------------------------------------------------


_eval = planner_decision


def test_planner_systems_with_fixed_inputs():
    cfg = PlannerConfig()
    seg = branch_segmentation()
    nbo = NextBestOption(cfg, GRIPPER, GRID)
    base = BaselinePlanner(cfg, GRIPPER, GRID)
    for s in (nbo, base):
        assert [s.get_input_port(i).get_name() for i in range(s.num_input_ports())] == [
            "segmentation",
            "target_estimate",
            "exclusions",
        ]
        assert [s.get_output_port(i).get_name() for i in range(s.num_output_ports())] == [
            "decision"
        ]
    assert (nbo.get_name(), base.get_name()) == ("nbo_planner", "baseline_planner")

    d = _eval(nbo, seg, full_estimate())
    assert isinstance(d, PlanDecision) and d.ok
    assert d.what == "C" and not d.is_target
    assert d.region_index == IC and d.nbo.branch == [IT, IB, IC]
    assert d.nbo.estimate_method == "icp" and d.elapsed_ms > 0
    info = json.loads(json.dumps(decision_info(d)))  # what the episode log writes
    assert (info["planner"], info["bag"], info["region"], info["is_target"]) == (
        "nbo",
        "C",
        IC,
        False,
    )
    assert info["branch"] == [IT, IB, IC] and info["estimate_method"] == "icp"
    assert (info["grasp"]["x"], info["grasp"]["y"]) == (round(d.grasp.x, 4), round(d.grasp.y, 4))
    assert info["branches"][0]["branch"] == [IT, IB, IC]
    assert info["branches"][0]["first_graspable"] == IC

    d = _eval(base, seg, full_estimate())
    assert d.ok and d.what == "A" and d.nbo is None  # the baseline uses no estimate

    # A graspable target: the decision says so and names its reference point O.
    lone = Segmentation(regions=[region(0, box_pts(*T, 0.04), "T")], target_index=0, on_top={0: []})
    d = _eval(nbo, lone, full_estimate())
    assert d.ok and d.is_target and d.nbo.estimate_method is None
    assert np.allclose(d.p_WO[:2], [0.60, 0.0], atol=0.005)


def test_nbo_uses_the_target_estimate_it_is_given():
    # T's visible parts are both on B's side, and *BBox on them lies at T's right end, under B.
    # A T_e that reaches far to the left (as if T were longer, out from under A) moves *BBox
    # there, clear of every region: giving NBO no estimate, or the wrong one, changes *BBox and
    # the reasoning, so the port is read.
    seg = branch_segmentation()
    nbo = NextBestOption(PlannerConfig(), GRIPPER, GRID)
    left = TargetEstimate(points=box_pts(0.45, 0.60, -0.035, 0.035, 0.04), method="icp")
    d = _eval(nbo, seg, left)
    assert d.nbo.best_bbox.x < 0.50 and all(v == 0.0 for v in d.nbo.overlaps.values())
    assert "Eq. 1" not in d.reason
    d = _eval(nbo, seg, full_estimate())
    assert d.nbo.best_bbox.x > 0.65 and d.what == "C" and "Eq. 1" in d.reason


def layered_regions(bags, size=(0.14, 0.085)):
    """The visible regions of flat bags (name, x, y, yaw deg, top z), lower ones hidden where
    higher ones cover them."""
    full = [
        rectangle_points(x, y, size[0], size[1], np.radians(yaw), z) for _, x, y, yaw, z in bags
    ]

    regs = []
    for k, (name, _, _, _, z) in enumerate(bags):
        keep = np.ones(len(full[k]), bool)
        for _, x2, y2, yaw2, z2 in bags:
            if z2 > z:
                keep &= ~in_rotated_rectangle(full[k], x2, y2, size[0], size[1], np.radians(yaw2))
        regs.append(region(k, full[k][keep], name))
    return regs, full


def test_eq1_scores_the_branch_up_to_its_first_graspable_region(bank):
    # red (target) under orange (left end), yellow (right end) and green (across its +y side,
    # also resting on orange and yellow). *BBox is in red's middle, under green; its padding
    # touches yellow a little. Branch red-yellow-green has the largest total overlap, but its
    # first graspable region is yellow, which uncovers almost nothing: NBO takes green (the
    # part up to the first graspable region counts), as the oracle does on the same pile
    # (tests/truth/test_oracle.py).
    regs, full = layered_regions(
        [
            ("red", 0.60, 0.00, 0, 0.04),
            ("orange", 0.52, 0.00, 90, 0.08),
            ("yellow", 0.68, 0.01, 90, 0.08),
            ("green", 0.60, 0.075, 0, 0.12),
        ]
    )
    seg = Segmentation(regions=regs, target_index=0, on_top={0: [1, 2, 3], 1: [3], 2: [3], 3: []})
    scene = Scene.from_segmentation(seg, bank)
    assert all(scene.graspable(k) is not None for k in (1, 2, 3))
    d = nbo_plan(scene, 0, TargetEstimate(points=full[0], method="icp"))
    assert d.bag_name == "green" and d.nbo.branch == [0, 3]
    assert d.nbo.overlaps[3] > 10 * d.nbo.overlaps[2] > 0  # green covers *BBox, yellow only its rim
    by_branch = {tuple(b): (r_i, ov) for b, r_i, ov in d.nbo.branches}
    assert by_branch[(0, 2, 3)][0] == 2 and by_branch[(0, 2, 3)][1] < by_branch[(0, 3)][1]


def test_bbox_cost_removals_counts_what_must_go(bank):
    # In the branch scene the right end's box touches only B, but clearing B means removing C
    # first (2 removals); the left end is under A alone (1 removal). With bbox_cost "removals"
    # *BBox moves to the left end and NBO takes A, as the oracle does.
    cfg = PlannerConfig(bbox_cost="removals")
    d = nbo_plan(Scene.from_segmentation(branch_segmentation(), bank), IT, full_estimate(), cfg)
    assert d.nbo.best_bbox.x < 0.59 and d.region_index == IA and d.nbo.branch == [IT, IA]
    assert d.nbo.overlaps[IB] == 0.0 and d.nbo.overlaps[IA] > 0
    with pytest.raises(ConfigError, match="field 'bbox_cost'"):
        NextBestOption(PlannerConfig(bbox_cost="fewest"), GRIPPER, GRID)
    with pytest.raises(ConfigError, match="field 'grasp.clearance'"):
        NextBestOption(PlannerConfig(grasp=GraspConfig(clearance=0.05)), GRIPPER, GRID)


def test_excluded_grasps_and_objects_are_not_proposed_again(bank):
    seg = branch_segmentation()
    g = baseline_plan(Scene.from_segmentation(seg, bank), IT).grasp  # A's best grasp
    # That grasp excluded: the baseline still takes A, by another grasp at least 2 cm or
    # 20 degrees away.
    ex = Exclusions(grasps=[Exclusion(g.x, g.y, g.theta, "missed")])
    d = baseline_plan(Scene.from_segmentation(seg, bank, ex), IT)
    assert d.what == "A"
    assert np.hypot(d.grasp.x - g.x, d.grasp.y - g.y) >= 0.02 or abs(
        (d.grasp.theta - g.theta + np.pi / 2) % np.pi - np.pi / 2
    ) >= np.radians(20)
    # A excluded as an object: the next largest free top region (C).
    ex = Exclusions(objects=[[0.535, 0.0]])
    scene = Scene.from_segmentation(seg, bank, ex)
    assert scene.graspable(IA) is None and scene.excluded_object(IA)
    assert baseline_plan(scene, IT).what == "C"
    # Through the system's port.
    base = BaselinePlanner(PlannerConfig(), GRIPPER, GRID)
    ctx = base.CreateDefaultContext()
    base.GetInputPort("segmentation").FixValue(ctx, seg)
    base.GetInputPort("exclusions").FixValue(ctx, ex)
    d = base.GetOutputPort("decision").Eval(ctx)
    assert d.what == "C" and d.target_W is not None


def test_blockers_are_what_stands_where_the_fingers_go(bank):
    # The target T with a bag X lying beside it, across the strip the fingers need on T's
    # long side but not on it (so not in the on-top graph), and a larger bag F far away.
    # X and Y block T's grasps; F, far away, blocks nothing.
    t = region(0, box_pts(0.55, 0.67, -0.035, 0.035, 0.04), "T")
    x = region(1, box_pts(0.56, 0.66, 0.04, 0.10, 0.04), "X")
    x2 = region(2, box_pts(0.56, 0.66, -0.10, -0.04, 0.04), "Y")
    far = region(3, box_pts(0.45, 0.61, 0.15, 0.235, 0.04), "F")
    seg = Segmentation(regions=[t, x, x2, far], target_index=0, on_top={0: [], 1: [], 2: [], 3: []})
    scene = Scene.from_segmentation(seg, bank)
    assert scene.graspable(0) is None and all(scene.graspable(k) is not None for k in (1, 2, 3))
    block = blockers(scene, [0])
    assert set(block) == {1, 2} and all(0 < v <= 1 for v in block.values())
    assert blockers(scene, [3]) == {}  # F is graspable: nothing blocks it


def test_a_camera_that_sees_nothing_gives_no_grasp_with_the_reason():
    # What the segmenter gives for an all-NaN depth or an all-table image (test_perception):
    # no region. Each planner then proposes nothing and says why; the supervisor ends the
    # episode with that reason (test_supervisor).
    empty = Segmentation(regions=[], target_index=None, on_top={})
    for system in (
        NextBestOption(PlannerConfig(), GRIPPER, GRID),
        BaselinePlanner(PlannerConfig(), GRIPPER, GRID),
    ):
        d = _eval(system, empty)
        assert not d.ok and d.reason, system.get_name()
        info = json.loads(json.dumps(decision_info(d)))
        assert info["grasp"] is None and info["reason"] == d.reason
        assert info["bag"] is None and info["branch"] == [] and info["task"] is None


def test_a_target_cut_by_the_image_edge_is_grasped_across_its_estimated_whole_shape():
    # The target, 16 x 7.6 cm, longer than the jaws open, lies across the image's edge at
    # y = -0.49: only a 2.8 cm strip of its width is in view. On the strip alone the best grasp
    # closes across the strip and O (set down at the place) is the strip's middle, 2.4 cm off
    # the bag's. With T_e (the whole bag) NBO reads the estimate for a cut target, the part
    # out of view joins the region, and the grasp closes across the bag's middle.
    full = box_pts(0.52, 0.68, -0.538, -0.462, 0.04)
    t = region(0, full[full[:, 1] >= -0.49], "T")
    t.mask = np.zeros((480, 640), bool)
    t.pixels = np.array([[479, 300], [400, 320]])  # reaches the last row: cut
    seg = Segmentation(
        regions=[t],
        target_index=0,
        on_top={0: []},
        view_xy=np.array([[0.0, -0.49], [1.0, -0.49], [1.0, 0.6], [0.0, 0.6]]),
        camera_position=np.array([0.5, 0.0, 1e6]),
    )
    assert t.cut_by_image_border
    nbo = NextBestOption(PlannerConfig(), GRIPPER, GRID)
    on_strip = _eval(nbo, seg, TargetEstimate())  # "no estimate": the strip alone
    assert on_strip.ok and on_strip.grasp.object_width < 0.04
    assert abs(on_strip.p_WO[1] + 0.476) < 0.005
    te = TargetEstimate(points=full, footprint=None, method="icp")
    d = _eval(nbo, seg, te)
    assert d.ok and d.is_target, d.reason
    assert abs(d.grasp.object_width - 0.076) < 0.015
    assert np.hypot(d.grasp.x - 0.60, d.grasp.y + 0.50) < 0.015
    assert np.hypot(d.p_WO[0] - 0.60, d.p_WO[1] + 0.50) < 0.01


def test_the_scene_takes_a_firm_grasp_over_a_shallow_one_nearer_the_middle():
    # T (top 0.07 m) lies with its -x half on L (top 0.046 m), which reaches out beside T on
    # both sides: a grasp there stops the fingertips 1 cm above L and the pads reach 1.4 cm
    # down T; over T's +x half they reach down to the table. With the preference the grasp is
    # over the table although it is farther from T's middle; without it, over L.
    T = (0.52, 0.68, -0.035, 0.035)
    L = (0.50, 0.60, -0.10, 0.10)
    seg = Segmentation(
        regions=[region(0, box_pts(*T, 0.07), "T"), region(1, minus(box_pts(*L, 0.046), T), "L")],
        target_index=0,
        on_top={0: [], 1: [0]},
    )
    firm = Scene.from_segmentation(seg, GraspFilterBank(GRID, GraspConfig(), GRIPPER))
    g = firm.graspable(0)
    assert g.z_support == 0.0 and g.pad_contact >= 0.015 and g.x > 0.60
    flat = Scene.from_segmentation(
        seg, GraspFilterBank(GRID, GraspConfig(firm_pad_contact=0.0), GRIPPER)
    )
    g = flat.graspable(0)
    assert np.isclose(g.z_support, 0.046) and 0.01 <= g.pad_contact < 0.015


def test_decision_info_rounds_and_names_every_field_of_a_hand_built_decision():
    from pydrake.math import RigidTransform, RotationMatrix

    from pile_retrieval.systems.grasping import Grasp
    from pile_retrieval.systems.plan_types import NboDetails, TaskDetails, TruthDetails
    from pile_retrieval.systems.task_grasping import TaskCandidate

    g = Grasp(
        X_WG=RigidTransform([0.612345, -0.054321, 0.0456789]),
        width=0.0912345,
        x=0.612345,
        y=-0.054321,
        theta=np.radians(30.04),
        object_width=0.0712345,
        response=0.98765,
        obstacle_response=0.87654,
        z_top=0.0801234,
        z_support=0.0401234,
        pad_contact=0.0123456,
    )
    box = dataclasses.replace(
        g, corners_W=np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.812345]])
    )
    X_WG = np.eye(4)
    X_WG[:3, :3] = RotationMatrix.MakeXRotation(np.pi).matrix()  # approach straight down
    X_WG[:3, 3] = [0.5, 0.1, 0.2]
    cands = [
        TaskCandidate(
            X_WG, np.zeros(3), m_suit=0.123456, suitable=True, valid=True, obstacles={1: 3, 2: 4}
        ),
        TaskCandidate(X_WG, np.zeros(3), suitable=True),
        TaskCandidate(X_WG, np.zeros(3), valid=True),
    ]
    nbo = NboDetails(
        branch=[3, 1, 2],
        branches=[([3, 1, 2], 2, 1.23456e-4), ([3, 0], None, 0.0)],
        overlaps={0: 0.0, 1: 2.5e-4},
        best_bbox=box,
        tree=[(3, None), (1, 3)],
        estimate_method="icp",
    )
    d = PlanDecision(
        planner="nbo",
        region_index=2,
        bag_name="C",
        is_target=False,
        grasp=g,
        reason="r",
        nbo=nbo,
        truth=TruthDetails(removals=["A"], min_removals=1),
        target_W=np.array([0.55556, 0.0, 0.04]),
        elapsed_ms=12.3456,
        task=TaskDetails(name="pour", suit_threshold=0.25, candidates=cands, grasp=cands[0]),
    )
    info = decision_info(d)
    assert json.loads(json.dumps(info)) == info
    assert info["grasp"] == {
        "x": 0.6123,
        "y": -0.0543,
        "theta_deg": 30.0,
        "width": 0.0912,
        "object_width": 0.0712,
        "response": 0.988,
        "obstacle_response": 0.877,
        "xyz": [0.6123, -0.0543, 0.0457],
        "z_top": 0.0801,
        "z_support": 0.0401,
        "pad_contact": 0.0123,
        "yielding": 0.0,
    }
    assert info["kind"] == "pick" and info["push"] is None
    assert info["best_bbox"] == {
        "x": 0.6123,
        "y": -0.0543,
        "theta_deg": 30.0,
        "object_width": 0.0712,
        "response": 0.988,
        "corners": [[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.8123]],
    }
    assert {k: info[k] for k in ("planner", "region", "bag", "is_target", "reason")} == {
        "planner": "nbo",
        "region": 2,
        "bag": "C",
        "is_target": False,
        "reason": "r",
    }
    assert info["branch"] == [3, 1, 2]
    assert info["branches"] == [
        {"branch": [3, 1, 2], "first_graspable": 2, "overlap_cm2": 1.235},
        {"branch": [3, 0], "first_graspable": None, "overlap_cm2": 0.0},
    ]
    assert info["overlaps_cm2"] == {"0": 0.0, "1": 2.5}
    assert info["tree"] == [[3, None], [1, 3]]
    assert (info["removals"], info["min_removals"]) == (["A"], 1)
    assert (info["estimate_method"], info["plan_ms"]) == ("icp", 12.3)
    assert info["target_seen_at"] == [0.5556, 0.0, 0.04]
    assert info["task"] == {
        "task": "pour",
        "suit_threshold": 0.25,
        "candidates": 3,
        "valid": 2,
        "suitable": 2,
        "valid_and_suitable": 1,
        "grasp": {
            "m_suit": 0.1235,
            "suitable": True,
            "obstacle_points": 7,
            "xyz": [0.5, 0.1, 0.2],
            "approach": [0.0, -0.0, -1.0],
        },
    }
