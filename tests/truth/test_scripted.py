"""The scripted planner on hand-built bags (truth/scripted.py): its grasp, its order, the system
with fixed inputs."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from pile_retrieval.models.robot import GRIPPER, GripperGeometry
from pile_retrieval.systems.grasp_filters import GraspConfig
from pile_retrieval.truth import relations
from pile_retrieval.truth.bag_state import BagState
from pile_retrieval.truth.scripted import ScriptedPlanner, bag_grasp, scripted_plan

SIZE = (0.14, 0.085, 0.04)


def bag(name, xyz, yaw_deg=0.0, size=SIZE) -> BagState:
    X = RigidTransform(RollPitchYaw(0, 0, math.radians(yaw_deg)), xyz)
    return BagState(name, np.array(size), X, [(X.GetAsMatrix4(), size)])


def test_bag_grasp_straddles_the_short_side():
    b = bag("b", [0.6, 0.1, 0.02], yaw_deg=30)
    g = bag_grasp(b, GRIPPER, GraspConfig())
    R = g.X_WG.rotation().matrix()
    # Closing along the bag's y, approach straight down, tips 1 cm above the table.
    y_bag = np.array([-math.sin(math.radians(30)), math.cos(math.radians(30)), 0])
    assert abs(R[:, 1] @ y_bag) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(
        g.X_WG.translation(), [0.6, 0.1, 0.01 + GRIPPER.tip_offset], atol=1e-12
    )
    assert g.width == pytest.approx(0.085 + 0.02)
    wide = bag("w", [0.6, 0.1, 0.02], size=(0.16, 0.12, 0.04))
    assert bag_grasp(wide, GRIPPER, GraspConfig()).width == pytest.approx(0.11)  # the stroke
    big = GripperGeometry(max_opening=0.16)
    assert bag_grasp(wide, big, GraspConfig()).width == pytest.approx(0.14)


def test_order_then_target():
    bags = {"red": bag("red", [0.6, 0.05, 0.02]), "blue": bag("blue", [0.62, 0.05, 0.06])}
    rel = relations.on_top(bags, {})
    for remove in (["blue"], []):
        d = scripted_plan(bags, rel, "red", remove, GRIPPER, GraspConfig())
        assert d.ok and d.what == "blue" and not d.is_target
    # blue gone to the bin: the target is next.
    bags["blue"] = bag("blue", [0.3, 0.45, 0.02])
    rel = relations.on_top(bags, {})
    for remove in (["blue"], []):
        d = scripted_plan(bags, rel, "red", remove, GRIPPER, GraspConfig())
        assert d.ok and d.what == "red" and d.is_target


def test_system_with_fixed_inputs():
    sys_ = ScriptedPlanner("red", [], GRIPPER)
    ctx = sys_.CreateDefaultContext()
    bags = {"red": bag("red", [0.6, 0.05, 0.02]), "blue": bag("blue", [0.62, 0.05, 0.06])}
    sys_.GetInputPort("bags").FixValue(ctx, bags)
    sys_.GetInputPort("on_top").FixValue(ctx, relations.on_top(bags, {}))
    d = sys_.GetOutputPort("decision").Eval(ctx)
    assert d.what == "blue" and d.planner == "scripted" and d.truth.removals == ["blue"]
