"""The arm's links against what the camera sees (systems/arm_clearance.py): a capsule meets a
seen point's column from the table up to the point, and nbo-task's reach check turns down a
grasp whose wrist would rest on a bag."""

import numpy as np
import pytest
from helpers import X_WG_along

from pile_retrieval.systems.arm_clearance import SeenColumns


def _level(z, r):
    """A level capsule along x from -0.2 to 0.2 at height z, radius r: (ends, radii)."""
    return np.array([[[-0.2, 0.0, z], [0.2, 0.0, z]]]), np.array([r])


def test_a_capsule_meets_the_columns_under_and_beside_it_up_to_their_tops():
    # a point 5 cm up right under a capsule at 10 cm of radius 5 cm: touched, not below
    cols = SeenColumns(np.array([[0.0, 0.0, 0.05]]))
    assert cols.met_by_capsules(*_level(0.10, 0.049)) == 0
    assert cols.met_by_capsules(*_level(0.10, 0.051)) == 1
    # the margin grows the capsule
    assert cols.met_by_capsules(*_level(0.10, 0.045), margin=0.006) == 1
    # beside the axis at 3 cm the capsule's underside is 10 - 4 = 6 cm up: a 5 cm top misses,
    # a 6.5 cm top is met
    side = SeenColumns(np.array([[0.1, 0.03, 0.05], [0.1, -0.03, 0.065]]))
    assert side.met_by_capsules(*_level(0.10, 0.05)) == 1
    # a column is solid below its top: a capsule lower than the point but over it meets it
    tall = SeenColumns(np.array([[0.0, 0.0, 0.30]]))
    assert tall.met_by_capsules(*_level(0.10, 0.05)) == 1
    # out of reach in the table plane: no
    far = SeenColumns(np.array([[0.0, 0.08, 0.30], [0.3, 0.0, 0.30]]))
    assert far.met_by_capsules(*_level(0.10, 0.05)) == 0


def test_columns_count_once_however_many_capsules_meet_them():
    cols = SeenColumns(np.array([[0.0, 0.0, 0.05], [0.1, 0.0, 0.05]]))
    ends = np.concatenate([_level(0.08, 0.05)[0], _level(0.09, 0.05)[0]])
    assert cols.met_by_capsules(ends, np.array([0.05, 0.05])) == 2
    assert SeenColumns(np.zeros((0, 3))).met_by_capsules(*_level(0.1, 0.05)) == 0


def test_a_side_grasp_whose_wrist_rests_on_a_seen_bag_is_unreachable(kin):
    # the iiwa's own kinematics: a grasp approaching along +y (tilted 11 deg down) at 8 cm,
    # the wrist's last links at 10-13 cm, 6 cm round; two stacked bags' top (7 cm up) seen
    # behind the grasp, under the wrist, block it; the same top past the fingertips, or far to
    # the side, does not
    from pile_retrieval.models import robot
    from pile_retrieval.systems.task_planner import arm_clear_of_scene, ik_reachable

    X = X_WG_along([0.0, 1.0, -0.2], [1.0, 0.0, 0.0], [0.6, 0.0, 0.08])
    assert ik_reachable(kin, 0.14, robot.IIWA_HOME_Q)(X)

    def bag(cx, cy):
        xs, ys = np.meshgrid(np.linspace(-0.06, 0.06, 13), np.linspace(-0.04, 0.04, 9))
        return np.column_stack([xs.ravel() + cx, ys.ravel() + cy, np.full(xs.size, 0.07)])

    for points, clear in (
        (bag(0.6, -0.17), False),  # under the wrist, behind the grasp
        (bag(0.6, 0.16), True),  # past the fingertips
        (bag(0.25, 0.35), True),  # far to the side
    ):
        check = arm_clear_of_scene(kin, SeenColumns(points), 0.005)
        assert ik_reachable(kin, 0.14, robot.IIWA_HOME_Q, clear=check)(X) == clear


def test_obstacle_columns_leave_out_the_target_region():
    from types import SimpleNamespace

    from pile_retrieval.systems.task_planner import obstacle_columns

    regions = [SimpleNamespace(points=np.full((3, 3), k, float)) for k in range(3)]
    seg = SimpleNamespace(regions=regions, target_index=1)
    cols = obstacle_columns(seg, seg.target_index)
    assert len(cols) == 6
    assert set(cols.points[:, 0]) == {0.0, 2.0}
    assert len(obstacle_columns(SimpleNamespace(regions=regions[:1]), 0)) == 0


@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_the_spheres_cover_the_capsule_between_them(margin):
    # a point just inside the capsule's underside midway between two of its spheres is met
    r = 0.05
    z = 0.10 - (r + margin) + 0.002
    xs = np.linspace(-0.2, 0.2, 81)
    cols = SeenColumns(np.column_stack([xs, np.zeros_like(xs), np.full_like(xs, z)]))
    assert cols.met_by_capsules(*_level(0.10, r), margin=margin) == len(xs)
