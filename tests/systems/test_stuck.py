"""The planners on packed piles (systems/stuck.py): while a yielding grasp or a push can move a
bag, neither NBO nor the baseline gives up with "no region has a valid grasp".

The piles are laid by evaluation/pile_layouts.py, one of each packed kind, and seen as the
overhead camera would see them, without physics: every bag's upper face sampled every 4 mm, the
highest face over each grid pixel kept, a bag on top of another where their footprints overlap
and its face is the higher there. Each step plays the decision on the boxes: a pick takes the
bag off, a push moves it by its predicted displacement; the pile is seen again.
"""

import numpy as np
import pytest
from helpers import region
from pydrake.math import RollPitchYaw

from pile_retrieval.evaluation.pile_layouts import PACKED_KINDS, layout_pile
from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.baseline import baseline_plan
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.nbo import nbo_plan
from pile_retrieval.systems.plan_types import PlannerConfig
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.stuck import GIVE_UP
from pile_retrieval.systems.table_grid import TableGrid

GRID = TableGrid()
STEPS = 6


@pytest.fixture(scope="module")
def bank():
    return GraspFilterBank(GRID, GraspConfig(), GRIPPER)


def upper_face(size, xyz, rpy_deg, step: float = 0.004) -> np.ndarray:
    """Points every `step` on the box's face that looks up, in W, (N, 3)."""
    R = RollPitchYaw(np.radians(rpy_deg)).ToRotationMatrix().matrix()
    h = 0.5 * np.asarray(size, float)
    axis = int(np.argmax(np.abs(R[2])))  # the box axis nearest W's z
    sign = np.sign(R[2, axis])
    a, b = [k for k in range(3) if k != axis]
    u, v = np.meshgrid(
        np.linspace(-h[a], h[a], max(2, int(2 * h[a] / step) + 1)),
        np.linspace(-h[b], h[b], max(2, int(2 * h[b] / step) + 1)),
    )
    local = np.zeros((u.size, 3))
    local[:, a], local[:, b], local[:, axis] = u.ravel(), v.ravel(), sign * h[axis]
    return local @ R.T + np.asarray(xyz, float)


def seen(bags: list, target: str) -> Segmentation:
    """The Segmentation an overhead view gives of the bags (the module docstring)."""
    faces = [upper_face(b["size"], b["xyz"], b["rpy_deg"]) for b in bags]
    best = np.full(GRID.shape, -np.inf)
    who = np.full(GRID.shape, -1)
    pix = []
    for k, pts in enumerate(faces):
        i, j = GRID.to_pixel(pts)
        ok = GRID.inside(i, j)
        i, j, z = i[ok], j[ok], pts[ok, 2]
        pix.append((i, j, z))
        top = z > best[i, j]
        best[i[top], j[top]], who[i[top], j[top]] = z[top], k
    regions, on_top = [], {k: [] for k in range(len(bags))}
    for k, (i, j, z) in enumerate(pix):
        visible = who[i, j] == k
        regions.append(region(k, faces[k][GRID.inside(*GRID.to_pixel(faces[k]))][visible]))
        regions[-1].color_name = bags[k]["name"]
        for m in set(who[i[~visible], j[~visible]].tolist()) - {k, -1}:
            if int(((who[i, j] == m) & (best[i, j] > z)).sum()) >= 3:
                on_top[k].append(m)
    names = [b["name"] for b in bags]
    return Segmentation(regions=regions, target_index=names.index(target), on_top=on_top)


def play(bags: list, k: int, d) -> list:
    """The bags after decision d on region k: picked, gone; pushed, moved."""
    if d.ok:
        return [b for m, b in enumerate(bags) if m != k]
    moved = set(d.push.moved)
    dx, dy = d.push.displacement
    return [
        {**b, "xyz": [b["xyz"][0] + dx, b["xyz"][1] + dy, b["xyz"][2]]} if m in moved else b
        for m, b in enumerate(bags)
    ]


def episode(bank, plan, bags: list, target: str) -> list:
    """The decisions' reasons over at most STEPS steps of `plan` on the bags, to the target's
    pick; asserts at each that the planner acts (picks or pushes)."""
    reasons = []
    for _ in range(STEPS):
        seg = seen(bags, target)
        d = plan(Scene.from_segmentation(seg, bank), seg.target_index, config=PlannerConfig())
        assert GIVE_UP not in d.reason and d.acts, (len(bags), d.reason)
        reasons.append(d.reason)
        if d.ok and d.is_target:
            break
        bags = play(bags, d.region_index, d)
    return reasons


def stuck(reasons: list) -> list:
    return [r for r in reasons if "no region passes VALIDGRASPOBST" in r]


@pytest.mark.parametrize("kind", PACKED_KINDS)
@pytest.mark.parametrize("plan", [nbo_plan, baseline_plan], ids=["nbo", "baseline"])
def test_no_planner_gives_up_on_a_packed_pile_while_a_bag_can_move(bank, kind, plan):
    # Three piles of the kind (seed 26), each played to the target's pick or STEPS decisions;
    # where no region passes VALIDGRASPOBST the planner takes a yielding grasp or pushes.
    met = []
    for index in range(3):
        raw = layout_pile(seed=26, index=index, layout=kind)
        met += stuck(episode(bank, plan, raw["bags"], raw["target"]))
    assert all("yielding grasp" in r or "push" in r or "least obstructed" in r for r in met)
    if kind in ("rows", "shingled"):  # these leave the planners without a valid grasp
        assert met, kind


