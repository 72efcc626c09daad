"""systems/geometry2d.py: rotated rectangles (corners, inside test, overlap) and the 2-D
transforms against known answers."""

import math

import numpy as np

from pile_retrieval.systems import geometry2d as g


def test_rectangle_corners_of_a_quarter_turn():
    c = g.rectangle_corners(1.0, 2.0, 0.4, 0.2, math.pi / 2)
    # length along +y after the turn: corners at (1 -+ 0.1, 2 +- 0.2)
    assert np.allclose(c, [[0.9, 2.2], [0.9, 1.8], [1.1, 1.8], [1.1, 2.2]])


def test_point_in_rotated_rectangle():
    pts = np.array([[0.0, 0.0], [0.14, 0.0], [0.0, 0.14], [0.2, 0.0], [0.1, 0.1]])
    # a 0.4 x 0.1 rectangle turned by 45 deg: its long axis along (1, 1)
    inside = g.in_rotated_rectangle(pts, 0.0, 0.0, 0.4, 0.1, math.pi / 4)
    assert inside.tolist() == [True, False, False, False, True]
    # unrotated: the border counts as inside
    assert g.in_rotated_rectangle(np.array([[0.2, 0.05]]), 0.0, 0.0, 0.4, 0.1).tolist() == [True]


def test_rectangle_overlap():
    a = g.rectangle_corners(0.0, 0.0, 0.2, 0.1)
    assert g.convex_polygons_overlap(a, g.rectangle_corners(0.15, 0.0, 0.2, 0.1))
    # touching edges only: no overlap
    assert not g.convex_polygons_overlap(a, g.rectangle_corners(0.2, 0.0, 0.2, 0.1))
    # beside each other in the axis-aligned box, yet apart once turned (a separating diagonal)
    b = g.rectangle_corners(0.16, 0.11, 0.2, 0.02, -math.pi / 4)
    assert not g.convex_polygons_overlap(a, b)
    assert g.convex_polygons_overlap(a, g.rectangle_corners(0.0, 0.0, 0.3, 0.02, math.pi / 2))


def test_transforms_round_trip():
    X = g.h2(0.3, [0.5, -0.2])
    xy = np.array([[0.1, 0.2], [-0.3, 0.05]])
    assert np.allclose(g.apply_xy(np.linalg.inv(X), g.apply_xy(X, xy)), xy)
    Y = g.yaw_of(g.to4(X))
    assert np.allclose(Y, X)
    flipped = np.diag([1.0, -1.0, -1.0, 1.0])
    assert g.yaw_of(flipped) is None


def test_rectangle_grid_and_points():
    grid = g.rectangle_grid((0.2, 0.1), 0.05)
    assert grid.shape == (8, 2) and np.allclose(grid.mean(axis=0), 0.0)
    pts = g.rectangle_points(0.6, 0.0, 0.1, 0.04, 0.0, z=0.03, step=0.01)
    assert pts.shape == (40, 3) and np.allclose(pts[:, 2], 0.03)
    assert g.in_rotated_rectangle(pts, 0.6, 0.0, 0.1, 0.04).all()
