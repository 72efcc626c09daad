"""nbo-task on a hand-built pile: the task decides which bag goes first, and a free target is
taken by its task's part.

The pile (top view; W, metres): the mug mug_b stands at (0.60, 0) with its handle along +y
(yaw 90 deg). Bag H lies over the handle's outer half (y in [0.06, 0.145], top 0.10 m); bag R
lies on the mug like a lid (y in [-0.043, 0.042], top 0.125 m), over the whole rim. The camera
sees the mug's top where no bag is. The grasp metric is replaced by a known answer: m_suit 0.5 for a
candidate whose contact point lies in the task's part box, 3.0 otherwise (threshold 1.0), so
what is tested is the planner: candidates, their validity and obstacles, *BBox and the tree.
"""

import numpy as np
import pytest
from helpers import region

from pile_retrieval.models.household import load_object_spec
from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems import task_push
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.object_pose import object_model
from pile_retrieval.systems.plan_types import Exclusions, PlannerConfig
from pile_retrieval.systems.push_planning import seen_tops
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.task_grasping import (
    TaskCandidate,
    TaskGraspConfig,
    TaskPart,
    assess_candidate,
    fit_to_part,
    pad_contacts,
    sample_candidates,
)
from pile_retrieval.systems.task_planner import (
    mark_suitable,
    nbo_task_plan,
    set_down_upright,
    turned_candidate,
    upright_reference,
)
from pile_retrieval.systems.task_push import target_push
from pile_retrieval.truth.task_grasp import in_part

SPEC = load_object_spec("models/objects/mug_b.yaml")
H_BOX = (0.53, 0.67, 0.06, 0.145, 0.10)
R_BOX = (0.53, 0.67, -0.043, 0.042, 0.125)
IH, IR, IM = 0, 1, 2
X_WC = np.array([[1.0, 0, 0, 0.60], [0, -1.0, 0, 0.0], [0, 0, -1.0, 0.95], [0, 0, 0, 1.0]])


