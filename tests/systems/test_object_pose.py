"""The object pose estimate's pure parts: the free-space test and pose comparison."""

import numpy as np

from pile_retrieval.systems.object_pose import (
    free_space_violation,
    free_space_violations,
    same_pose,
)

# A 64 x 48 camera at the world origin looking along +z (X_WC = I), 1 px ~ 1.6 mm at 1 m.
FX = FY = 640.0
CX, CY = 32.0, 24.0
H, W = 48, 64


def square(z, half=0.01, n=40):
    """Points of a square facing the camera at depth z, with their normals (towards it)."""
    u, v = np.meshgrid(np.linspace(-half, half, n), np.linspace(-half, half, n))
    P = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, z)])
    return P, np.tile([0.0, 0.0, -1.0], (len(P), 1))


def test_the_camera_seeing_past_the_model_is_a_violation_and_an_occluder_is_not():
    P, N = square(1.0)
    far, near = np.full((H, W), 1.5), np.full((H, W), 0.5)
    assert free_space_violation(P, far, np.eye(4), FX, FY, CX, CY, 0.01, N) == 1.0
    assert free_space_violation(P, near, np.eye(4), FX, FY, CX, CY, 0.01, N) == 0.0
    half = far.copy()
    half[:, : int(CX)] = 0.5  # the left half of the image occluded
    v = free_space_violation(P, half, np.eye(4), FX, FY, CX, CY, 0.01, N)
    assert 0.4 < v < 0.6
    # within the margin behind the model: no violation; facing away: not counted
    assert (
        free_space_violation(P, np.full((H, W), 1.005), np.eye(4), FX, FY, CX, CY, 0.01, N) == 0.0
    )
    assert free_space_violation(P, far, np.eye(4), FX, FY, CX, CY, 0.01, -N) == 0.0
    # out of the image: nothing to test
    assert free_space_violation(P + [1.0, 0.0, 0.0], far, np.eye(4), FX, FY, CX, CY, 0.01, N) == 0.0


def test_copies_are_tested_each_against_its_own_z_buffer():
    P, N = square(1.0)
    depth = np.full((H, W), 0.5)
    depth[:, int(CX) :] = 1.5  # the right half seen far away
    left, right = P - [0.012, 0.0, 0.0], P + [0.012, 0.0, 0.0]
    behind = P + [0.0, 0.0, 0.2]  # hidden behind `right` if both were one model
    models = np.stack([left, right, behind])
    normals = np.stack([N, N, N])
    got = free_space_violations(models, depth, np.eye(4), FX, FY, CX, CY, 0.01, normals)
    one_by_one = [
        free_space_violation(m, depth, np.eye(4), FX, FY, CX, CY, 0.01, N) for m in models
    ]
    assert np.allclose(got, one_by_one)
    assert got[0] == 0.0 and got[1] == 1.0 and got[2] > 0.3
    assert np.allclose(
        free_space_violations(
            models.astype(np.float32),
            depth,
            np.eye(4),
            FX,
            FY,
            CX,
            CY,
            0.01,
            normals.astype(np.float32),
        ),
        got,
    )


def test_same_pose():
    X = np.eye(4)
    Y = np.eye(4)
    Y[:3, 3] = [0.0002, 0.0, 0.0]
    c, s = np.cos(np.radians(0.3)), np.sin(np.radians(0.3))
    Y[:2, :2] = [[c, -s], [s, c]]
    assert same_pose(X, Y, 0.0003, 0.5)
    assert not same_pose(X, Y, 0.0001, 0.5) and not same_pose(X, Y, 0.0003, 0.2)
