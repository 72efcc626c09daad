"""The random planner (systems/random_planner.py) on synthetic segmentations, through its
"decision" port: it draws only among the free graspable regions, the target among them, the
same draw for the same inputs and seed, others for other seeds or decisions, and when nothing
free can be grasped it does what the baseline does."""

import dataclasses
import functools

import numpy as np
import pytest
from helpers import planner_decision, region

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.baseline import baseline_plan
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.plan_types import Exclusion, Exclusions, PlannerConfig
from pile_retrieval.systems.random_planner import RandomPlanner, draw_key
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid

GRID = TableGrid()


def box(x, y, lx, ly, z):
    """Points of a flat box top centred at (x, y), lx by ly, at height z (W, m)."""
    return rectangle_points(x, y, lx, ly, 0.0, z)


def minus(pts, x, y, lx, ly):
    keep = ~((np.abs(pts[:, 0] - x) <= lx / 2) & (np.abs(pts[:, 1] - y) <= ly / 2))
    return pts[keep]


# T (the target) under A; B and C alone on the table; W too wide for the jaws either way.
T, A, B, C, W = 0, 1, 2, 3, 4


def pile(target_free: bool = False) -> Segmentation:
    """The pile above; with target_free, A is left out (its region empty) and T is free."""
    a = (0.62, 0.0, 0.085, 0.14, 0.08)
    t = box(0.62, 0.0, 0.14, 0.085, 0.04)
    regions = [
        region(T, t if target_free else minus(t, *a[:4]), "T"),
        region(A, np.zeros((0, 3)) if target_free else box(*a), "A"),
        region(B, box(0.62, 0.17, 0.14, 0.085, 0.04), "B"),
        region(C, box(0.62, -0.17, 0.14, 0.085, 0.04), "C"),
        region(W, box(0.47, 0.0, 0.15, 0.15, 0.04), "W"),
    ]
    on_top = {T: [] if target_free else [A], A: [], B: [], C: [], W: []}
    return Segmentation(regions=regions, target_index=T, on_top=on_top)


# Seeds of the draws: enough for every free region of pile() to come up.
SEEDS = range(15)


@functools.cache
def planner_of(seed: int) -> RandomPlanner:
    return RandomPlanner(PlannerConfig(seed=seed), GRIPPER, GRID)


def decide(seg, seed, exclusions=None, config=None):
    """The decision of a random planner with `seed` (or `config`) on these inputs."""
    planner = planner_of(seed) if config is None else RandomPlanner(config, GRIPPER, GRID)
    return planner_decision(planner, seg, exclusions=exclusions)


@pytest.fixture(scope="module")
def bank():
    return GraspFilterBank(GRID, GraspConfig(), GRIPPER)


def test_the_pile_has_the_free_graspable_regions_it_is_meant_to(bank):
    scene = Scene.from_segmentation(pile(), bank)
    free = {i for i in range(len(scene)) if not scene.on_top[i] and scene.graspable(i)}
    assert free == {A, B, C}  # T lies under A, W is too wide


def test_it_draws_only_free_graspable_regions_and_each_of_them():
    seg = pile()
    drawn = [decide(seg, seed) for seed in SEEDS]
    assert all(d.ok and d.planner == "random" and d.grasp is not None for d in drawn)
    assert {d.region_index for d in drawn} == {A, B, C}
    assert all(not d.is_target for d in drawn)


def test_the_target_is_one_of_the_draws_when_it_is_free_and_graspable():
    drawn = [decide(pile(target_free=True), seed) for seed in SEEDS]
    assert {d.region_index for d in drawn} == {T, B, C}
    assert all(d.is_target == (d.region_index == T) for d in drawn)


def test_the_same_inputs_and_seed_draw_the_same_and_other_seeds_other_regions():
    seg = pile()
    first = [decide(seg, seed).region_index for seed in range(10)]
    # New planner systems, new contexts: nothing is kept between decisions but the inputs.
    again = [decide(seg, seed, config=PlannerConfig(seed=seed)).region_index for seed in range(10)]
    assert first == again
    assert len(set(first)) > 1


def test_the_draw_changes_from_one_decision_to_the_next():
    # The planner holds no state: an exclusion the supervisor adds after a failed pick is part
    # of the next draw's key, and so is a region fewer once a bag is taken.
    scene = Scene.from_segmentation(pile(), GraspFilterBank(GRID, GraspConfig(), GRIPPER))
    excluded = Exclusions(grasps=[Exclusion(0.3, 0.3, 0.0, "missed")])
    after = Scene(
        scene.bank, scene.occ, scene.height, scene.area, scene.on_top, exclusions=excluded
    )
    fewer = Scene(scene.bank, scene.occ[:4], scene.height[:4], scene.area[:4], scene.on_top)
    keys = [draw_key(3, s) for s in (scene, after, fewer)]
    assert keys[0] != keys[1] and keys[0] != keys[2] and keys[1] != keys[2]
    assert draw_key(3, scene) == keys[0] and draw_key(4, scene) != keys[0]
    seq = [decide(pile(), 3, Exclusions(grasps=[Exclusion(0.3, 0.3, 0.0)] * k)) for k in range(8)]
    assert len({d.region_index for d in seq}) > 1


def test_an_excluded_region_is_never_drawn():
    seg = pile()
    # B's centroid as an excluded object: B stays an obstacle and is not picked.
    no_b = Exclusions(objects=[[0.62, 0.17]])
    assert {decide(seg, seed, no_b).region_index for seed in SEEDS} == {A, C}


def test_with_nothing_free_graspable_it_does_what_the_baseline_does(bank):
    # The packed end of a row (tests/systems/test_planner.py): no region passes VALIDGRASPOBST;
    # the baseline's fallbacks (systems/stuck.py) answer, here the least obstructed grasp.
    seg = Segmentation(
        regions=[
            region(0, box(0.60, -0.09, 0.14, 0.085, 0.05), "T"),
            region(1, box(0.60, 0.0, 0.14, 0.085, 0.025), "X"),
            region(2, box(0.60, 0.09, 0.14, 0.085, 0.025), "Y"),
        ],
        target_index=0,
        on_top={0: [], 1: [], 2: []},
    )
    config = PlannerConfig(grasp=dataclasses.replace(GraspConfig(), yield_depth=0.0), seed=1)
    config.push.enabled = False
    flat = GraspFilterBank(GRID, config.grasp, GRIPPER)
    assert all(Scene.from_segmentation(seg, flat).graspable(k) is None for k in range(3))
    d = decide(seg, 1, config=config)
    base = baseline_plan(Scene.from_segmentation(seg, flat), 0, config)
    assert d.ok and "least obstructed" in d.reason and d.planner == "random"
    assert (d.region_index, d.grasp.x, d.grasp.y) == (base.region_index, base.grasp.x, base.grasp.y)