def _pose(yaw_deg, xy=(0.60, 0.0)):
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    X = np.eye(4)
    X[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    X[:2, 3] = xy
    return X


def _box(b):
    x0, x1, y0, y1, z = b
    return rectangle_points((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0, z)


def _under(p, b):
    x0, x1, y0, y1, _ = b
    return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)


@pytest.fixture(scope="module")
def pile():
    model = object_model(SPEC.mesh)
    X_WO = _pose(90.0)
    M = model.points @ X_WO[:3, :3].T + X_WO[:3, 3]
    top = M[M[:, 2] > 0.06]  # what a camera above sees of the mug
    seen = top[~_under(top, H_BOX) & ~_under(top, R_BOX)]
    seg = Segmentation(
        regions=[
            region(IH, _box(H_BOX), "H"),
            region(IR, _box(R_BOX), "R"),
            region(IM, seen, "mug"),
        ],
        target_index=IM,
        on_top={IH: [], IR: [], IM: [IH, IR]},
    )
    te = TargetEstimate(points=M, method="model_icp", X_WO=X_WO)
    return seg, te, X_WO


def _candidates(seg, te, X_WO, task, cfg):
    obj = np.vstack([seg.regions[seg.target_index].points, te.points])
    part = SPEC.task(task).part
    out = []
    for X_WG, p_W in sample_candidates(obj, X_WC, GRIPPER, cfg, np.random.default_rng(0)):
        c = TaskCandidate(X_WG, p_W)
        p_O = np.linalg.solve(X_WO, np.r_[p_W, 1.0])[:3]
        c.m_suit = 0.5 if in_part(p_O, part) else 3.0
        out.append(assess_candidate(c, seg, obj, GRIPPER, cfg))
    mark_suitable(out, 1.0, 0)
    return out


def _free_mug(te) -> Segmentation:
    """The mug alone on the table: its model's top as the camera sees it, one region."""
    top = te.points[te.points[:, 2] > 0.06]
    return Segmentation(regions=[region(0, top, "mug")], target_index=0, on_top={0: []})


def _plan(pile, task, cfg=TaskGraspConfig(candidates=80)):
    seg, te, X_WO = pile
    scene = Scene.from_segmentation(seg, GraspFilterBank(TableGrid(), GraspConfig(), GRIPPER))
    cands = _candidates(seg, te, X_WO, task, cfg)
    assert any(c.valid and c.suitable for c in cands), f"no valid candidate on the {task} part"
    return nbo_task_plan(
        scene, seg.target_index, te, cands, task, 1.0, PlannerConfig(), cfg, GRIPPER
    ), X_WO


def test_the_task_changes_which_bag_goes_first(pile):
    pour, _ = _plan(pile, "pour")
    handover, _ = _plan(pile, "handover")
    assert not pour.is_target and not handover.is_target
    assert pour.region_index == IH, pour.reason  # the bag on the handle
    assert handover.region_index == IR, handover.reason  # the lid on the rim
    assert pour.task.grasp.suitable and pour.task.grasp.obstacles.get(IH, 0) > 0


def test_a_free_target_is_taken_by_its_part(pile):
    seg, te, X_WO = pile
    model_top = te.points[te.points[:, 2] > 0.06]
    free = Segmentation(regions=[region(0, model_top, "mug")], target_index=0, on_top={0: []})
    for task in ("pour", "handover"):
        d, _ = _plan((free, te, X_WO), task)
        assert d.is_target, d.reason
        c = d.task.grasp
        p_O = np.linalg.solve(X_WO, np.r_[c.p_W, 1.0])[:3]
        assert in_part(p_O, SPEC.task(task).part), (task, p_O)
        # side or top as the task's approach asks: within its cone (and the sampler's jitter)
        a_O = X_WO[:3, :3].T @ c.X_WG[:3, 2]
        axis = np.asarray(SPEC.task(task).approach.axis)
        assert np.degrees(np.arccos(np.clip(a_O @ axis, -1, 1))) <= 90.0, (task, a_O)


def test_the_suitability_threshold_scores_demonstrations_as_candidates_are_scored():
    # Known answer on a made-up set of 3 demonstrations: pair metrics chosen so that each
    # demonstration's leave-one-out m_suit is known, over all others and over its best one.
    from pile_retrieval.systems.grasp_metric import DemoSet
    from pile_retrieval.systems.suitability import NormParams
    from pile_retrieval.systems.task_grasping import suitability_threshold

    pairs = {
        (0, 1): dict(d_reg=0.001, d_rot=0.0, d_rot_sym=0.0, d_cp=0.0),
        (0, 2): dict(d_reg=0.002, d_rot=1.0, d_rot_sym=1.0, d_cp=0.02),
        (1, 2): dict(d_reg=0.003, d_rot=0.5, d_rot_sym=0.5, d_cp=0.01),
    }
    unit = NormParams(0.0, 1.0, 0.5, 0.5)
    cp = NormParams(0.0, 0.02, 0.01, 0.01)
    demo = DemoSet("t", [None] * 3, unit, unit, cp, pairs=pairs)
    cfg = TaskGraspConfig(suitable_quantile=0.5, suitable_margin=1.0)
    # all others: demo 0 -> (0 + 2) / 2 = 1.0, demo 1 -> (0 + 1) / 2 = 0.5,
    # demo 2 -> (2 + 1) / 2 = 1.5
    assert suitability_threshold(demo, cfg, True, "minmax") == pytest.approx(1.0)
    # the best registered other (lowest d_reg): 0 -> 1 (0.0), 1 -> 0 (0.0), 2 -> 0 (2.0)
    assert suitability_threshold(demo, cfg, True, "minmax", k=1) == pytest.approx(0.0)
    assert suitability_threshold(
        demo, TaskGraspConfig(suitable_quantile=1.0, suitable_margin=1.5), True, "minmax", k=1
    ) == pytest.approx(3.0)


def test_without_a_reachable_suitable_grasp_the_most_suitable_reachable_one_is_taken(pile):
    # The free mug, its candidates graded by their distance to the handle (lower = more
    # suitable), and an arm that reaches none of the suitable ones (m_suit <= 1).
    _, te, X_WO = pile
    free = _free_mug(te)
    cfg = TaskGraspConfig(candidates=60)
    cands = _candidates(free, te, X_WO, "pour", cfg)
    handle = np.asarray(SPEC.task("pour").part.center)
    for c in cands:
        c.m_suit = (
            float(np.linalg.norm(np.linalg.solve(X_WO, np.r_[c.p_W, 1.0])[:3] - handle)) / 0.02
        )
        c.reachable = None
    mark_suitable(cands, 1.0, 0)
    scene = Scene.from_segmentation(free, GraspFilterBank(TableGrid(), GraspConfig(), GRIPPER))
    reach = lambda X: not any(np.array_equal(X, c.X_WG) for c in cands if c.m_suit <= 1.0)  # noqa: E731
    d = nbo_task_plan(scene, 0, te, cands, "pour", 1.0, PlannerConfig(), cfg, GRIPPER, reach)
    assert d.is_target and "the most suitable reachable" in d.reason, d.reason
    best = min((c for c in cands if c.valid and c.m_suit > 1.0), key=lambda c: c.m_suit)
    assert d.task.grasp is best
    for c in cands:
        c.reachable = None
    nothing = nbo_task_plan(
        scene, 0, te, cands, "pour", 1.0, PlannerConfig(), cfg, GRIPPER, lambda X: False
    )
    assert "no reachable candidate grasp" in nothing.reason


def _elevation_deg(X):
    return float(np.degrees(np.arcsin(np.clip(-X[2, 2], -1.0, 1.0))))


def test_when_the_arm_reaches_no_candidate_a_turned_one_is_taken_by_the_same_part(pile):
    # The free mug's handle grasps, and an arm that reaches none of them as they are: the planner
    # turns the most suitable ones about their closing axis toward above until one is reached,
    # and its pads still hold the handle.
    _, te, X_WO = pile
    free = _free_mug(te)
    cfg = TaskGraspConfig(candidates=80)
    model = object_model(SPEC.mesh)
    part = TaskPart.of(SPEC.task("pour"), model.dense, model.dense_normals)
    obj = np.vstack([free.regions[0].points, te.points])
    side = [c for c in _candidates(free, te, X_WO, "pour", cfg) if c.valid and c.suitable]
    assert side, "no grasp of the handle"

    def fit(X):
        return fit_to_part(X, X_WO, part, GRIPPER, cfg)

    def reach(X):  # none of the candidates as they are
        return not any(np.allclose(X, c.X_WG) for c in side)

    def turn(valid):
        return turned_candidate(valid, free, obj, fit, GRIPPER, cfg, reach)

    scene = Scene.from_segmentation(free, GraspFilterBank(TableGrid(), GraspConfig(), GRIPPER))
    d = nbo_task_plan(scene, 0, te, side, "pour", 1.0, PlannerConfig(), cfg, GRIPPER, reach, turn)
    assert d.is_target and "toward above" in d.reason, d.reason
    g = d.task.grasp
    source = [c for c in side if np.allclose(c.X_WG[:3, 1], g.X_WG[:3, 1], atol=1e-9)]
    assert source, "the turned grasp keeps its closing axis"
    assert _elevation_deg(g.X_WG) > _elevation_deg(source[0].X_WG)  # it comes from higher up
    p_O, _ = pad_contacts(np.linalg.solve(X_WO, g.X_WG), part.surface_O, GRIPPER)
    assert p_O is not None and in_part(p_O, SPEC.task("pour").part), p_O
    # without turning, as before
    for c in side:
        c.reachable = None
    plain = nbo_task_plan(scene, 0, te, side, "pour", 1.0, PlannerConfig(), cfg, GRIPPER, reach)
    assert "no reachable candidate grasp" in plain.reason


def test_a_turned_grasp_no_bag_covers_goes_before_a_more_suitable_covered_one(monkeypatch):
    # Two side grasps the arm reaches only turned; a bag lies on the more suitable one's turned
    # approach: the other, free, is taken (a covered one would only make *BBox), and each is
    # turned once per distinct pose (the turn stops at its most downward approach).
    from pile_retrieval.systems import task_planner

    def side(y):  # approaching along +x at height 0.05, closing along W's y
        X = np.eye(4)
        X[:3, :3] = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
        X[:3, 3] = [0.6, y, 0.05]
        return TaskCandidate(X, X[:3, 3].copy(), m_suit=0.5 if y < 0 else 0.8, valid=True)

    assessed = []

    def assess(c, seg, obj, g, cfg):
        assessed.append(c.m_suit)
        c.valid = True
        c.obstacles = {1: 40} if c.m_suit < 0.6 else {}
        return c

    monkeypatch.setattr(task_planner, "assess_candidate", assess)
    cands = [side(-0.1), side(0.1)]
    cfg = TaskGraspConfig(turn_step_deg=30.0, turn_max_deg=120.0)
    t, angle = turned_candidate(cands, None, np.zeros((0, 3)), None, GRIPPER, cfg, lambda X: True)
    assert t is not None and t.m_suit == 0.8 and t.n_obstacle_points == 0
    assert angle == 30.0
    assert t.X_WG[:3, 2] == pytest.approx(np.array([np.cos(np.pi / 6), 0.0, -0.5]))
    assert len(assessed) == 6  # 30, 60, 90 deg each; 120 is 90 again
    # covered or not, without a free one the covered one is taken, not none
    cands[1].m_suit = 0.55
    t, _ = turned_candidate(cands, None, np.zeros((0, 3)), None, GRIPPER, cfg, lambda X: True)
    assert t is not None and t.m_suit == 0.5


def test_a_turn_toward_above_keeps_the_closing_axis_and_stops_at_straight_down():
    from pile_retrieval.systems.task_grasping import turned_toward_above

    X = np.eye(4)
    X[:3, :3] = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # z_G = +y_W
    X[:3, 3] = [0.6, 0.0, 0.05]
    for angle, z in ((30.0, [0, 0.866, -0.5]), (90.0, [0, 0, -1]), (150.0, [0, 0, -1])):
        Y = turned_toward_above(X, angle)
        np.testing.assert_allclose(Y[:3, 2], z, atol=1e-3)
        np.testing.assert_allclose(Y[:3, 1], X[:3, 1])
        np.testing.assert_allclose(Y[:3, 3], X[:3, 3])
        np.testing.assert_allclose(Y[:3, :3].T @ Y[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(Y[:3, :3]) > 0


def _leaning(model_points, angle_deg):
    """The mug's model posed at (0.6, 0), leaning angle_deg about x_W on its rim."""
    a = np.radians(angle_deg)
    X = np.eye(4)
    X[:3, :3] = [[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]
    X[:2, 3] = (0.6, 0.0)
    M = model_points @ X[:3, :3].T + X[:3, 3]
    X[2, 3] -= M[:, 2].min()  # resting on the table
    return TargetEstimate(points=M - [0, 0, M[:, 2].min()], method="model_icp", X_WO=X)


def test_a_leaning_target_is_set_down_upright_when_the_arm_reaches_it(pile):
    """set_down_upright: the leaning mug's place height is its upright one (the model's height
    above its base from the centre of its bounds), its axis the model's z; without a posed
    model, or when the arm does not reach the upright place, it is set down as held."""
    _, te_up, _ = pile
    model = object_model(SPEC.mesh).points
    te = _leaning(model, 47.0)
    p_WO, h, up_W = upright_reference(te)
    np.testing.assert_allclose(up_W, te.X_WO[:3, 2])
    # Upright, O (the centre of the bounds of the model as it leans) is as high above the
    # base as that point of the model is above the model's lowest z.
    p_O = np.linalg.solve(te.X_WO, np.r_[p_WO, 1.0])[:3]
    assert h == pytest.approx(p_O[2] - model[:, 2].min(), abs=1e-9)
    free = _free_mug(te_up)
    d, _ = _plan((free, te_up, te_up.X_WO), "pour")
    assert d.is_target and d.up_W is None
    d.place_height = held = 0.123
    asked = []
    set_down_upright(d, te, lambda X, p, hh, u: asked.append(u) or False)
    assert d.up_W is None and d.place_height == held and len(asked) == 1
    set_down_upright(d, te, lambda X, p, hh, u: True)
    np.testing.assert_allclose(d.up_W, up_W)
    assert d.place_height == pytest.approx(h)
    np.testing.assert_allclose(d.p_WO, p_WO)
    d2, _ = _plan((free, te_up, te_up.X_WO), "pour")
    set_down_upright(d2, TargetEstimate(points=te.points, method="tps_rpm"), lambda *a: True)
    assert d2.up_W is None


def test_a_free_grasp_whose_arm_meets_a_bag_gives_way_to_one_clear_of_it(pile):
    # The free mug: the most suitable candidate's arm would rest on a bag (free_reachable
    # says no), so the next most suitable takes the target; the arm's check is asked only of
    # grasps that would pick the target at once.
    _, te, X_WO = pile
    free = _free_mug(te)
    cfg = TaskGraspConfig(candidates=60)
    cands = _candidates(free, te, X_WO, "pour", cfg)
    scene = Scene.from_segmentation(free, GraspFilterBank(TableGrid(), GraspConfig(), GRIPPER))
    suitable = sorted((c for c in cands if c.valid and c.suitable), key=lambda c: c.m_suit)
    first = suitable[0]
    d = nbo_task_plan(
        scene, 0, te, cands, "pour", 1.0, PlannerConfig(), cfg, GRIPPER,
        free_reachable=lambda X: not np.array_equal(X, first.X_WG),
    )  # fmt: skip
    assert d.is_target and d.task.grasp is not first and d.task.grasp.suitable, d.reason
    assert first.reachable and first.arm_clear is False
    assert d.task.grasp.arm_clear


def test_blocked_candidates_make_bbox_whatever_their_arm_meets(pile):
    # the handle under bag H: the pour grasp is blocked, so whether its arm would meet a bag
    # is not asked, and H still goes first
    seg, te, X_WO = pile
    scene = Scene.from_segmentation(seg, GraspFilterBank(TableGrid(), GraspConfig(), GRIPPER))
    cfg = TaskGraspConfig(candidates=80)
    cands = _candidates(seg, te, X_WO, "pour", cfg)
    asked = []

    def never(X):
        asked.append(X)
        return False

    d = nbo_task_plan(
        scene, seg.target_index, te, cands, "pour", 1.0, PlannerConfig(), cfg, GRIPPER,
        free_reachable=never,
    )  # fmt: skip
    assert not d.is_target and d.region_index == IH, d.reason
    assert d.task.grasp.n_obstacle_points > cfg.max_obstacle_points
    assert not asked


def test_a_turned_grasp_covered_only_by_the_targets_support_is_free_and_asked_the_arms_check(
    monkeypatch,
):
    # the turned grasp's path meets only region 1, the bag the target rests on: it is free, so
    # the arm's check of the bags is asked, and without it clear nothing is taken
    from pile_retrieval.systems import task_planner

    X = np.eye(4)
    X[:3, :3] = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    X[:3, 3] = [0.6, 0.0, 0.05]

    def assess(c, seg, obj, g, cfg):
        c.valid, c.obstacles = True, {1: 40}
        return c

    monkeypatch.setattr(task_planner, "assess_candidate", assess)
    cfg = TaskGraspConfig(turn_step_deg=30.0, turn_max_deg=30.0)
    cands = [TaskCandidate(X, X[:3, 3].copy(), m_suit=0.5, valid=True)]
    asked = []

    def clear(G):
        asked.append(G)
        return False

    args = (cands, None, np.zeros((0, 3)), None, GRIPPER, cfg, lambda G: True, None, clear)
    t, _ = turned_candidate(*args, supports=[1])
    assert t is None and len(asked) == 1
    t, _ = turned_candidate(*args)  # region 1 not a support: covered, so not asked
    assert t is not None and t.n_obstacle_points == 40 and len(asked) == 1


def _graded_by_handle(te, X_WO, cfg):
    """The free mug and its pour candidates, m_suit their distance to the handle / 2 cm."""
    free = _free_mug(te)
    cands = _candidates(free, te, X_WO, "pour", cfg)
    handle = np.asarray(SPEC.task("pour").part.center)
    for c in cands:
        p_O = np.linalg.solve(X_WO, np.r_[c.p_W, 1.0])[:3]
        c.m_suit, c.reachable = float(np.linalg.norm(p_O - handle)) / 0.02, None
    mark_suitable(cands, 1.0, 0)
    return free, cands


def _push_plan(pile, reach_x: float, exclusions=None, reach_after=None):
    """nbo-task on the free mug with an arm that reaches a grasp only at x <= reach_x (m), and
    the target push of task_push (reach_after: (X_WG, M_W) -> bool; default: as the arm)."""
    _, te, X_WO = pile
    cfg = TaskGraspConfig(candidates=60)
    free, cands = _graded_by_handle(te, X_WO, cfg)
    bank = GraspFilterBank(TableGrid(), GraspConfig(), GRIPPER)
    scene = Scene.from_segmentation(free, bank, exclusions)
    reach = lambda X: bool(X[0, 3] <= reach_x)  # noqa: E731
    after = reach_after or (lambda X, M: reach(X))
    obj = free.regions[0].points
    push_cfg = PlannerConfig().push

    def push(suitable):
        return target_push(scene, 0, suitable, free, obj, GRIPPER, cfg, push_cfg, after)

    d = nbo_task_plan(
        scene, 0, te, cands, "pour", 1.0, PlannerConfig(), cfg, GRIPPER, reach, push=push
    )
    return d, scene, cands, free, cfg


def _moves(scene, cfg):
    tops = seen_tops(scene)
    push_cfg = PlannerConfig().push
    return task_push.shift_moves(
        scene, 0, push_cfg, cfg.target_push_height, tops
    ) + task_push.turn_moves(scene, 0, push_cfg, tops)


def test_a_target_whose_suitable_grasps_lie_out_of_reach_is_pushed_where_one_is_reached(pile):
    # The arm reaches up to 4 cm short of the nearest suitable (handle) grasp: the planner
    # pushes the mug, by the shortest push whose predicted motion brings one in reach, rather
    # than take it by its body.
    _, te, X_WO = pile
    cfg = TaskGraspConfig(candidates=60)
    _, cands = _graded_by_handle(te, X_WO, cfg)
    suitable = [c for c in cands if c.valid and c.suitable]
    reach_x = min(float(c.X_WG[0, 3]) for c in suitable) - 0.04
    d, scene, _, free, cfg = _push_plan(pile, reach_x)
    assert d.push is not None and d.push.ok, d.reason
    assert not d.is_target and d.region_index == 0 and "task push" in d.reason, d.reason
    assert d.push.moved == [0]
    g = d.task.grasp
    assert g.suitable and g.reachable and g.X_WG[0, 3] <= reach_x
    # The push made is one of the target's moves, and its motion takes a suitable grasp that
    # the arm does not reach where the mug lies to the one it does.
    moves = _moves(scene, cfg)
    (move,) = [
        m
        for m, _ in moves
        if m.push.distance == d.push.distance
        and np.allclose(m.push.p_W_start, d.push.p_W_start)
        and np.allclose(m.push.direction, d.push.direction)
    ]
    assert any(np.allclose(move.M_W @ c.X_WG, g.X_WG) for c in suitable)
    # No shorter move brings any of the checked grasps within reach.
    best = sorted(suitable, key=lambda c: c.m_suit)[: cfg.target_push_grasps]
    for m, _ in moves:
        if m.push.distance < d.push.distance:
            assert all((m.M_W @ c.X_WG)[0, 3] > reach_x for c in best)


def test_shift_pushes_go_low_and_turn_pushes_turn_the_way_their_moment_does():
    # A 14 x 6 cm box along W's x, alone: pushed from behind, the fingertips go at most
    # target_push_height above the table; pushed across its long axis at an end, it is
    # predicted to turn by distance / lever, counterclockwise when the +x end goes +y.
    bank = GraspFilterBank(TableGrid(), GraspConfig(), GRIPPER)
    pts = rectangle_points(0.60, 0.0, 0.14, 0.06, 0.0, 0.08)
    seg = Segmentation(regions=[region(0, pts, "box")], target_index=0, on_top={0: []})
    scene = Scene.from_segmentation(seg, bank)
    cfg = TaskGraspConfig()
    tops = seen_tops(scene)
    push_cfg = PlannerConfig().push
    shifts = task_push.shift_moves(scene, 0, push_cfg, cfg.target_push_height, tops)
    assert shifts and all(m.push.p_W_start[2] <= cfg.target_push_height for m, _ in shifts)
    assert all(m.turn_deg == 0.0 for m, _ in shifts)
    turns = task_push.turn_moves(scene, 0, push_cfg, tops)
    assert len(turns) == 4 * len(push_cfg.distances)  # two ends, two ways
    for m, _ in turns:
        p, dirn = m.push.p_W_start, m.push.direction
        assert abs(dirn[0]) < 1e-6 and p[2] == pytest.approx(0.04, abs=0.005)  # mid-height
        lever = abs(p[0] - 0.60)
        assert 0.05 < lever < 0.07
        ccw = (p[0] > 0.60) == (dirn[1] > 0)
        expect = np.degrees(m.push.distance / lever) * (1 if ccw else -1)
        assert m.turn_deg == pytest.approx(expect, rel=0.1)
        # The motion turns about the centroid: the centroid stays, the far end moves.
        c = np.array([0.60, 0.0, 0.0, 1.0])
        np.testing.assert_allclose(m.M_W @ c, c, atol=0.004)


def test_no_push_is_made_where_none_brings_a_suitable_grasp_in_reach(pile):
    d, *_ = _push_plan(pile, reach_x=-1.0)
    assert d.reason.startswith("no reachable candidate grasp"), d.reason
    assert d.push is None or not d.push.ok, d.reason  # NBO's fallback found no push either
    # An arm that reaches only bodies: the body is taken, as without a push.
    d, _, cands, _, _ = _push_plan(pile, reach_x=10.0, reach_after=lambda X, M: False)
    assert d.push is None and d.is_target and d.task.grasp.suitable, d.reason


def test_the_target_is_pushed_at_most_target_pushes_times_since_the_last_pick(pile):
    _, te, X_WO = pile
    cfg = TaskGraspConfig(candidates=60)
    _, cands = _graded_by_handle(te, X_WO, cfg)
    reach_x = min(float(c.X_WG[0, 3]) for c in cands if c.valid and c.suitable) - 0.04
    one = Exclusions(pushed=[[0.9, 0.9, 0.0, 0.03]])
    assert _push_plan(pile, reach_x, one)[0].push is not None
    two = Exclusions(pushed=[[0.9, 0.9, 0.0, 0.03], [0.9, -0.9, 0.0, 0.03]])
    d = _push_plan(pile, reach_x, two)[0]
    assert d.push is None and not d.task.grasp.suitable, d.reason


def test_a_turn_that_would_swing_the_target_into_a_neighbour_is_not_taken():
    # The box of the test above, a bag beside its +x end on the +y side (1 cm gap): turning
    # counterclockwise swings that end into the bag, clockwise it swings clear.
    bank = GraspFilterBank(TableGrid(), GraspConfig(), GRIPPER)
    box = rectangle_points(0.60, 0.0, 0.14, 0.06, 0.0, 0.08)
    bag = rectangle_points(0.67, 0.08, 0.06, 0.06, 0.0, 0.04)
    seg = Segmentation(
        regions=[region(0, box, "box"), region(1, bag, "bag")],
        target_index=0,
        on_top={0: [], 1: []},
    )
    scene = Scene.from_segmentation(seg, bank)
    push_cfg = PlannerConfig().push
    c = np.array([0.60, 0.0])
    assert task_push.turn_blocked(scene, 0, c, np.radians(40.0), push_cfg)
    assert not task_push.turn_blocked(scene, 0, c, np.radians(-40.0), push_cfg)
    turns = task_push.turn_moves(scene, 0, push_cfg, seen_tops(scene))
    assert turns and all(m.turn_deg < 0 for m, _ in turns)
    assert all(p.moved == [0] and not p.blocked for _, p in turns)
