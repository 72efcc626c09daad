"""The target estimate's plain data type, TargetEstimate (T_e), which every target estimator
returns (systems.registration's TargetShapeEstimator, a plug-in's systems.user_estimator.
UserEstimator, systems.object_pose's) and the planners read; importing it pulls in no
estimator.

Frames: W world (z up, table top z = 0); B the template's own (bag) frame (systems/templates.py).
"""

from dataclasses import dataclass, field

import numpy as np


@dataclass
class TargetEstimate:
    """T_e: the estimated full shape of the target."""

    # (N, 3) points of T_e in W (its top surface / outline).
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # Footprint on systems.table_grid.TableGrid (bool image, grid.shape), or None.
    footprint: np.ndarray | None = None
    # Which method produced it: "icp", "tps_rpm", "modified_tps_rpm", "model_icp" (an object's
    # mesh posed on its region, systems/object_pose.py), or "none" (no estimate).
    method: str = "none"
    # Why there is no estimate, or notes on the fit.
    message: str = ""
    # (M, 3) ordered closed outline of T_e in W (the warped template outline).
    outline: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # 3x3 homogeneous 2D transform X_WB (template frame B -> W, xy and yaw) found by the rigid
    # stage (ICP); the TPS warp starts from it. None without an estimate.
    X_WB_xy: np.ndarray | None = None
    # Number of filtered boundary points of r (Alg. 3 line 2) that were the fixed set.
    n_fixed: int = 0
    # Rows of M zeroed by the d1 > d2 rule in the last TPS iteration (modified TPS-RPM only).
    n_occluded: int = 0
    # Wall time of the registration, milliseconds.
    elapsed_ms: float = 0.0
    # A household object target (systems/object_pose.py): the estimated pose of its mesh
    # frame O in W (4x4), and the fraction of the region's points the posed model explains.
    X_WO: np.ndarray | None = None
    fitness: float = 0.0
