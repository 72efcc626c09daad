"""The on-top graph's shape prior (systems/footprint_prior.py) on synthetic rectangles of
points whose footprints and overlaps are known."""

import numpy as np
import pytest

from pile_retrieval.systems.footprint_prior import (
    completed_rectangle,
    footprint_hull,
    overlap_area,
    reaches_under,
)

BAG = (0.17, 0.09)  # the largest bag: length, width (m)


def grid(x0, x1, y0, y1, step=0.002) -> np.ndarray:
    """(N, 2) points filling the rectangle [x0, x1] x [y0, y1]."""
    gx, gy = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step))
    return np.stack([gx.ravel(), gy.ravel()], 1)


def extent(poly) -> tuple:
    return tuple(np.round(np.r_[poly.min(axis=0), poly.max(axis=0)], 4))


def test_a_footprint_as_large_as_the_bag_is_not_grown():
    xy = grid(0.0, 0.18, 0.0, 0.10)
    poly = completed_rectangle(xy, toward=np.array([0.5, 0.5]), size=BAG)
    assert extent(poly) == pytest.approx((0.0, 0.0, 0.18, 0.10), abs=1e-4)
    assert overlap_area(poly, footprint_hull(xy)) == pytest.approx(0.018, rel=1e-3)


def test_a_short_piece_grows_to_the_bag_towards_its_neighbour_only():
    # 6 x 5 cm seen; its longer side (x) grows to the bag's length, its shorter (y) to the
    # bag's width, each on the neighbour's side, the far sides kept.
    xy = grid(0.0, 0.06, 0.0, 0.05)
    poly = completed_rectangle(xy, toward=np.array([0.10, 0.04]), size=BAG)
    assert extent(poly) == pytest.approx((0.0, 0.0, 0.17, 0.09), abs=1e-4)
    poly = completed_rectangle(xy, toward=np.array([-0.10, -0.02]), size=BAG)
    assert extent(poly) == pytest.approx((-0.11, -0.04, 0.06, 0.05), abs=1e-4)
    # A long, narrow piece along y: y is its length.
    xy = grid(0.0, 0.04, 0.0, 0.12)
    poly = completed_rectangle(xy, toward=np.array([0.10, 0.06]), size=BAG)
    assert extent(poly) == pytest.approx((0.0, 0.0, 0.09, 0.17), abs=1e-4)


def test_a_rotated_piece_grows_along_its_own_axes():
    # The 6 x 5 cm piece turned by 30 deg about the origin: its grown rectangle is the bag turned
    # the same way, its area the bag's.
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    R = np.array([[c, -s], [s, c]])
    xy = grid(0.0, 0.06, 0.0, 0.05) @ R.T
    poly = completed_rectangle(xy, toward=R @ [0.15, 0.08], size=BAG)
    assert overlap_area(poly, poly) == pytest.approx(0.17 * 0.09, rel=1e-3)
    unturned = poly @ R  # back in the piece's frame
    assert extent(unturned) == pytest.approx((0.0, 0.0, 0.17, 0.09), abs=1e-3)


def test_overlap_area_of_rectangles_and_empty_footprints():
    a = footprint_hull(grid(0.0, 0.10, 0.0, 0.10))
    b = footprint_hull(grid(0.06, 0.16, 0.05, 0.15))
    assert overlap_area(a, b) == pytest.approx(0.04 * 0.05, rel=1e-3)
    assert overlap_area(a, footprint_hull(grid(0.2, 0.3, 0.0, 0.1))) == 0.0
    assert overlap_area(a, footprint_hull(np.zeros((2, 2)))) == 0.0
    assert len(completed_rectangle(np.zeros((2, 2)), np.zeros(2), BAG)) == 0


def test_a_bag_hidden_under_its_neighbour_is_reached_one_beside_it_is_not():
    upper = grid(0.08, 0.24, 0.0, 0.08)  # a bag lying over the lower one's right end
    toward = upper.mean(axis=0)
    # 8 cm of the lower bag seen: grown to 17 cm it goes 9 cm under the upper one.
    hidden = grid(0.0, 0.08, 0.0, 0.08)
    assert reaches_under(upper, hidden, toward, BAG, 5e-4)
    # A whole bag (17 x 9 cm) seen ending 5 mm short of a higher one: no bag under it reaches
    # under that one, which lies beside it (on a third bag).
    whole = grid(-0.095, 0.075, 0.0, 0.09)
    assert not reaches_under(upper, whole, toward, BAG, 1e-4)
    # The same piece with a larger bag allowed: it might reach under.
    assert reaches_under(upper, whole, toward, (0.25, 0.09), 5e-4)
