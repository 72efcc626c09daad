"""The frames of a grasp in the task-oriented grasp metric (thesis 001, Chapter 3) and the
conversions between them.

Frames:
  C  the camera: the frame of the scene clouds; the camera at the origin, as the thesis's
     Algorithm 2 assumes.
  G  the robot's gripper (models/robot.py): origin at the pad centre, +z_G the approach, +y_G
     the closing direction, +x_G = y_G x z_G. Every X_CG the metric takes or returns is in G.
  H  the thesis's hand frame: z_H = z_G the approach, x_H = y_G the jaw closing direction, so
     y_H = z_H x x_H = -x_G (a +90 deg turn about z_G). H shares G's origin: in the normalised
     frame (Eq. 3.6-3.7) the origin of X_CG drops out, so the thesis's palm standoff has no role.
  O  the object.
The "normalised gripper frame" of a grasp is H translated so that the contact point is at the
origin (Eq. 3.5-3.7). Inside, the metric works in H: `thesis_from_gripper` / `gripper_from_thesis`
are the one conversion, applied where a pose enters (to_gripper_frame, normalised_from_camera).
"""

import numpy as np

# 180 deg about the approach axis (z_G = z_H): a parallel-jaw gripper is symmetric under it.
FLIP = np.diag([-1.0, -1.0, 1.0])
# Orientation of H in G.
R_GH = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def with_rotation(X, R) -> np.ndarray:
    """A copy of the 4x4 pose X with its rotation turned by R in its own frame (X_AB R)."""
    out = np.array(X, float, copy=True)
    if out.shape != (4, 4):
        raise ValueError(f"expected a 4x4 pose, got shape {out.shape}")
    out[:3, :3] = out[:3, :3] @ R
    return out


def thesis_from_gripper(X_CG) -> np.ndarray:
    """X_CH: the thesis frame H (x_H closing, z_H approach) of a grasp given in the robot's G."""
    return with_rotation(X_CG, R_GH)


def gripper_from_thesis(X_CH) -> np.ndarray:
    """X_CG: the inverse of thesis_from_gripper."""
    return with_rotation(X_CH, R_GH.T)


def thesis_rotations(X_CG) -> np.ndarray:
    """(n, 3, 3) rotations R_CH of the thesis frames of poses X_CG (n, 4, 4) given in G."""
    return np.asarray(X_CG, float)[:, :3, :3] @ R_GH


def to_gripper_frame(points_C, X_CG, p_cp_C):
    """Eq. 3.5-3.7: points in the normalised gripper frame, i.e. R_CH^T (p_C - p_cp): the
    thesis frame H of the grasp X_CG (robot G), translated to put the contact at the origin."""
    R_CH = thesis_from_gripper(X_CG)[:3, :3]
    return (np.asarray(points_C, float) - np.asarray(p_cp_C, float)) @ R_CH


def normalised_from_camera(X_CG, p_cp_C) -> np.ndarray:
    """4x4 map of C into a grasp's normalised gripper frame (to_gripper_frame as a transform)."""
    R = thesis_from_gripper(X_CG)[:3, :3]
    N = np.eye(4)
    N[:3, :3] = R.T
    N[:3, 3] = -R.T @ np.asarray(p_cp_C, float).reshape(3)
    return N
