"""Known-answer tests of push planning (systems/push_planning.py) on hand-built scenes of flat
rectangular bags, 4 cm high, their long sides along W's y.

The row (top view, x to the right): three bags 0.08 m wide and 0.14 m long, flush side by
side, the target T in the middle:

    L  x in [0.52, 0.60]   T  x in [0.60, 0.68]   R  x in [0.68, 0.76]   |y| <= 0.07

No region has a valid grasp: across a bag a finger lands on its neighbour, along it the bag is
longer than the jaws open. Only the ends of the bags' long sides leave the closed gripper room,
so every push goes along y, out of the row (and L's push towards +x, from its free side, runs
into T).
"""

import numpy as np
import pytest
from helpers import region

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.models.world import in_pile_area
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.plan_types import Exclusions
from pile_retrieval.systems.push_planning import (
    PushCandidate,
    measured_displacement,
    plan_push,
    predict_push,
    push_candidates,
    start_point,
)
from pile_retrieval.systems.push_types import PushConfig, check_push_config
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid

GRID = TableGrid()
IL, IT, IR = 0, 1, 2
ROW = {"L": (0.52, 0.60), "T": (0.60, 0.68), "R": (0.68, 0.76)}


@pytest.fixture(scope="module")
def bank():
    return GraspFilterBank(GRID, GraspConfig(), GRIPPER)