def block(nx: int, ny: int, size=(0.08, 0.14, 0.035), x0=0.50, y0=-0.14) -> list:
    """nx x ny bags laid flush on the table, long sides along W's y; "T" at (1, 0)."""
    return [
        {
            "name": "T" if (i, j) == (1, 0) else f"b{i}{j}",
            "size": list(size),
            "xyz": [x0 + (i + 0.5) * size[0], y0 + (j + 0.5) * size[1], size[2] / 2],
            "rpy_deg": [0.0, 0.0, 0.0],
        }
        for i in range(nx)
        for j in range(ny)
    ]


@pytest.mark.parametrize("plan", [nbo_plan, baseline_plan], ids=["nbo", "baseline"])
def test_a_flush_block_is_opened_by_a_push_not_given_up(bank, plan):
    # Three by two bags of one thickness, flush: no ordinary grasp anywhere, no yielding grasp
    # (the tips would stop above the bags' mid-height); the first decision pushes.
    seg = seen(block(3, 2), "T")
    scene = Scene.from_segmentation(seg, bank)
    assert all(scene.graspable(k) is None for k in range(len(seg.regions)))
    reasons = episode(bank, plan, block(3, 2), "T")
    assert "push" in reasons[0], reasons[0]


@pytest.mark.parametrize("plan", [nbo_plan, baseline_plan], ids=["nbo", "baseline"])
def test_a_target_beyond_the_arms_reach_is_said_to_be_so(bank, plan):
    # The target alone on the table, 0.83 m from the arm's base (it reaches 0.42-0.78 m): no
    # grasp holds it and a push from the robot's side would only move it farther.
    bags = [
        {"name": "T", "size": [0.08, 0.14, 0.035], "xyz": [0.83, 0.0, 0.018], "rpy_deg": [0, 0, 0]}
    ]
    seg = seen(bags, "T")
    d = plan(Scene.from_segmentation(seg, bank), seg.target_index, config=PlannerConfig())
    assert not d.acts and GIVE_UP not in d.reason
    assert "0.83 m from the arm's base, out of its reach" in d.reason, d.reason


def test_a_give_up_says_why_the_push_planner_found_no_push(bank):
    # The flush block without pushing rows together: every single push runs into a neighbour.
    seg = seen(block(3, 2), "T")
    config = PlannerConfig()
    config.push.max_chain = 0
    d = nbo_plan(Scene.from_segmentation(seg, bank), seg.target_index, config=config)
    assert not d.acts and GIVE_UP in d.reason
    assert d.push is not None and not d.push.ok and d.push.reason in d.reason
    assert "blocked" in d.push.reason or "fits" in d.push.reason


@pytest.mark.parametrize("plan", [nbo_plan, baseline_plan], ids=["nbo", "baseline"])
def test_a_target_flush_against_a_wall_is_pushed_off_it_or_said_to_be_held(bank, plan):
    # T alone, its long side against a wall 8 cm high that no region explains: a finger on
    # the wall's side would stand on the wall, the jaws do not open along T, the closed
    # gripper does not fit between the two. T is pushed off the wall (from an end, turned
    # away from it).
    bags = [
        {"name": "T", "size": [0.08, 0.14, 0.035], "xyz": [0.64, 0.0, 0.018], "rpy_deg": [0, 0, 0]}
    ]
    seg = seen(bags, "T")
    wall = upper_face([0.02, 0.30, 0.08], [0.69, 0.0, 0.04], [0, 0, 0])
    seg.unexplained = wall
    d = plan(Scene.from_segmentation(seg, bank), seg.target_index, config=PlannerConfig())
    assert d.acts and d.push is not None and d.push.ok, d.reason
    assert d.push.region_index == seg.target_index and d.push.direction[0] < -0.2, d.reason
    # In a pocket (walls along it and at both ends) nothing moves it, and the reason says so.
    ends = [upper_face([0.12, 0.02, 0.08], [0.64, y, 0.04], [0, 0, 0]) for y in (-0.081, 0.081)]
    seg.unexplained = np.vstack([wall, *ends])
    d = plan(Scene.from_segmentation(seg, bank), seg.target_index, config=PlannerConfig())
    assert not d.acts and GIVE_UP not in d.reason
    assert "against an obstacle that is no bag (a wall)" in d.reason, d.reason
    # Without the walls the same bag is simply picked.
    seg.unexplained = np.zeros((0, 3))
    assert plan(Scene.from_segmentation(seg, bank), seg.target_index, config=PlannerConfig()).ok


@pytest.mark.parametrize("plan", [nbo_plan, baseline_plan], ids=["nbo", "baseline"])
def test_a_bag_cut_by_the_image_edge_is_taken_when_nothing_else_moves(bank, plan):
    # The target is not seen, and the one bag in view is cut by the image's edge: bags there
    # are left alone while another can be moved, but giving up would end the episode.
    bags = [
        {"name": "A", "size": [0.14, 0.08, 0.035], "xyz": [0.60, 0.0, 0.018], "rpy_deg": [0, 0, 0]},
        {"name": "B", "size": [0.14, 0.08, 0.035], "xyz": [0.60, 0.2, 0.018], "rpy_deg": [0, 0, 0]},
    ]
    seg = seen(bags, "A")
    seg.target_index = None

    def scene_of(seg):
        scene = Scene.from_segmentation(seg, bank)
        scene.cut[0] = True  # A reaches the image's edge (Region.cut_by_image_border)
        return scene

    d = plan(scene_of(seg), None, config=PlannerConfig())
    assert d.ok and d.region_index == 1, d.reason  # B, which is not cut, first
    seg.regions = seg.regions[:1]
    seg.on_top = {0: []}
    scene = scene_of(seg)
    assert scene.leave_alone(0) and not scene.taking_cut().leave_alone(0)
    d = plan(scene, None, config=PlannerConfig())
    assert d.ok and d.region_index == 0 and "cut by the image's edge" in d.reason, d.reason
