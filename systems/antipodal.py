"""The antipodal sampler: parallel-jaw candidate grasps on an isolated object cloud (past the
thesis 001: its candidates are demonstrated, a robot proposes its own).

Frames: C the camera (the cloud's frame, camera at the origin); G the robot's gripper
(systems/grasp_frames.py: +z_G the approach, +y_G the closing direction, x_G = y_G x z_G,
origin at the pad centre).
"""

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from pile_retrieval.models.robot import GripperGeometry


def sample_antipodal_grasps(
    points_C,
    n,
    rng,
    gripper: GripperGeometry,
    neighbourhood=0.02,
    friction_deg=25.0,
    approach_jitter_deg=20.0,
    grasp_depth=0.03,
    clearance=0.01,
    approaches=None,
    seeds=None,
    seed_fraction=0.0,
    seed_radius=0.015,
):
    """Parallel-jaw candidates for `gripper` on an isolated object cloud (C frame; camera at
    the origin).

    Per sample: a contact point p with its normal (oriented to the camera); the approach is
    against the normal (jittered); the jaws close across the thin side of the local surface
    (smallest spread of the neighbourhood perpendicular to the approach). The pads reach
    grasp_depth past p along the approach; the object points between them (the slab one pad
    wide, from just before p to that depth) must span less than the opening less `clearance`,
    and where both jaw sides are seen their normals must be antipodal within the friction cone;
    on a single view the far side is often hidden and the width check alone decides. Returns a
    list of (X_CG 4x4 in the robot's G, p_C): G at the pad centre, centred on the slab's extent
    along the closing axis y_G, its fingertips grasp_depth beyond p.
    approaches: optional (K, 3) unit directions (frame C); each sample then draws its approach
    from them (jittered) instead of against the normal (side grasps of a cloud seen from
    above), as a demonstrator chooses a direction and clicks a visible point.
    seeds: optional (contacts (K, 3), approaches (K, 3)), frame C: a fraction seed_fraction of
    the samples takes a random seed k, its contact a cloud point within seed_radius of
    contacts[k] and its approach approaches[k] (jittered); the rest as above."""
    if not 0.0 < grasp_depth <= gripper.pad_height:
        raise ValueError(
            f"grasp_depth {grasp_depth} must be in (0, pad height {gripper.pad_height}]"
        )
    P = np.asarray(points_C, float)
    N = camera_facing_normals(P)
    tree = cKDTree(P)
    out: list[tuple[np.ndarray, np.ndarray]] = []  # (X_CG, contact p_C)
    cos_f = np.cos(np.deg2rad(friction_deg))
    for _ in range(20 * n):
        if len(out) >= n:
            break
        drawn = _draw_contact(P, N, tree, rng, approaches, seeds, seed_fraction, seed_radius)
        if drawn is None:
            continue
        i, base = drawn
        p = P[i]
        a = _jittered(base, approach_jitter_deg, rng)
        y = _closing_axis(P, tree, p, a, neighbourhood)
        if y is None:
            continue
        X = _grasp_pose(P, N, p, a, y, gripper, grasp_depth, clearance, cos_f)
        if X is not None:
            out.append((X, p.copy()))
    return out


def camera_facing_normals(P) -> np.ndarray:
    """(M, 3) normals of the cloud P (frame C), each oriented towards the camera at the origin."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.012, max_nn=30))
    pcd.orient_normals_towards_camera_location(np.zeros(3))
    return np.asarray(pcd.normals)


def _draw_contact(P, N, tree, rng, approaches, seeds, seed_fraction, seed_radius):
    """(contact index into P, approach direction before jitter) of one sample, or None where the
    drawn seed has no cloud point within seed_radius."""
    if seeds is not None and len(seeds[0]) and rng.random() < seed_fraction:
        k = int(rng.integers(len(seeds[0])))
        near = tree.query_ball_point(seeds[0][k], seed_radius)
        if not near:
            return None
        i = int(near[int(rng.integers(len(near)))])
        return i, np.asarray(seeds[1][k], float)
    i = int(rng.integers(len(P)))
    base = (
        -N[i] if approaches is None else np.asarray(approaches)[int(rng.integers(len(approaches)))]
    )
    return i, base


def _jittered(base, jitter_deg, rng) -> np.ndarray:
    """Unit approach z_G: `base` plus a random tilt of about jitter_deg."""
    a = base + np.tan(np.deg2rad(jitter_deg)) * rng.normal(size=3) / np.sqrt(3)
    a /= np.linalg.norm(a)
    return a


def _closing_axis(P, tree, p, a, neighbourhood):
    """Closing direction y_G at contact p for approach a: the direction of the smallest spread
    of the points within `neighbourhood` of p, within the plane perpendicular to a; None where
    the neighbourhood is too sparse or has no such direction."""
    nb = P[tree.query_ball_point(p, neighbourhood)] - p
    nb = nb - np.outer(nb @ a, a)
    if len(nb) < 5:
        return None
    w, V = np.linalg.eigh(nb.T @ nb)
    # eigenvector of the smallest spread within the plane perpendicular to a
    cands = [V[:, j] for j in np.argsort(w) if abs(V[:, j] @ a) < 0.5]
    if not cands:
        return None
    y = cands[0] - a * (cands[0] @ a)
    y /= np.linalg.norm(y)
    return y


def _grasp_pose(P, N, p, a, y, gripper: GripperGeometry, grasp_depth, clearance, cos_f):
    """X_CG (4x4) of the grasp at contact p with approach a and closing axis y, or None where the
    slab between the pads is too thin to hold, too wide for the opening, or its two seen jaw
    sides face the same way."""
    x = np.cross(y, a)  # across the pads, x_G = y_G x z_G
    rel = P - p
    slab = (
        (np.abs(rel @ x) < 0.5 * gripper.pad_width) & (rel @ a > -0.005) & (rel @ a < grasp_depth)
    )
    if slab.sum() < 3:
        return None
    ys = rel[slab] @ y
    width = ys.max() - ys.min()
    if width > gripper.max_opening - clearance:
        return None
    lo, hi = np.argmin(ys), np.argmax(ys)
    n_lo, n_hi = N[slab][lo], N[slab][hi]
    # where both jaw-side surfaces are seen edge-on to the jaws, they must face apart
    # within the friction cone (outward normals: -y on the low side, +y on the high side)
    if (
        width > 0.01
        and abs(n_lo @ y) > cos_f
        and abs(n_hi @ y) > cos_f
        and (n_lo @ y) * (n_hi @ y) > 0
    ):
        return None  # both sides face the same way: not an antipodal pair
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, y, a])
    X[:3, 3] = p + 0.5 * (ys.max() + ys.min()) * y + (grasp_depth - gripper.tip_offset) * a
    return X