def box_pts(x0, x1, y0, y1, z=0.04):
    return rectangle_points((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0, z)


def scene_of(bank, boxes: dict, target: str | None, on_top=None) -> Scene:
    """A Scene of named boxes {name: (x0, x1, y0, y1[, z])}, in the order given."""
    names = list(boxes)
    regs = [region(k, box_pts(*boxes[n]), n) for k, n in enumerate(names)]
    seg = Segmentation(
        regions=regs,
        target_index=None if target is None else names.index(target),
        on_top=on_top or {k: [] for k in range(len(names))},
    )
    return Scene.from_segmentation(seg, bank)


def row_boxes(dy_target=0.0) -> dict:
    return {
        n: (x0, x1, -0.07 + (dy_target if n == "T" else 0), 0.07 + (dy_target if n == "T" else 0))
        for n, (x0, x1) in ROW.items()
    }


def test_in_a_flush_row_a_push_out_of_the_row_makes_the_target_graspable(bank):
    scene = scene_of(bank, row_boxes(), "T")
    assert all(scene.graspable(k) is None for k in range(3))
    d = plan_push(scene, PushConfig(policy="target_branch"))
    assert d.ok and d.region_index == IT and d.bag_name == "T", d.reason
    assert d.graspable_before == [] and d.graspable == [IT] and d.moved == [IT]
    assert abs(d.direction[0]) < 1e-9 and abs(abs(d.direction[1]) - 1) < 1e-9  # out of the row
    assert d.distance == 0.03 and not d.shortened  # the shortest push that frees it
    np.testing.assert_allclose(d.displacement, d.direction * 0.032, atol=1e-9)  # 8 pixels
    # The start point: beside T's long side's end, behind it, at its mid-height.
    back = -0.07 if d.direction[1] > 0 else 0.07
    assert abs(d.p_W_start[0] - 0.64) < 0.003 and d.p_W_start[2] == pytest.approx(0.02)
    assert (d.p_W_start[1] - back) * d.direction[1] < -0.02
    # The scene the camera would see after the push has a valid grasp on the target.
    moved = scene_of(bank, row_boxes(float(d.displacement[1])), "T")
    assert moved.graspable(IT) is not None


def test_the_closed_gripper_only_goes_down_where_it_fits(bank):
    scene = scene_of(bank, row_boxes(), "T")
    cands = push_candidates(scene, PushConfig())
    pushed_along_x = {c.region_index for c in cands if abs(c.direction[0]) > 0.5}
    assert pushed_along_x == {IL}  # from L's free side only; T and R have a neighbour behind
    for c in cands:  # out of the row: from behind the bag's end, on its centre line
        if abs(c.direction[1]) > 0.99:
            x_centre = np.mean(list(ROW.values())[c.region_index])
            assert abs(c.p_W_start[0] - x_centre) < 0.003 and abs(c.p_W_start[1]) > 0.08
        elif abs(c.direction[1]) > 0.5:  # end pushes: from the end's middle, turned
            x_centre = np.mean(list(ROW.values())[c.region_index])
            assert abs(c.p_W_start[1]) > 0.08
            assert np.sign(x_centre - c.p_W_start[0]) == np.sign(c.direction[0])


def test_a_push_into_a_neighbour_is_predicted_blocked(bank):
    scene = scene_of(bank, row_boxes(), "T")
    cfg = PushConfig(max_chain=0)
    into_t = [
        c for c in push_candidates(scene, cfg) if c.region_index == IL and c.direction[0] > 0.5
    ]
    assert into_t and all(predict_push(scene, c, cfg).blocked for c in into_t)
    for c in into_t:
        p = predict_push(scene, c, cfg)
        assert np.all(p.displacement == 0) and not p.shortened
    d = plan_push(scene, cfg)
    assert not (d.region_index == IL and d.direction[0] > 0.5)


@pytest.mark.parametrize("gap, blocked, travel", [(0.01, True, 0.0), (0.03, False, 0.032)])
def test_a_neighbour_in_the_way_blocks_the_push_or_shortens_it(bank, gap, blocked, travel):
    # A at x in [0.50, 0.58] pushed 5 cm towards +x, B `gap` beyond it.
    scene = scene_of(
        bank, {"A": (0.50, 0.58, -0.07, 0.07), "B": (0.58 + gap, 0.66 + gap, -0.07, 0.07)}, None
    )
    cfg = PushConfig(max_chain=0)
    d = np.array([1.0, 0.0])
    p = predict_push(scene, PushCandidate(0, start_point(scene, 0, d, cfg), d, 0.05), cfg)
    assert p.blocked == blocked and p.shortened == (not blocked)
    assert p.displacement[0] == pytest.approx(travel, abs=0.0041) and p.displacement[1] == 0
    assert p.moved == [0]


@pytest.mark.parametrize("max_chain, whole_row", [(1, False), (2, True)])
def test_a_row_is_pushed_together_up_to_max_chain(bank, max_chain, whole_row):
    # L pushed 5 cm towards +x: T and then R in front join the push. With max_chain 2 all
    # three move the whole way (they touch: they join at once); with 1, R stops L and T.
    scene = scene_of(bank, row_boxes(), "T")
    cfg = PushConfig(max_chain=max_chain)
    d = np.array([1.0, 0.0])
    p = predict_push(scene, PushCandidate(IL, start_point(scene, IL, d, cfg), d, 0.05), cfg)
    if whole_row:
        assert p.moved == [IL, IT, IR] and not p.blocked and not p.shortened
        assert p.displacement[0] == pytest.approx(0.048, abs=0.0041)
    else:
        assert p.blocked and np.all(p.displacement == 0)


def test_the_policies_differ_where_they_should(bank):
    # free_space moves an end bag (and what it pushes) out of the row, target_branch
    # the target (the only region of interest, and no neighbour leaves it free).
    scene = scene_of(bank, row_boxes(), "T")
    fs = plan_push(scene, PushConfig(policy="free_space"))
    tb = plan_push(scene, PushConfig(policy="target_branch"))
    assert tb.region_index == IT and fs.region_index in (IL, IR), (fs.reason, tb.reason)
    assert fs.free_space > tb.free_space and fs.graspable == [] and tb.graspable == [IT]


def test_the_same_seed_gives_the_same_push(bank):
    scene = scene_of(bank, row_boxes(), "T")
    choices = {}
    for seed in range(8):
        a, b = (plan_push(scene, PushConfig(seed=seed)) for _ in range(2))
        assert (a.region_index, tuple(a.direction), a.distance) == (
            b.region_index,
            tuple(b.direction),
            b.distance,
        )
        choices[seed] = float(a.direction[1])
    assert set(choices.values()) == {-1.0, 1.0}  # +y and -y tie: the seed decides


def test_every_candidate_stays_in_the_pile_area(bank):
    # A bag at the pile area's near edge (0.42 m from the base's axis) is pushed towards the
    # base by 3 and 5 cm, not 8 (its centroid would leave the area); the row's too.
    cfg = PushConfig()
    edge = scene_of(bank, {"E": (0.44, 0.52, -0.07, 0.07)}, None)
    towards_base = [c.distance for c in push_candidates(edge, cfg) if c.direction[0] < -0.5]
    assert towards_base == [0.03, 0.05]
    for scene in (edge, scene_of(bank, row_boxes(), "T")):
        for c in push_candidates(scene, cfg):
            ii, jj = np.nonzero(scene.occ[c.region_index])
            centre = GRID.to_world_xy(ii.mean(), jj.mean()) + c.distance * c.direction
            end = c.p_W_start[:2] + (c.distance + cfg.standoff) * c.direction
            assert in_pile_area(c.p_W_start) and in_pile_area(end) and in_pile_area(centre)


def test_what_lies_on_the_pushed_bag_moves_with_it(bank):
    # C lies on A (on_top[A] = [C]); pushing A moves C too and C is not in A's way.
    boxes = {"A": (0.50, 0.58, -0.07, 0.07), "C": (0.52, 0.56, -0.03, 0.03, 0.08)}
    scene = scene_of(bank, boxes, None, on_top={0: [1], 1: []})
    cfg = PushConfig()
    d = np.array([0.0, 1.0])
    p = predict_push(scene, PushCandidate(0, start_point(scene, 0, d, cfg), d, 0.05), cfg)
    assert p.moved == [0, 1] and not p.blocked and not p.shortened


def test_push_config_checks_name_the_field():
    check_push_config(PushConfig())
    with pytest.raises(
        ConfigError, match="field 'policy'.*allowed values: free_space, target_branch"
    ):
        check_push_config(PushConfig(policy="shove"))
    with pytest.raises(ConfigError, match="field 'distances'"):
        check_push_config(PushConfig(distances=[0.03, -0.01]))
    with pytest.raises(ConfigError, match="field 'free_space_radius'"):
        check_push_config(PushConfig(free_space_radius=0.0))


def test_the_pushed_region_is_found_again_in_the_next_image(bank):
    scene = scene_of(bank, row_boxes(), "T")
    d = plan_push(scene, PushConfig())
    assert d.ok and d.centroid_W is not None
    x0, x1, y0, y1 = row_boxes()[d.bag_name]

    def after(shift, name):
        boxes = {n: b for n, b in row_boxes().items() if n != d.bag_name}
        moved = (x0 + shift[0], x1 + shift[0], y0 + shift[1], y1 + shift[1])
        regs = [region(0, box_pts(*moved), name)] + [
            region(i + 1, box_pts(*b), n) for i, (n, b) in enumerate(boxes.items())
        ]
        return Segmentation(regions=regs, on_top={i: [] for i in range(len(regs))})

    true = np.asarray(d.displacement) + [0.004, -0.008]  # a little off the prediction
    seen = measured_displacement(d, after(true, d.bag_name), GRID)
    assert seen == pytest.approx(true, abs=GRID.resolution)
    # Another bag's colour, or a region far from where the push should have taken it: not it.
    assert measured_displacement(d, after(true, "Z"), GRID) is None
    assert measured_displacement(d, after(true + [0.2, 0.0], d.bag_name), GRID) is None


def wall_scene(bank, wall_x0: float) -> Scene:
    """T alone at x in [0.60, 0.68], and a wall 8 cm high from wall_x0 on, 2 cm thick, along
    y: no palette color, so no region, only Segmentation.unexplained."""
    seg = Segmentation(
        regions=[region(0, box_pts(0.60, 0.68, -0.07, 0.07), "T")],
        target_index=0,
        on_top={0: []},
        unexplained=box_pts(wall_x0, wall_x0 + 0.02, -0.15, 0.15, z=0.08),
    )
    return Scene.from_segmentation(seg, bank)


def test_a_wall_no_region_explains_is_a_firm_obstacle(bank):
    # Alone, T is grasped across its width. Flush against the wall, the finger on the wall's
    # side would stand on the wall (and along T the jaws do not open wide enough); 2 cm from
    # it, the finger goes down between the two.
    alone = scene_of(bank, {"T": (0.60, 0.68, -0.07, 0.07)}, "T")
    assert alone.graspable(0) is not None
    flush = wall_scene(bank, 0.68)
    assert flush.graspable(0) is None and flush.yielding(0) is None
    assert flush.least_obstructed(0, give_way=True) is None  # a wall does not give way
    assert wall_scene(bank, 0.70).graspable(0) is not None
    # A push towards the wall is blocked (T cannot move into it); no push moves T into the
    # wall, and the closed gripper does not go down between the two.
    cfg = PushConfig(max_chain=2)
    d = np.array([1.0, 0.0])
    toward = PushCandidate(0, start_point(flush, 0, d, cfg), d, 0.05)
    assert predict_push(flush, toward, cfg).blocked
    cands = push_candidates(flush, cfg)
    assert all(predict_push(flush, c, cfg).blocked for c in cands if c.direction[0] > 0.1)
    assert all(c.p_W_start[0] < 0.68 - 0.012 for c in cands)  # never behind T's long side
    # The push chosen is an end push: from an end of T, along it turned skew_deg off the wall;
    # it is predicted to free T. Without end pushes, none does.
    chosen = plan_push(flush, cfg)
    assert chosen.ok and chosen.graspable == [0], chosen.reason
    assert chosen.direction is not None and chosen.p_W_start is not None
    assert chosen.direction[0] == pytest.approx(-np.sin(np.radians(cfg.skew_deg)), abs=0.02)
    assert abs(chosen.p_W_start[1]) > 0.07 and chosen.standoff > cfg.standoff
    assert plan_push(flush, PushConfig(max_chain=2, skew_deg=0.0)).graspable == []


def test_a_push_that_gave_no_grasp_is_not_made_again_unless_farther(bank):
    scene = scene_of(bank, row_boxes(), "T")
    cfg = PushConfig(policy="target_branch")
    first = plan_push(scene, cfg)
    assert first.ok and first.region_index == IT and first.distance == min(cfg.distances)
    assert first.direction is not None and first.centroid_W is not None
    angle = float(np.arctan2(first.direction[1], first.direction[0]))
    scene.exclusions = Exclusions(pushed=[[*first.centroid_W, angle, first.distance]])
    again = [
        c
        for c in push_candidates(scene, cfg)
        if c.region_index == IT and float(c.direction @ first.direction) > 0.95
    ]
    assert again and all(c.distance > first.distance for c in again)


def test_push_planning_may_be_kept_to_some_regions(bank):
    scene = scene_of(bank, row_boxes(), "T")
    cfg = PushConfig()
    assert {c.region_index for c in push_candidates(scene, cfg, regions={IL, IR})} == {IL, IR}
    d = plan_push(scene, cfg, regions={IR})
    assert d.ok and d.region_index == IR
    assert not plan_push(scene, cfg, regions=set()).ok
