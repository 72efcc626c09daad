"""BagState from the station's outputs: lumped cells from body poses and velocities, FEM bags from
their vertices."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.math import SpatialVelocity

from models.bags import box_tet_mesh
from truth.bag_state import BagLayout, box_points, fem_state, lumped_state


def test_lumped_state_from_body_poses_and_velocities():
    yaw = math.radians(30)
    R = RollPitchYaw(0, 0, yaw)
    cells = [RigidTransform(R, [0.6 + d * math.cos(yaw), 0.1 + d * math.sin(yaw), 0.02])
             for d in (-0.14 / 3, 0.0, 0.14 / 3)]
    poses = [RigidTransform()] + cells  # body 0 is the world
    v = [SpatialVelocity(np.zeros(3), np.zeros(3))] * 4
    v[3] = SpatialVelocity(np.zeros(3), [0.0, 0.03, 0.04])
    s = lumped_state(BagLayout("red", [0.14, 0.085, 0.04], [1, 2, 3]), poses, v)
    assert s.X_WB.IsNearlyEqualTo(cells[1], 1e-12)   # the central cell
    np.testing.assert_allclose(s.p_WO, [0.6, 0.1, 0.02], atol=1e-12)
    assert s.speed == pytest.approx(0.05)
    assert s.top_z == pytest.approx(0.04) and s.bottom_z == pytest.approx(0.0)
    top = s.top_points()
    assert np.allclose(top[:, 2], 0.04)
    # The footprint covers the bag's length: its ends lie 7 cm from the centre along x_B.
    u = (top[:, :2] - [0.6, 0.1]) @ [math.cos(yaw), math.sin(yaw)]
    assert u.min() == pytest.approx(-0.07, abs=1e-9) and u.max() == pytest.approx(0.07, abs=1e-9)


def test_fem_state_recovers_a_moved_mesh():
    size = (0.14, 0.085, 0.04)
    verts, _ = box_tet_mesh(size, (4, 2, 2))
    X0 = RigidTransform(RollPitchYaw(0, 0, 0.3), [0.6, 0.0, 0.02])
    ref = verts @ X0.rotation().matrix().T + X0.translation()
    X1 = RigidTransform(RotationMatrix.MakeZRotation(0.5), [0.05, -0.02, 0.1]) @ X0
    now = verts @ X1.rotation().matrix().T + X1.translation()
    layout = BagLayout("f", list(size), reference_vertices=ref)
    s = fem_state(layout, now)
    assert s.X_WB.IsNearlyEqualTo(X1, 1e-9)
    np.testing.assert_allclose(s.p_WO, X1.translation(), atol=1e-9)
    assert math.isnan(s.speed)


def test_box_points_top_and_bottom():
    X = RigidTransform([0.5, 0.0, 0.1])
    top = box_points(X, (0.1, 0.05, 0.02), spacing=0.01)
    both = box_points(X, (0.1, 0.05, 0.02), spacing=0.01, bottom=True)
    assert np.allclose(top[:, 2], 0.11) and len(both) == 2 * len(top)
    assert set(np.round(both[:, 2], 6)) == {0.09, 0.11}
