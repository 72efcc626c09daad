"""Target-shape estimation: ICP and the occlusion-aware TPS-RPM of Algorithm 3 (paper 000,
Section IV-C).

Frames: W world; the template T is expressed in W after its initial placement.
"""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


@dataclass
class TargetEstimate:
    """T_e: the estimated full shape of the target."""
    # (N, 3) points of T_e in W (its top surface / outline).
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # Footprint on systems.table_grid.TableGrid (bool image, grid.shape), or None.
    footprint: Optional[np.ndarray] = None
    # Which method produced it: "icp", "tps_rpm", "modified_tps_rpm", or "none" (no estimate).
    method: str = "none"
    # Why there is no estimate, or notes on the fit.
    message: str = ""
