"""The relations of truth/relations.py on hand-built bags: one definition of each."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from pile_retrieval.models.world import PILE_X
from pile_retrieval.truth import relations
from pile_retrieval.truth.bag_state import BagState

SIZE = (0.14, 0.085, 0.04)


def bag(name, xyz, yaw_deg=0.0, size=SIZE, cells=1, speed=0.0, pitch_deg=0.0) -> BagState:
    """A straight bag of `cells` equal cells along its x, centred at xyz."""
    R = RollPitchYaw(0, math.radians(pitch_deg), math.radians(yaw_deg))
    X = RigidTransform(R, xyz)
    lc = size[0] / cells
    boxes = [
        (
            X.multiply(RigidTransform([lc * (k - (cells - 1) / 2), 0, 0])).GetAsMatrix4(),
            (lc, size[1], size[2]),
        )
        for k in range(cells)
    ]
    return BagState(name, np.array(size), X, boxes, speed)


def test_on_top_known_answers():
    a = bag("a", [0.6, 0.0, 0.02])
    half = bag("half", [0.67, 0.0, 0.06])  # half its length over a, one layer up
    far = bag("far", [0.6, 0.3, 0.06])  # higher, nowhere near
    beside = bag("beside", [0.6, 0.09, 0.02])  # touching side by side
    bags = {b.name: b for b in (a, half, far, beside)}
    assert relations.on_top(bags, {}) == {("half", "a")}
    # The area test alone: 7 x 8.5 cm of overlap, a above.
    up, down = relations.stacked_area(half.cells, a.cells)
    assert up == pytest.approx(0.07 * 0.085, rel=0.1) and down == 0.0


def test_the_overlap_that_makes_a_bag_lie_on_another():
    a = bag("a", [0.6, 0.0, 0.02])
    edge = bag("edge", [0.6 + SIZE[0] - 0.002, 0.0, 0.06])  # 2 mm over a's end, a layer up
    bags = {"a": a, "edge": edge}
    up, down = relations.stacked_area(edge.cells, a.cells)
    assert 0 < up < relations.MIN_STACK_AREA and down == 0.0
    assert relations.on_top(bags, {}) == set()
    assert relations.on_top(bags, {}, min_area=1e-4) == {("edge", "a")}
    assert relations.on_top(bags, {}, min_area=relations.MIN_STACK_AREA) == set()


def test_a_bag_leaning_on_an_edge_counts_by_contact():
    a = bag("a", [0.6, 0.0, 0.02])
    lean = bag("lean", [0.6, 0.10, 0.05], pitch_deg=0.0)  # no overlap, beside and higher
    bags = {"a": a, "lean": lean}
    assert relations.on_top(bags, {}) == set()
    # Touching, with a supporting it from below (the contact direction near vertical).
    assert relations.on_top(bags, {("lean", "a"): 0.8, ("a", "lean"): -0.8}) == {("lean", "a")}
    # Touching side by side: neither.
    assert relations.on_top(bags, {("lean", "a"): 0.1, ("a", "lean"): -0.1}) == set()


def test_a_draped_bag_counts_cell_by_cell():
    # A two-cell bag draped over the target's end: one cell on it, the other on the table.
    t = bag("t", [0.6, 0.0, 0.02])
    hi = RigidTransform([0.65, 0.0, 0.06]).GetAsMatrix4()
    lo = RigidTransform([0.72, 0.0, 0.02]).GetAsMatrix4()
    d = BagState(
        "d",
        np.array(SIZE),
        RigidTransform([0.685, 0, 0.04]),
        [(hi, (0.07, 0.085, 0.04)), (lo, (0.07, 0.085, 0.04))],
    )
    bags = {"t": t, "d": d}
    assert relations.on_top(bags, {}) == {("d", "t")}
    assert relations.covering(bags, relations.on_top(bags, {}), "t") == ["d"]


def test_covering_top_first_and_blocking_in_removal_order():
    bags = {
        "red": bag("red", [0.6, 0, 0.02]),
        "mid": bag("mid", [0.62, 0.03, 0.06]),
        "top": bag("top", [0.58, -0.02, 0.10], 90),
        "beside": bag("beside", [0.6, 0.2, 0.02]),
        "below": bag("below", [0.6, 0.0, -0.02]),
    }
    rel = relations.on_top(bags, {})
    assert relations.covering(bags, rel, "red") == ["top", "mid"]
    # b covers the target; c lies on b's far end only, d on c: d, c, then b.
    bags = {
        "red": bag("red", [0.6, 0, 0.02]),
        "b": bag("b", [0.6, 0.06, 0.06], 90),
        "c": bag("c", [0.6, 0.16, 0.10], 90),
        "d": bag("d", [0.6, 0.25, 0.14], 90),
        "beside": bag("beside", [0.4, -0.2, 0.02]),
    }
    rel = relations.on_top(bags, {})
    assert relations.covering(bags, rel, "red") == ["b"]
    assert relations.blocking(bags, rel, "red") == ["d", "c", "b"]


def test_place_bin_pile_and_rest():
    place, drop = [0.30, -0.45, 0.05], [0.30, 0.45, 0.05]
    assert relations.at_place(bag("t", [0.31, -0.44, 0.02]), place)
    assert not relations.at_place(bag("t", [0.36, -0.45, 0.02]), place)
    assert not relations.at_place(bag("t", [0.30, -0.45, 0.30]), place)  # still in the gripper
    assert relations.in_drop_bin(bag("b", [0.35, 0.40, 0.02]), drop)
    assert not relations.in_drop_bin(bag("b", [0.50, 0.45, 0.02]), drop)
    assert relations.in_pile(bag("p", [PILE_X[1] + 0.05, 0.0, 0.02]))
    assert not relations.in_pile(bag("p", [PILE_X[1] + 0.08, 0.0, 0.02]))
    assert relations.at_rest(bag("r", [0.6, 0, 0.02], speed=0.005))
    assert not relations.at_rest(bag("r", [0.6, 0, 0.02], speed=0.05))
    assert not relations.at_rest(bag("r", [0.6, 0, 0.02], speed=float("nan")))
