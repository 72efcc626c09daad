"""nbo-task's reach check (systems/task_planner.py): the poses at the place are those pick and
place will go to, and a grasp whose place the arm cannot reach is unreachable."""

import numpy as np
import pytest
from helpers import X_WG_along
from pydrake.math import RigidTransform, RotationMatrix

from pile_retrieval.systems.pick_interface import PickAndPlaceParams
from pile_retrieval.systems.task_planner import ik_reachable, place_poses


def _top_down(p):
    """G approaching straight down at p, closing along W's x."""
    R = RotationMatrix(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))
    return RigidTransform(R, np.asarray(p, float))


class _Kinematics:
    """IK that solves any pose with x >= x_min (the arm reaches forward), recording them."""

    def __init__(self, x_min):
        self.x_min, self.asked = x_min, []

    def ik(self, X, q_seed):
        self.asked.append(X.translation().copy())
        return np.zeros(7) if X.translation()[0] >= self.x_min else None


def test_the_place_poses_set_the_object_down_at_the_place_at_its_height():
    params = PickAndPlaceParams()
    poses = place_poses([0.3, -0.45, 0.02], 0.01, params)
    X = _top_down([0.6, 0.1, 0.09])
    p_WO = np.array([0.6, 0.1, 0.05])  # O 4 cm under the pads
    lift, above, at = poses(X, p_WO, 0.05)
    p_GO = X.inverse().multiply(p_WO)
    assert at.multiply(p_GO) == pytest.approx([0.3, -0.45, 0.06])  # its height + the release
    assert above.translation()[:2] == pytest.approx(at.translation()[:2])
    assert above.translation()[2] >= at.translation()[2] + 0.08 - 1e-9
    assert lift.translation()[:2] == pytest.approx([0.6, 0.1])
    # the wrist turns with the base's azimuth only: still approaching straight down
    assert at.rotation().matrix()[:, 2] == pytest.approx([0.0, 0.0, -1.0])
    # without a height, O goes to the place's own z
    assert poses(X, p_WO, None)[2].multiply(p_GO)[2] == pytest.approx(0.03)


def test_a_grasp_whose_place_the_arm_cannot_reach_is_unreachable():
    poses = place_poses([0.3, -0.45, 0.02], 0.01, PickAndPlaceParams())
    X = _top_down([0.6, 0.1, 0.09]).GetAsMatrix4()
    p_WO = np.array([0.6, 0.1, 0.05])
    kin = _Kinematics(x_min=0.5)  # the grasp, yes; the place at x = 0.3, no
    assert ik_reachable(kin, 0.14, np.zeros(7))(X)
    place = lambda G: poses(G, p_WO, 0.05)  # noqa: E731
    assert not ik_reachable(kin, 0.14, np.zeros(7), place)(X)
    kin = _Kinematics(x_min=0.2)
    assert ik_reachable(kin, 0.14, np.zeros(7), place)(X)
    # pre-grasp, grasp, then the lift, above the place and the place
    assert len(kin.asked) == 5
    assert kin.asked[-1][:2] == pytest.approx([0.3, -0.45])


def test_capsules_lowest_z_is_the_lowest_end_less_its_radius():
    from pile_retrieval.systems.pick_motion import capsules_lowest_z

    ends = np.array([[[0.0, 0.0, 0.3], [0.0, 0.0, 0.5]], [[0.5, 0.0, 0.10], [0.6, 0.0, 0.08]]])
    assert capsules_lowest_z(ends, np.array([0.07, 0.06])) == pytest.approx(0.02)
    assert capsules_lowest_z(np.zeros((0, 2, 3)), np.zeros(0)) == np.inf


def test_a_low_side_grasp_that_lays_the_wrist_on_the_table_is_unreachable(kin):
    # the iiwa's own kinematics: straight down at 10 cm the arm stands clear of the table;
    # approaching level at 5 cm its wrist's links reach below the table top
    from pile_retrieval.models import robot
    from pile_retrieval.systems.task_planner import arm_clear_of_table

    clear = arm_clear_of_table(kin, 0.005)
    top = X_WG_along([0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [0.6, 0.0, 0.10])
    level = X_WG_along([0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.6, 0.0, 0.05])
    for X, clear_of_table in ((top, True), (level, False)):
        assert ik_reachable(kin, 0.14, robot.IIWA_HOME_Q)(X)
        assert ik_reachable(kin, 0.14, robot.IIWA_HOME_Q, clear=clear)(X) == clear_of_table
