"""Known-answer tests of systems/planner.py on hand-built scenes of flat rectangular bags.

The branch scene (top view, x to the right; heights of the top faces in brackets):

    T  target  x in [0.50, 0.70], |y| <= 0.035  (0.04)   lies under A and B
    A          x in [0.50, 0.57], |y| <= 0.09   (0.08)   across T's left end
    B          x in [0.60, 0.67], |y| <= 0.09   (0.08)   across T's right part
    C          x in [0.615, 0.655], |y| <= 0.09 (0.12)   along B, on top of it

T shows only x in [0.57, 0.60] and [0.67, 0.70]. *BBox on T_e is at T's right end (its
padding touches only B), so Eq. 1 picks the branch T-B-C, and B (with C on it) is not
graspable: NBO removes C. The baseline removes the largest free top region, A. After
removing A the whole left end of T is free: the oracle's minimum is one removal (A).
"""

import json

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from systems.grasping import GraspFilterBank, rectangle_points
from systems.perception import Region, Segmentation
from systems.pick_and_place import Decision as PickDecision
from systems.planner import (BagPoints, BaselinePlanner, NextBestOption, OraclePlanner,
                             PileTruth, PlanDecision, PlannerConfig, Scene, baseline_plan,
                             branches, build_tree, nbo_plan, oracle_plan, scene_from_truth)
from systems.registration import TargetEstimate
from systems.table_grid import TableGrid

GRID = TableGrid()
T = (0.50, 0.70, -0.035, 0.035)
A = (0.50, 0.57, -0.09, 0.09)
B = (0.60, 0.67, -0.09, 0.09)
C = (0.615, 0.655, -0.09, 0.09)
IA, IB, IC, IT = 0, 1, 2, 3


@pytest.fixture(scope="module")
def bank():
    return GraspFilterBank(GRID)


