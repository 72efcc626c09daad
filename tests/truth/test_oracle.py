"""The oracle on hand-built piles of flat boxes (truth/oracle.py): known minimum removals, the
order of a stack, the region it names, and the system with fixed inputs."""

import helpers
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.plan_types import PlannerConfig
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.truth import relations
from pile_retrieval.truth.bag_state import BagState
from pile_retrieval.truth.oracle import OraclePlanner, oracle_plan, oracle_removals, pile_scene

GRID = TableGrid()
THICK = 0.04
# The branch scene of tests/systems/test_planner.py: (x0, x1, y0, y1), top z.
BOXES = {
    "A": ((0.50, 0.57, -0.09, 0.09), 0.08),
    "B": ((0.60, 0.67, -0.09, 0.09), 0.08),
    "C": ((0.615, 0.655, -0.09, 0.09), 0.12),
    "T": ((0.50, 0.70, -0.035, 0.035), 0.04),
}


@pytest.fixture(scope="module")
def bank():
    return GraspFilterBank(GRID, GraspConfig(), GRIPPER)


def box_bag(name, box, top_z, yaw=0.0) -> BagState:
    """A flat one-cell bag: a box over (x0, x1, y0, y1) (before turning by yaw about its
    centre) whose top face is at top_z."""
    x0, x1, y0, y1 = box
    size = (x1 - x0, y1 - y0, THICK)
    X = RigidTransform(RollPitchYaw(0, 0, yaw), [(x0 + x1) / 2, (y0 + y1) / 2, top_z - THICK / 2])
    return BagState(name, np.array(size), X, [(X.GetAsMatrix4(), size)])


def branch_pile(names=("A", "B", "C", "T")) -> dict:
    return {n: box_bag(n, *BOXES[n]) for n in names}


def plan(bags, bank, seg=None):
    return oracle_plan(bags, relations.on_top(bags, {}), "T", bank, seg)


def test_the_true_on_top_graph_of_the_branch_pile(bank):
    bags = branch_pile()
    rel = relations.on_top(bags, {})
    assert rel == {("A", "T"), ("B", "T"), ("C", "T"), ("C", "B")}
    s = pile_scene(bags, rel, "T", bank)
    t = s.names.index("T")
    assert sorted(s.names[k] for k in s.on_top[t]) == ["A", "B", "C"]


def test_oracle_minimum_removals(bank):
    d = plan(branch_pile(), bank)
    assert d.truth.removals == ["A"] and d.truth.min_removals == 1 and d.bag_name == "A" and d.ok
    d = plan(branch_pile(("B", "C", "T")), bank)  # without A the target is graspable now
    assert d.truth.min_removals == 0 and d.is_target and d.ok


def test_oracle_must_clear_a_stack_in_order(bank):
    # A short target (0.12 m) whose middle is covered by B, with C on B: the ends are too short
    # for a pad plus its padding, and B cannot go before C. Minimum: C, then B.
    bags = {
        "T": box_bag("T", (0.56, 0.68, -0.035, 0.035), 0.04),
        "B": box_bag("B", (0.585, 0.655, -0.09, 0.09), 0.08),
        "C": box_bag("C", (0.60, 0.64, -0.09, 0.09), 0.12),
    }
    d = plan(bags, bank)
    assert d.truth.removals == ["C", "B"] and d.truth.min_removals == 2 and d.bag_name == "C"


