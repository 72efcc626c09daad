"""Whether the arm's links stand clear of what the camera sees: capsules against point columns.

A camera above knows of a surface it sees only its top; whatever lies under a seen point may be
solid (2.5-D), so each seen point of an obstacle stands for its column, from the table top
(z = 0) up to the point. A capsule (an axis segment a-b and a radius, the arm's links as
robot.iiwa_link_shapes gives them) meets a column when some point of the capsule lies above the
column's foot and no higher than its top.

The capsule is taken as spheres along its axis, no further apart than half its radius (the
radius a sphere covers between two neighbours is then within 3 % of the capsule's); a sphere
of radius R centred at c meets the column at horizontal distance d <= R when its lowest point
over the column, c_z - sqrt(R^2 - d^2), is no higher than the column's top.
"""

import numpy as np
from scipy.spatial import cKDTree


class SeenColumns:
    """The columns of seen obstacle points (N, 3) in W, indexed in the table plane."""

    def __init__(self, points_W: np.ndarray):
        self.points = np.asarray(points_W, float).reshape(-1, 3)
        self._tree = cKDTree(self.points[:, :2]) if len(self.points) else None

    def __len__(self) -> int:
        return len(self.points)

    def met_by_capsules(self, ends: np.ndarray, radii: np.ndarray, margin: float = 0.0) -> int:
        """How many columns the capsules (axis ends (n, 2, 3), radii (n,)), grown by margin,
        meet."""
        if self._tree is None or not len(radii):
            return 0
        ends = np.asarray(ends, float).reshape(-1, 2, 3)
        radii = np.asarray(radii, float).reshape(-1) + margin
        met = np.zeros(len(self.points), bool)
        for (a, b), R in zip(ends, radii):
            if R <= 0.0:
                continue
            n = max(2, int(np.ceil(np.linalg.norm(b - a) / (0.5 * R))) + 1)
            centres = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
            for c, idx in zip(centres, self._tree.query_ball_point(centres[:, :2], R)):
                if not idx:
                    continue
                idx = np.asarray(idx)
                p = self.points[idx]
                d2 = np.sum((p[:, :2] - c[:2]) ** 2, axis=1)
                lowest = c[2] - np.sqrt(np.maximum(R * R - d2, 0.0))
                met[idx[(lowest <= p[:, 2]) & (c[2] + R >= 0.0)]] = True
        return int(met.sum())
