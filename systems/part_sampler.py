"""Model-based grasp candidates on the task's part: parallel-jaw grasps drawn on the posed mesh's
surface inside the part box (systems/task_grasping.TaskPart), not on the camera's cloud.

The cloud sampler (systems/antipodal.py) draws contacts on what is seen of the target and its
estimate; a handle is a few per cent of a mug's surface, often half hidden, and its two flanks
(about as far apart as the sampler's normal neighbourhood) give it poor normals, so a view may
give no candidate on it at all. With the object's mesh posed (its pose estimate) the part is
known exactly: here each sample takes a surface point of the part, an approach within a cone
about the part's approach (the spec's, in O), the closing axis across the thinnest spread of
the part's surface about the point (a handle's thickness, a rim's wall), and the fingertips
`grasp_depth` past the point; `fit_to_part` then places it on the part and refuses it where the
pads would not hold the part. The caller still checks every candidate against the observed
scene (systems/task_grasping.geometry_problem: the table, the target's own points; the
planner: the other regions' points in the gripper's path).

Frames: W world; O the object's mesh frame; G the gripper (+z_G approach, +y_G closing, origin
at the pad centre).
"""

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from pile_retrieval.models.robot import GripperGeometry


def part_point_indices(center, size, surface_O: np.ndarray) -> np.ndarray:
    """Indices of the surface points inside the part box (centre, full edge lengths), O."""
    inside = np.all(np.abs(np.asarray(surface_O) - center) <= 0.5 * np.asarray(size), axis=1)
    return np.flatnonzero(inside)


def cone_direction(axis: np.ndarray, half_angle_deg: float, rng) -> np.ndarray:
    """A unit direction drawn uniformly (in solid angle) within half_angle_deg of `axis`."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    cos_t = 1.0 - rng.random() * (1.0 - np.cos(np.radians(half_angle_deg)))
    phi = 2 * np.pi * rng.random()
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    sin_t = np.sqrt(max(0.0, 1.0 - cos_t**2))
    return cos_t * axis + sin_t * (np.cos(phi) * u + np.sin(phi) * v)


def thinnest_axis(neighbours: np.ndarray, a: np.ndarray) -> np.ndarray | None:
    """Unit direction perpendicular to the approach `a` along which the points (relative to
    the contact) spread least once seen along `a`: across a handle seen from its side, across
    a wall seen from above; where the pads close (the antipodal sampler's rule). None with
    fewer than 5 points."""
    if len(neighbours) < 5:
        return None
    nb = neighbours - np.outer(neighbours @ a, a)
    nb = nb - nb.mean(axis=0)
    w, V = np.linalg.eigh(nb.T @ nb)
    for j in np.argsort(w):  # the eigenvector along a has no spread left: skip it
        y = V[:, j] - a * (V[:, j] @ a)
        if np.linalg.norm(y) > 0.5:
            return y / np.linalg.norm(y)
    return None


def grasp_at(
    p: np.ndarray, a: np.ndarray, y: np.ndarray, surface: np.ndarray, g: GripperGeometry, depth
) -> np.ndarray:
    """X_OG (4x4) approaching along a with closing axis y, fingertips `depth` past p, the jaws
    centred on the surface points (the part's) between the pads (their slab one pad wide and
    tall)."""
    x = np.cross(y, a)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, y, a])
    X[:3, 3] = p + (depth - g.tip_offset) * a
    local = (surface - X[:3, 3]) @ X[:3, :3]
    slab = (np.abs(local[:, 0]) <= 0.5 * g.pad_width) & (np.abs(local[:, 2]) <= 0.5 * g.pad_height)
    if slab.any():
        X[:3, 3] += 0.5 * (local[slab, 1].max() + local[slab, 1].min()) * y
    return X


def sample_on_part(
    part,
    X_WO: np.ndarray,
    g: GripperGeometry,
    n: int,
    rng,
    fit: Callable[[np.ndarray], np.ndarray | None],
    accept: Callable[[np.ndarray], bool] = lambda X: True,
    cone_deg: float = 45.0,
    jitter_deg: float = 8.0,
    grasp_depth: float = 0.03,
    neighbourhood: float = 0.012,
    tries_per_grasp: int = 20,
) -> list:
    """Up to n grasps [(X_WG 4x4, contact p_W)] on the part of the object posed at X_WO:
    contacts on the part's surface (part.surface_O inside part.center / part.size), approaches
    within cone_deg of part.axis (half of them within jitter_deg of it: a small handle holds
    only near its own approach), the closing axis `thinnest_axis` of the part's surface
    points within `neighbourhood` of the contact; each placed by fit (X_WG -> placed, or None:
    refused) and kept where accept(X_WG) holds (the observed scene's check). At most
    tries_per_grasp * n draws."""
    idx = part_point_indices(part.center, part.size, part.surface_O)
    if not len(idx) or n <= 0:
        return []
    pts = part.surface_O[idx]
    axis = np.asarray(part.axis, float)
    tree = cKDTree(pts)
    R, t = X_WO[:3, :3], X_WO[:3, 3]
    out: list = []
    for _ in range(tries_per_grasp * n):
        if len(out) >= n:
            break
        p = pts[int(rng.integers(len(pts)))]
        spread = cone_deg if rng.random() < 0.5 else min(cone_deg, jitter_deg)
        a = cone_direction(axis, spread, rng)
        y = thinnest_axis(pts[tree.query_ball_point(p, neighbourhood)] - p, a)
        if y is None:
            continue
        X_WG = fit(X_WO @ grasp_at(p, a, y, pts, g, grasp_depth))
        if X_WG is not None and accept(X_WG):
            out.append((X_WG, R @ p + t))
    return out