def box_pts(x0, x1, y0, y1, z):
    return rectangle_points((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0, z)


def minus(pts, *boxes):
    keep = np.ones(len(pts), bool)
    for (x0, x1, y0, y1) in boxes:
        keep &= ~((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1))
    return pts[keep]


def region(i, pts, name):
    return Region(id=i, mask=np.zeros((1, 1), bool), points=pts, boundary=np.zeros((0, 3)),
                  mean_rgb=np.zeros(3), color_name=name)


def branch_segmentation(with_target=True) -> Segmentation:
    regs = [region(IA, box_pts(*A, 0.08), "A"),
            region(IB, minus(box_pts(*B, 0.08), C), "B"),
            region(IC, box_pts(*C, 0.12), "C")]
    on_top = {IA: [], IB: [IC], IC: []}
    if not with_target:
        return Segmentation(regions=regs, target_index=None, on_top=on_top)
    regs.append(region(IT, minus(box_pts(*T, 0.04), A, B), "T"))
    on_top[IT] = [IA, IB]
    return Segmentation(regions=regs, target_index=IT, on_top=on_top)


def full_estimate() -> TargetEstimate:
    return TargetEstimate(points=box_pts(*T, 0.04), method="icp")


def branch_truth(names=("A", "B", "C", "T")) -> PileTruth:
    boxes = {"A": (A, 0.08), "B": (B, 0.08), "C": (C, 0.12), "T": (T, 0.04)}
    return PileTruth(bags=[BagPoints(n, box_pts(*boxes[n][0], boxes[n][1])) for n in names],
                     target="T")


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
    assert d.branch == [IT, IB, IC]
    assert d.branches[0][:2] == ([IT, IB, IC], IC) and d.branches[0][2] > 0
    assert d.branches[1][:2] == ([IT, IA], IA) and d.branches[1][2] == 0.0
    assert d.overlaps[IA] == 0.0 and d.overlaps[IB] > 0 and d.overlaps[IC] == 0.0
    assert d.best_bbox is not None and d.best_bbox.x > 0.65  # T's right end
    assert d.ok and d.grasp.response >= 0.8 and d.grasp.obstacle_response >= 0.75
    assert "Eq. 1" in d.reason
    assert {(r, p) for r, p in d.tree} == {(IT, None), (IA, IT), (IB, IT), (IC, IB)}


def test_nbo_without_estimate_uses_the_region_itself(bank):
    # T_e = the visible target: its valid boxes lie at x in [0.67, 0.70], again B's side.
    d = nbo_plan(Scene.from_segmentation(branch_segmentation(), bank), IT, None)
    assert d.region_index == IC


def test_nbo_target_not_seen_takes_the_largest_free_top_region(bank):
    seg = branch_segmentation(with_target=False)
    d = nbo_plan(Scene.from_segmentation(seg, bank), None)
    assert d.region_index == IA and "not seen" in d.reason


def test_nbo_and_baseline_take_a_graspable_target(bank):
    seg = Segmentation(regions=[region(0, box_pts(*T, 0.04), "T"),
                                region(1, box_pts(0.50, 0.60, 0.10, 0.18, 0.04), "D")],
                       target_index=0, on_top={0: [], 1: []})
    for d in (nbo_plan(Scene.from_segmentation(seg, bank), 0),
              baseline_plan(Scene.from_segmentation(seg, bank), 0)):
        assert d.region_index == 0 and d.is_target and d.ok


def test_baseline_takes_the_largest_free_top_region(bank):
    d = baseline_plan(Scene.from_segmentation(branch_segmentation(), bank), IT)
    assert d.region_index == IA and d.ok and "largest" in d.reason


def test_baseline_skips_an_ungraspable_largest_top_region(bank):
    # W is the largest top region but 0.15 m wide both ways: wider than the gripper opens.
    seg = Segmentation(regions=[region(0, box_pts(0.45, 0.60, 0.05, 0.20, 0.04), "W"),
                                region(1, box_pts(0.65, 0.79, -0.20, -0.12, 0.04), "S"),
                                region(2, box_pts(0.62, 0.72, 0.00, 0.05, 0.04), "X")],
                       target_index=None, on_top={0: [], 1: [], 2: []})
    d = baseline_plan(Scene.from_segmentation(seg, bank), None)
    assert d.region_index == 1 and "not graspable" in d.reason


def test_no_graspable_region_gives_no_grasp(bank):
    seg = Segmentation(regions=[region(0, box_pts(0.45, 0.60, 0.05, 0.20, 0.04), "W")],
                       target_index=None, on_top={0: []})
    d = nbo_plan(Scene.from_segmentation(seg, bank), None)
    assert not d.ok and d.region_index is None
    pd = d.to_pick_decision(PlannerConfig())
    assert pd.kind == "give_up" and pd.request is None


# -- oracle ---------------------------------------------------------------------------------------


def test_truth_on_top_from_points(bank):
    s = scene_from_truth(branch_truth(), bank)
    assert sorted(s.on_top[IT]) == [IA, IB, IC] and s.on_top[IB] == [IC]
    assert s.on_top[IA] == [] and s.on_top[IC] == []


def test_oracle_minimum_removals(bank):
    d = oracle_plan(branch_truth(), bank)
    assert d.removals == ["A"] and d.min_removals == 1 and d.bag_name == "A" and d.ok
    # Without A the target is graspable now.
    d = oracle_plan(branch_truth(("B", "C", "T")), bank)
    assert d.min_removals == 0 and d.is_target and d.ok


def test_oracle_must_clear_a_stack_in_order(bank):
    # A short target (0.12 m) whose middle is covered by B, with C on B: the ends are too short
    # for a pad plus its padding, B cannot go before C. Minimum: C, then B.
    t, b, c = (0.56, 0.68, -0.035, 0.035), (0.585, 0.655, -0.09, 0.09), (0.60, 0.64, -0.09, 0.09)
    truth = PileTruth(bags=[BagPoints("T", box_pts(*t, 0.04)), BagPoints("B", box_pts(*b, 0.08)),
                            BagPoints("C", box_pts(*c, 0.12))], target="T")
    d = oracle_plan(truth, bank)
    assert d.removals == ["C", "B"] and d.min_removals == 2 and d.bag_name == "C"


def test_oracle_names_the_covering_region(bank):
    d = oracle_plan(branch_truth(), bank, branch_segmentation())
    assert d.region_index == IA


def test_bad_truth_is_one_clear_error(bank):
    with pytest.raises(ValueError, match="names no bag"):
        oracle_plan(PileTruth(bags=[BagPoints("A", box_pts(*A, 0.04))], target="T"), bank)


# -- the LeafSystems ------------------------------------------------------------------------------


def _eval(system, seg, te=None, truth=None):
    ctx = system.CreateDefaultContext()
    system.GetInputPort("segmentation").FixValue(ctx, seg)
    if te is not None:
        system.GetInputPort("target_estimate").FixValue(ctx, te)
    if truth is not None:
        system.GetInputPort("ground_truth").FixValue(ctx, truth)
    return (system.GetOutputPort("decision").Eval(ctx), system.GetOutputPort("plan").Eval(ctx))


def test_planner_systems_with_fixed_inputs(bank):
    cfg = PlannerConfig(place=[0.3, -0.45, 0.05], drop=[0.3, 0.45, 0.05])
    seg = branch_segmentation()
    nbo = NextBestOption(GRID, cfg, bank)
    base = BaselinePlanner(GRID, cfg, bank)
    oracle = OraclePlanner(GRID, cfg, bank)
    for s in (nbo, base):
        assert [s.get_input_port(i).get_name() for i in range(s.num_input_ports())] == \
            ["segmentation", "target_estimate"]
    assert oracle.HasInputPort("ground_truth")
    for s in (nbo, base, oracle):
        assert s.HasOutputPort("decision") and s.HasOutputPort("plan")

    dec, plan = _eval(nbo, seg, full_estimate())
    assert isinstance(dec, PickDecision) and isinstance(plan, PlanDecision)
    assert dec.kind == "pick" and dec.what == "C" and not dec.is_target
    assert plan.region_index == IC and plan.branch == [IT, IB, IC]
    assert np.allclose(dec.request.place, cfg.drop)
    assert np.allclose(dec.request.X_WG.GetAsMatrix4(), plan.grasp.X_WG.GetAsMatrix4())
    assert dec.request.width == plan.grasp.width
    json.dumps(dec.info)  # the episode log must be able to write it

    # NBO with the estimate port left unconnected (T_e = the visible target).
    dec, plan = _eval(nbo, seg)
    assert dec.what == "C"

    dec, plan = _eval(base, seg)
    assert dec.kind == "pick" and dec.what == "A"

    dec, plan = _eval(oracle, seg, truth=branch_truth())
    assert dec.kind == "pick" and dec.what == "A" and plan.min_removals == 1

    # A graspable target goes to config.place.
    lone = Segmentation(regions=[region(0, box_pts(*T, 0.04), "T")], target_index=0,
                        on_top={0: []})
    dec, plan = _eval(nbo, lone)
    assert dec.kind == "pick" and dec.is_target and np.allclose(dec.request.place, cfg.place)
    p_WO = dec.request.X_WG.multiply(dec.request.p_GO)
    assert np.allclose(p_WO[:2], [0.60, 0.0], atol=0.005)


def test_planner_swaps_into_a_diagram(bank):
    # The planners build into a diagram with their inputs exported (as the episode does).
    builder = DiagramBuilder()
    nbo = builder.AddSystem(NextBestOption(GRID, PlannerConfig(), bank))
    builder.ExportInput(nbo.GetInputPort("segmentation"), "segmentation")
    builder.ExportOutput(nbo.GetOutputPort("decision"), "decision")
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    diagram.GetInputPort("segmentation").FixValue(ctx, branch_segmentation())
    assert diagram.GetOutputPort("decision").Eval(ctx).what == "C"


def _layered(bags, size=(0.14, 0.085)):
    """Visible regions and the true on-top graph of flat bags (name, x, y, yaw deg, top z)."""
    full = [rectangle_points(x, y, size[0], size[1], np.radians(yaw), z)
            for _, x, y, yaw, z in bags]

    def inside(p, x, y, yaw):
        c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
        u, v = (p[:, 0] - x) * c + (p[:, 1] - y) * s, -(p[:, 0] - x) * s + (p[:, 1] - y) * c
        return (np.abs(u) <= size[0] / 2) & (np.abs(v) <= size[1] / 2)
    regs = []
    for k, (name, _, _, _, z) in enumerate(bags):
        keep = np.ones(len(full[k]), bool)
        for m, (_, x2, y2, yaw2, z2) in enumerate(bags):
            if z2 > z:
                keep &= ~inside(full[k], x2, y2, yaw2)
        regs.append(region(k, full[k][keep], name))
    truth = PileTruth(bags=[BagPoints(b[0], full[k]) for k, b in enumerate(bags)],
                      target=bags[0][0])
    return regs, truth


def test_eq1_scores_the_branch_up_to_its_first_graspable_region(bank):
    # red (target) under orange (left end), yellow (right end) and green (across its +y side,
    # also resting on orange and yellow). *BBox is in red's middle, under green; its padding
    # touches yellow a little. Branch red-yellow-green has the largest total overlap, but its
    # first graspable region is yellow, which uncovers almost nothing: NBO takes green (the
    # part up to the first graspable region counts), as the oracle does.
    regs, truth = _layered([("red", 0.60, 0.00, 0, 0.04), ("orange", 0.52, 0.00, 90, 0.08),
                            ("yellow", 0.68, 0.01, 90, 0.08), ("green", 0.60, 0.075, 0, 0.12)])
    s_truth = scene_from_truth(truth, bank)
    seg = Segmentation(regions=regs, target_index=0, on_top=s_truth.on_top)
    scene = Scene.from_segmentation(seg, bank)
    assert all(scene.graspable(k) is not None for k in (1, 2, 3))
    d = nbo_plan(scene, 0, TargetEstimate(points=truth.bags[0].points, method="icp"))
    assert d.bag_name == "green" and d.branch == [0, 3]
    assert d.overlaps[3] > 10 * d.overlaps[2] > 0  # green covers *BBox, yellow only its rim
    by_branch = {tuple(b): (r_i, ov) for b, r_i, ov in d.branches}
    assert by_branch[(0, 2, 3)][0] == 2 and by_branch[(0, 2, 3)][1] < by_branch[(0, 3)][1]
    assert oracle_plan(truth, bank).removals == ["green"]


def test_pile_truth_from_cell_poses(bank):
    from pydrake.math import RigidTransform, RollPitchYaw
    from systems.planner import PileTruthFromPoses, pile_truth_from_cells
    size = (0.14, 0.085, 0.04)

    def cells(x, y, z, yaw=0.0):  # three cells along the bag's x
        R = RollPitchYaw(0, 0, yaw)
        return [RigidTransform(R, [x + dx * np.cos(yaw), y + dx * np.sin(yaw), z])
                for dx in (-0.14 / 3, 0.0, 0.14 / 3)]
    poses = {"red": cells(0.60, 0.0, 0.02), "blue": cells(0.60, 0.0, 0.06, np.pi / 2),
             "gone": cells(0.30, 0.45, 0.05)}  # in the drop bin, off the grid
    sizes = {n: size for n in poses}
    truth = pile_truth_from_cells(poses, sizes, "red", GRID)
    assert [b.name for b in truth.bags] == ["red", "blue"]
    s = scene_from_truth(truth, bank)
    assert s.on_top == {0: [1], 1: []}
    # The same through the system, from a flat body-pose list.
    flat = poses["red"] + poses["blue"] + poses["gone"]
    sys_ = PileTruthFromPoses({"red": [0, 1, 2], "blue": [3, 4, 5], "gone": [6, 7, 8]}, sizes,
                              "red", GRID)
    ctx = sys_.CreateDefaultContext()
    sys_.GetInputPort("body_poses").FixValue(ctx, flat)
    t2 = sys_.GetOutputPort("ground_truth").Eval(ctx)
    assert [b.name for b in t2.bags] == ["red", "blue"]
    assert np.allclose(t2.bags[1].points, truth.bags[1].points)
    # A bag across the target's middle must go first: the oracle says so.
    d = oracle_plan(truth, bank)
    assert d.removals == ["blue"] and d.min_removals == 1


def test_bbox_cost_removals_counts_what_must_go(bank):
    # In the branch scene the right end's box touches only B, but clearing B means removing C
    # first (2 removals); the left end is under A alone (1 removal). With bbox_cost "removals"
    # *BBox moves to the left end and NBO takes A, as the oracle does.
    cfg = PlannerConfig(bbox_cost="removals")
    d = nbo_plan(Scene.from_segmentation(branch_segmentation(), bank), IT, full_estimate(), cfg)
    assert d.best_bbox.x < 0.59 and d.region_index == IA and d.branch == [IT, IA]
    assert d.overlaps[IB] == 0.0 and d.overlaps[IA] > 0
    with pytest.raises(ValueError, match="bbox_cost"):
        NextBestOption(GRID, PlannerConfig(bbox_cost="fewest"), bank)
