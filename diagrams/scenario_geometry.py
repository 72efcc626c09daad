"""Geometry the scenario loader checks before anything is built: how much of the pile area the
camera sees, how deep the bags' spawn boxes interpenetrate, how far a box reaches into the
table, and how far a point lies from a box. Vectorised numpy; frames as in diagrams/scenario.py
(W: z up, table top z = 0; C: Drake's camera frame, +z the optical axis, +x right, +y down).
"""

import functools

import numpy as np
from pydrake.math import RollPitchYaw

from pile_retrieval.models.world import PILE_X, PILE_Y, in_pile_area
from pile_retrieval.systems.camera import pixel_coordinates, world_to_camera

# Spawn boxes (a bag's size at xyz, rpy_deg; a wall) may interpenetrate each other, and the
# table, by this much, m; deeper, the contact solver shoots them apart as the simulation starts.
SPAWN_OVERLAP_TOLERANCE = 0.005
# Spacing of the grid of points over the pile area the camera check projects, m.
PILE_GRID_STEP = 0.01


@functools.lru_cache(maxsize=4)
def pile_grid(step: float = PILE_GRID_STEP) -> np.ndarray:
    """(N, 3) points `step` apart over the pile area (models.world.in_pile_area) at z = 0."""
    x = np.arange(PILE_X[0], PILE_X[1] + 1e-9, step)
    y = np.arange(PILE_Y[0], PILE_Y[1] + 1e-9, step)
    X, Y = np.meshgrid(x, y, indexing="ij")
    p = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    p = p[[in_pile_area(q) for q in p]]
    p.setflags(write=False)
    return p


def visible_fraction(
    points_W, X_WC, intrinsics, width: int, height: int, depth_range=None
) -> float:
    """The fraction of `points_W` (N, 3) a pinhole camera at X_WC (4x4) sees: in front of it,
    projected inside the width x height image (intrinsics (fx, fy, cx, cy), pixel centres at
    integer coordinates), and, with depth_range (near, far), at a depth strictly inside it.
    Occlusion is not considered."""
    p_C = world_to_camera(np.asarray(points_W, float), X_WC)
    z = p_C[:, 2]
    seen = z > 1e-9  # in front of the camera
    u, v = pixel_coordinates(p_C[seen], *intrinsics).T
    seen[seen] = (u >= -0.5) & (u <= width - 0.5) & (v >= -0.5) & (v <= height - 0.5)
    if depth_range is not None:
        seen &= (z > depth_range[0]) & (z < depth_range[1])
    return float(seen.mean()) if len(seen) else 0.0


def box_frames(sizes, xyzs, rpys_deg) -> tuple:
    """(centres (n, 3), rotations R_WB (n, 3, 3), half sizes (n, 3)) of boxes given as the
    scenario gives bags: full edge lengths, centre in W, roll-pitch-yaw in degrees."""
    R = np.array([RollPitchYaw(np.radians(r)).ToRotationMatrix().matrix() for r in rpys_deg])
    return (
        np.asarray(xyzs, float).reshape(-1, 3),
        R.reshape(-1, 3, 3),
        0.5 * np.asarray(sizes, float).reshape(-1, 3),
    )


def box_penetration(centres, rotations, halves) -> tuple:
    """(i, j, depth) for every pair i < j of oriented boxes: how deep they interpenetrate, m
    (<= 0: apart, -depth is then a lower bound of their distance). Separating axis theorem: the
    least overlap of the two boxes' projections over the 15 candidate axes (the 3 face normals
    of each and the 9 cross products of their edges); for two convex boxes it is the shortest
    translation that separates them."""
    c = np.asarray(centres, float)
    R = np.asarray(rotations, float)
    h = np.asarray(halves, float)
    i, j = np.triu_indices(len(c), 1)
    if len(i) == 0:
        return i, j, np.zeros(0)
    A = np.swapaxes(R[i], 1, 2)  # (m, 3, 3): row k is box i's axis k in W
    B = np.swapaxes(R[j], 1, 2)
    cross = np.cross(A[:, :, None, :], B[:, None, :, :]).reshape(-1, 9, 3)
    axes = np.concatenate([A, B, cross], axis=1)  # (m, 15, 3)
    norm = np.linalg.norm(axes, axis=2)
    usable = norm > 1e-9  # parallel edges give no axis
    axes = axes / np.where(usable, norm, 1.0)[..., None]
    r_i = np.einsum("mak,mk->ma", np.abs(axes @ np.swapaxes(A, 1, 2)), h[i])
    r_j = np.einsum("mak,mk->ma", np.abs(axes @ np.swapaxes(B, 1, 2)), h[j])
    dist = np.abs(np.einsum("mak,mk->ma", axes, c[j] - c[i]))
    overlap = np.where(usable, r_i + r_j - dist, np.inf)
    return i, j, overlap.min(axis=1)


def lowest_z(centres, rotations, halves) -> np.ndarray:
    """(n,) the height of each box's lowest corner in W."""
    c, R, h = (np.asarray(a, float) for a in (centres, rotations, halves))
    return c[:, 2] - np.einsum("nk,nk->n", np.abs(R[:, 2, :]), h)


def box_distance(points_W, centre, rotation, half) -> np.ndarray:
    """(N,) the distance of each point (N, 3) from an oriented box (centre in W, R_WB, half
    sizes), m; 0 inside it."""
    local = np.abs((np.asarray(points_W, float) - np.asarray(centre, float)) @ rotation)
    return np.linalg.norm(np.maximum(local - np.asarray(half, float), 0.0), axis=1)
