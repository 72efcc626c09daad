"""Yielding grasps (Scene.yielding): known answers on hand-built scenes of flat rectangular
boxes, 3 cm high on the table, their long sides along W's y.

The row (top view, x to the right): three boxes 0.08 m wide and 0.14 m long, flush side by side:

    L  x in [0.52, 0.60]   M  x in [0.60, 0.68]   R  x in [0.68, 0.76]   |y| <= 0.07

M has no ordinary grasp: across it a finger lands on L or R, along it the box is longer than
the jaws open. Pressing yield_depth into L and R, the fingers get down beside M's edges.
"""

import math

import pytest
from helpers import region

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid

GRID = TableGrid()
CFG = GraspConfig()
TOP = 0.03
IL, IM, IR, ION = 0, 1, 2, 3
ROW = [(0.52, 0.60), (0.60, 0.68), (0.68, 0.76)]


def bank_of(**kw) -> GraspFilterBank:
    return GraspFilterBank(GRID, GraspConfig(**kw), GRIPPER)


@pytest.fixture(scope="module")
def bank():
    return bank_of()


def box_pts(x0, x1, y0, y1, z):
    return rectangle_points((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0, z)


def row_scene(bank, on_middle: bool = False) -> Scene:
    """The row L, M, R; with `on_middle`, a fourth box 0.05 x 0.10 m lying on M (top 6 cm)."""
    boxes = [(x0, x1, -0.07, 0.07, TOP) for x0, x1 in ROW]
    on_top = {k: [] for k in range(4 if on_middle else 3)}
    if on_middle:
        boxes.append((0.615, 0.665, -0.05, 0.05, 2 * TOP))
        on_top[IM] = [ION]
    regs = [region(k, box_pts(*b)) for k, b in enumerate(boxes)]
    return Scene.from_segmentation(Segmentation(regions=regs, target_index=IM, on_top=on_top), bank)


def tip_z(g) -> float:
    return float(g.X_WG.translation()[2]) - GRIPPER.tip_offset


def test_the_middle_of_a_flush_row_is_grasped_pressing_into_its_neighbours(bank):
    scene = row_scene(bank)
    assert scene.graspable(IM) is None
    g = scene.yielding(IM)
    assert g is not None
    assert abs(math.cos(g.theta)) > 0.999  # closing along x: across the row
    assert abs(g.x - 0.64) < 0.005 and abs(g.y) < 0.005
    assert 0.0 < g.yielding <= CFG.yield_depth + 1e-6
    # The tips stop yield_depth below the neighbours' tops (float32 height images).
    assert tip_z(g) == pytest.approx(TOP - CFG.yield_depth, abs=1e-6)
    assert g.yielding == pytest.approx(CFG.yield_depth, abs=1e-6)
    assert g.pad_contact >= CFG.min_pad_contact
    assert g.z_support == 0.0 and g.z_top == pytest.approx(TOP)
    assert g.obstacle_response == 1.0
    # The same answer again, from the memo.
    assert scene.yielding(IM) is g


def test_the_tips_never_go_below_the_clearance_over_the_table():
    g = row_scene(bank_of(yield_depth=0.03)).yielding(IM)
    assert g is not None
    assert tip_z(g) == pytest.approx(CFG.tip_clearance, abs=1e-6)
    assert g.yielding == pytest.approx(TOP - CFG.tip_clearance, abs=1e-6)


def test_without_yield_depth_there_is_no_yielding_grasp():
    assert row_scene(bank_of(yield_depth=0.0)).yielding(IM) is None


def test_what_lies_on_the_middle_box_still_blocks_it(bank):
    scene = row_scene(bank, on_middle=True)
    assert scene.regions_on(IM) == {ION} and scene.regions_on(IL) == frozenset()
    assert scene.graspable(IM) is None and scene.yielding(IM) is None
    # With the box on it gone the yielding grasp is back.
    g = scene.yielding(IM, removed=frozenset({ION}))
    assert g is not None and tip_z(g) == pytest.approx(TOP - CFG.yield_depth, abs=1e-6)


def test_a_graspable_region_has_no_yielding_grasp(bank):
    # L alone on the table: an ordinary grasp does.
    regs = [region(0, box_pts(0.52, 0.60, -0.07, 0.07, TOP))]
    scene = Scene.from_segmentation(Segmentation(regions=regs, on_top={0: []}), bank)
    assert scene.graspable(0) is not None and scene.yielding(0) is None


@pytest.mark.parametrize("bad", [-0.001, 0.031, float("nan")])
def test_yield_depth_is_checked(bad):
    with pytest.raises(ConfigError, match="field 'yield_depth'"):
        bank_of(yield_depth=bad)
