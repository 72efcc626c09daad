"""Fixtures the tests of several rooms share; this folder on sys.path, so that test modules
import tests/helpers.py as `helpers`."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture(scope="module")
def kin():
    """ControllerKinematics of the iiwa's gripper frame in the controller plant."""
    from pile_retrieval.models import robot
    from pile_retrieval.systems.pick_motion import iiwa_gripper_kinematics

    return iiwa_gripper_kinematics(robot.make_controller_plant())