def test_oracle_names_the_covering_region(bank):
    def region(i, name):
        (x0, x1, y0, y1), z = BOXES[name]
        pts = rectangle_points((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0, z)
        return helpers.region(i, pts, name)

    seg = Segmentation(regions=[region(i, n) for i, n in enumerate("BCAT")], target_index=3)
    assert plan(branch_pile(), bank, seg).region_index == 2  # A is region 2


def test_bags_out_of_the_pile_are_left_out(bank):
    bags = branch_pile()
    bags["gone"] = box_bag("gone", (0.25, 0.39, 0.40, 0.485), 0.05)  # in the drop bin
    s = pile_scene(bags, relations.on_top(bags, {}), "T", bank)
    assert "gone" not in s.names and "T" in s.names
    with pytest.raises(ValueError, match="not among the bags"):
        pile_scene({"A": bags["A"]}, set(), "T", bank)


def test_oracle_takes_green_on_the_eq1_pile(bank):
    # The pile of tests/systems/test_planner.py's Eq. 1 test: red under orange, yellow and
    # green; the oracle's shortest sequence is green alone, as NBO's choice.
    L, W = 0.14, 0.085
    bags = {}
    for name, x, y, yaw, z in [
        ("red", 0.60, 0.00, 0, 0.04),
        ("orange", 0.52, 0.00, 90, 0.08),
        ("yellow", 0.68, 0.01, 90, 0.08),
        ("green", 0.60, 0.075, 0, 0.12),
    ]:
        bags[name] = box_bag(name, (x - L / 2, x + L / 2, y - W / 2, y + W / 2), z, np.radians(yaw))
    d = oracle_plan(bags, relations.on_top(bags, {}), "red", bank)
    assert d.truth.removals == ["green"]


def test_a_bag_standing_on_its_side_on_the_target_is_removed_first(bank):
    # U (18 x 7 x 4 cm) stands on its 18 x 4 cm side along the target's middle, 7 cm tall:
    # seen from above it is that side, 4 cm wide, between where the fingers would close on
    # the target. Its own +z face is upright, a line from above: taken for its footprint, the
    # target would look graspable under it and U would have no grasp of its own.
    size = (0.18, 0.07, 0.04)
    X = RigidTransform(RollPitchYaw(np.pi / 2, 0, 0), [0.60, 0.0, 0.04 + 0.07 / 2])
    bags = {
        "T": box_bag("T", (0.50, 0.70, -0.035, 0.035), 0.04),
        "U": BagState("U", np.array(size), X, [(X.GetAsMatrix4(), size)]),
    }
    assert relations.on_top(bags, {}) == {("U", "T")}
    d = plan(bags, bank)
    assert d.truth.removals == ["U"] and d.bag_name == "U" and d.ok
    assert d.grasp.z_top == pytest.approx(0.11, abs=0.005)


def test_tight_neighbours_give_way_when_no_valid_grasp_sequence_exists(bank):
    # A and B, 7 cm wide, lie side by side across the target. With 2 cm between them a pad
    # fits in and A is taken with a valid grasp; flush, a pad between them would stand on the
    # other bag, so neither has a valid grasp and, as the planners' last resort does, the
    # oracle takes one with its least obstructed grasp, its pads pushing the other aside.
    def pile(gap):
        return {
            "T": box_bag("T", (0.50, 0.70, -0.035, 0.035), 0.04),
            "A": box_bag("A", (0.53 - gap / 2, 0.60 - gap / 2, -0.09, 0.09), 0.08),
            "B": box_bag("B", (0.60 + gap / 2, 0.67 + gap / 2, -0.09, 0.09), 0.08),
        }

    d = plan(pile(0.02), bank)
    assert d.truth.removals == ["A"] and "giving way" not in d.reason
    bags = pile(0.0)
    s = pile_scene(bags, relations.on_top(bags, {}), "T", bank)
    assert oracle_removals(s, s.names.index("T")) is None
    d = plan(bags, bank)
    assert d.truth.removals == ["A"] and d.ok and "neighbours giving way" in d.reason
    assert d.grasp.z_support == pytest.approx(0.04, abs=0.005)  # the pads reach down to T


def test_oracle_system_with_fixed_inputs():
    sys_ = OraclePlanner("T", PlannerConfig(), GRIPPER, GRID)
    assert [sys_.get_input_port(i).get_name() for i in range(sys_.num_input_ports())] == [
        "bags",
        "on_top",
        "segmentation",
        "exclusions",
    ]
    ctx = sys_.CreateDefaultContext()
    bags = branch_pile()
    sys_.GetInputPort("bags").FixValue(ctx, bags)
    sys_.GetInputPort("on_top").FixValue(ctx, relations.on_top(bags, {}))
    d = sys_.GetOutputPort("decision").Eval(ctx)
    assert d.ok and d.what == "A" and d.truth.min_removals == 1 and d.planner == "oracle"


def test_the_oracle_sees_the_scenarios_walls(bank):
    # T alone, its long side flush against a wall 8 cm high (WallSpec): no finger fits on the
    # wall's side, so no removal sequence frees it; without the wall it is taken at once.
    from pile_retrieval.diagrams.scenario import WallSpec

    bags = {"T": box_bag("T", (0.60, 0.68, -0.07, 0.07), 0.035)}
    wall = WallSpec(size=[0.02, 0.30, 0.08], xyz=[0.69, 0.0, 0.04])
    rel = relations.on_top(bags, {})
    assert oracle_plan(bags, rel, "T", bank).is_target
    d = oracle_plan(bags, rel, "T", bank, walls=[wall])
    assert not d.ok and "no removal sequence" in d.reason
    s = pile_scene(bags, rel, "T", bank, walls=[wall])
    assert s.unknown.max() == pytest.approx(0.08)
