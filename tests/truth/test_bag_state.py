"""BagState from the station's outputs: lumped cells from body poses and velocities, FEM bags from
their vertices."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.math import SpatialVelocity

from pile_retrieval.models.bags import box_tet_mesh
from pile_retrieval.truth.bag_state import BagLayout, box_points_from_above, fem_state, lumped_state


def test_lumped_state_from_body_poses_and_velocities():
    yaw = math.radians(30)
    R = RollPitchYaw(0, 0, yaw)
    cells = [
        RigidTransform(R, [0.6 + d * math.cos(yaw), 0.1 + d * math.sin(yaw), 0.02])
        for d in (-0.14 / 3, 0.0, 0.14 / 3)
    ]
    poses = [RigidTransform()] + cells  # body 0 is the world
    v = [SpatialVelocity(np.zeros(3), np.zeros(3))] * 4
    v[3] = SpatialVelocity(np.zeros(3), [0.0, 0.03, 0.04])
    s = lumped_state(BagLayout("red", [0.14, 0.085, 0.04], [1, 2, 3]), poses, v)
    assert s.X_WB.IsNearlyEqualTo(cells[1], 1e-12)  # the central cell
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


def test_points_from_above_cover_a_tilted_upturned_or_upright_box():
    size = (0.1, 0.05, 0.02)
    # Flat: the top face alone, a 11 x 6 grid at 1 cm.
    X = RigidTransform([0.5, 0.0, 0.01])
    p = box_points_from_above(X, size, 0.01)
    assert p.shape == (66, 3) and np.allclose(p[:, 2], 0.02)
    np.testing.assert_allclose(p[:, :2].min(0), [0.45, -0.025], atol=1e-9)
    np.testing.assert_allclose(p[:, :2].max(0), [0.55, 0.025], atol=1e-9)
    # Upside down: the face that now looks up, at the top of the box, not its underside.
    X = RigidTransform(RollPitchYaw(math.pi, 0, 0), [0.5, 0.0, 0.01])
    assert np.allclose(box_points_from_above(X, size, 0.01)[:, 2], 0.02)
    # On its side (rolled 90 degrees about its length): the 2 cm side face looks up, 5 cm high.
    X = RigidTransform(RollPitchYaw(math.pi / 2, 0, 0), [0.5, 0.0, 0.025])
    p = box_points_from_above(X, size, 0.005)
    assert np.allclose(p[:, 2], 0.05)
    np.testing.assert_allclose(p[:, :2].min(0), [0.45, -0.01], atol=1e-9)
    np.testing.assert_allclose(p[:, :2].max(0), [0.55, 0.01], atol=1e-9)
    # Tilted 60 degrees: the top face and the side that tilts up; the shadow spans
    # 5 cos 60 + 2 sin 60 cm across (the top face alone, 5 cos 60), up to the raised edge.
    tilt = math.radians(60)
    X = RigidTransform(RollPitchYaw(tilt, 0, 0), [0.5, 0.0, 0.05])
    p = box_points_from_above(X, size, 0.005)
    assert np.ptp(p[:, 1]) == pytest.approx(0.05 * math.cos(tilt) + 0.02 * math.sin(tilt))
    assert p[:, 2].max() == pytest.approx(0.05 + 0.025 * math.sin(tilt) + 0.01 * math.cos(tilt))
