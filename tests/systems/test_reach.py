"""The arm's reach (models.robot.TOP_DOWN_REACH): every top-down grasp over the pile area, at bag
heights 0.02-0.15 m and any yaw, can be planned through (approach, descend, lift, carry to the
drop bin) by PickAndPlace's own IK, trying the grasp's 180-degree twin; just outside the band it
cannot."""

import math

import numpy as np
import pytest

from pile_retrieval.models import robot
from pile_retrieval.models.world import PILE_HALF_WIDTH, PILE_R, in_pile_area
from pile_retrieval.systems.grasping import X_WG_top_down
from pile_retrieval.systems.pick_interface import PickAndPlaceParams, PickRequest
from pile_retrieval.systems.pick_motion import plan_pick

DROP = np.array([0.30, 0.45, 0.05])


def plans(kin, x, y, support_z, yaw) -> bool:
    z = support_z + 0.01 + robot.GRIPPER.tip_offset  # the fingertips 1 cm above the support
    req = PickRequest(
        id=1, X_WG=X_WG_top_down(x, y, z, yaw), width=0.1, place=DROP, release_height=0.1
    )
    plan, _ = plan_pick(kin, req, robot.IIWA_HOME_Q, robot.IIWA_HOME_Q, PickAndPlaceParams())
    return plan is not None


def grid():
    """Points over the pile area: its near, middle and far radius, at its two sides and on the
    x axis."""
    out = []
    for r in (PILE_R[0], 0.5 * (PILE_R[0] + PILE_R[1]), PILE_R[1]):
        a_max = math.asin(min(1.0, PILE_HALF_WIDTH / r))
        out += [(r * math.cos(a), r * math.sin(a)) for a in (-a_max, 0.0, a_max)]
    return out


@pytest.mark.slow
def test_every_top_down_grasp_over_the_pile_area_is_reachable(kin):
    failures = []
    for x, y in grid():
        assert in_pile_area((x, y))
        # Bags 0.04 high on the table, on one bag and on two (tops at 0.04, 0.10, 0.15 m).
        for support_z in (0.0, 0.06, 0.11):
            for yaw_deg in (0, 45, 90, 135):
                if not plans(kin, x, y, support_z, math.radians(yaw_deg)):
                    failures.append((round(x, 3), round(y, 3), support_z, yaw_deg))
    assert not failures, failures


def test_just_outside_the_band_is_out_of_reach(kin):
    assert not plans(kin, PILE_R[0] - 0.06, 0.0, 0.0, 0.0)
    assert not plans(kin, PILE_R[1] + 0.06, 0.0, 0.0, 0.0)
