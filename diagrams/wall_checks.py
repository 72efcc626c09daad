"""Wall checks: what a scenario's walls (diagrams/scenario.py WallSpec) mean, checked at load.

Each wall is a box welded to the table: it must stand on the table (its lowest corner within
SPAWN_OVERLAP_TOLERANCE of z = 0) inside the table top, lie at the pile area's edge (its centre
outside the pile area, within PILE_MARGIN of it, covering at most MAX_PILE_COVER of it), reach
into no bag's spawn box deeper than SPAWN_OVERLAP_TOLERANCE, and have a color perception takes
for no bag (at least perception.color_max_dist from every color of the palette).
`check_walls` raises ScenarioError naming the field.

Frames: W is the world, origin at the iiwa base, x forward, z up, the table top is z = 0.
"""

import numpy as np

from pile_retrieval.diagrams import scenario_geometry as geom
from pile_retrieval.diagrams.scenario import Scenario, ScenarioError, WallSpec
from pile_retrieval.diagrams.scenario_geometry import SPAWN_OVERLAP_TOLERANCE
from pile_retrieval.models.world import (
    PILE_MARGIN,
    TABLE_CENTER_XY,
    TABLE_SIZE,
    in_pile_area,
    pile_area_text,
)

# A wall covers at most this fraction of the pile area (its grid a little above the table).
MAX_PILE_COVER = 0.10
# Height above the table of the pile-area grid the wall's cover and distance are measured on, m.
GRID_HEIGHT = 0.01
# Bounds of a wall's edge lengths, m.
MIN_WALL_SIZE, MAX_WALL_SIZE = 0.005, 1.5


def check_walls(s: Scenario) -> None:
    """Raises ScenarioError for the first wall of `s` that breaks a rule of the module
    docstring."""
    for k, w in enumerate(s.walls):
        where = f"walls[{k}]"
        _check_fields(w, where)
        c, R, h = geom.box_frames([w.size], [w.xyz], [w.rpy_deg])
        _check_on_table(c, R, h, where)
        _check_pile_edge(w, c[0], R[0], h[0], where)
        _check_bags(s, c, R, h, where)
        _check_color(s, w, where)


def _check_fields(w: WallSpec, where: str) -> None:
    for name, n in (("size", 3), ("xyz", 3), ("rpy_deg", 3), ("color", 3)):
        v = getattr(w, name)
        if len(v) != n or not all(np.isfinite(v)):
            raise ScenarioError(f"field '{where}.{name}' must be {n} finite numbers, got {v}")
    if not MIN_WALL_SIZE <= min(w.size) <= max(w.size) <= MAX_WALL_SIZE:
        raise ScenarioError(
            f"field '{where}.size' must lie in [{MIN_WALL_SIZE}, {MAX_WALL_SIZE}] m, got {w.size}"
        )
    if not all(0.0 <= x <= 1.0 for x in w.color):
        raise ScenarioError(f"field '{where}.color' must lie in [0, 1], got {w.color}")


def box_corners(c, R, h) -> np.ndarray:
    """(8, 3) the corners in W of the box (centre (3,), R_WB (3, 3), half sizes (3,))."""
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    return c + (signs * h) @ R.T


def _check_on_table(c, R, h, where: str) -> None:
    """Stands on the table (lowest corner within the tolerance of z = 0), inside its top."""
    tol = SPAWN_OVERLAP_TOLERANCE
    low = float(geom.lowest_z(c, R, h)[0])
    if abs(low) > tol:
        raise ScenarioError(
            f"field '{where}.xyz': the wall's lowest corner is at z = {low:.3f} m; it must stand "
            f"on the table (within {tol * 1e3:.0f} mm of z = 0)"
        )
    xy = box_corners(c[0], R[0], h[0])[:, :2]
    lo = np.subtract(TABLE_CENTER_XY, 0.5 * np.asarray(TABLE_SIZE[:2]))
    hi = np.add(TABLE_CENTER_XY, 0.5 * np.asarray(TABLE_SIZE[:2]))
    if np.any(xy < lo) or np.any(xy > hi):
        raise ScenarioError(
            f"field '{where}.xyz': the wall reaches off the table top (x in [{lo[0]:.2f}, "
            f"{hi[0]:.2f}] m, y in [{lo[1]:.2f}, {hi[1]:.2f}] m)"
        )


def _check_pile_edge(w: WallSpec, c, R, h, where: str) -> None:
    """Its centre outside the pile area, within PILE_MARGIN of it, covering at most
    MAX_PILE_COVER of it."""
    if in_pile_area(w.xyz):
        raise ScenarioError(
            f"field '{where}.xyz': the wall's centre ({w.xyz[0]}, {w.xyz[1]}) lies in the pile "
            f"area ({pile_area_text()}); allowed: at its edge, the centre outside it"
        )
    grid = geom.pile_grid() + [0.0, 0.0, GRID_HEIGHT]
    d = geom.box_distance(grid, c, R, h)
    cover = float(np.mean(d == 0.0))
    if cover > MAX_PILE_COVER:
        raise ScenarioError(
            f"field '{where}.xyz': the wall stands on {cover:.0%} of the pile area "
            f"({pile_area_text()}); allowed: at most {MAX_PILE_COVER:.0%}, at its edge"
        )
    if d.min() > PILE_MARGIN:
        raise ScenarioError(
            f"field '{where}.xyz': the wall is {d.min():.2f} m from the pile area "
            f"({pile_area_text()}); allowed: at its edge, within {PILE_MARGIN} m"
        )


def _check_bags(s: Scenario, c, R, h, where: str) -> None:
    """Reaches into no bag's spawn box deeper than the tolerance."""
    bc, bR, bh = geom.box_frames(
        [b.size for b in s.bags], [b.xyz for b in s.bags], [b.rpy_deg for b in s.bags]
    )
    i, j, depth = geom.box_penetration(
        np.concatenate([c, bc]), np.concatenate([R, bR]), np.concatenate([h, bh])
    )
    mine = i == 0
    for k, d in zip(j[mine] - 1, depth[mine]):
        if d > SPAWN_OVERLAP_TOLERANCE:
            raise ScenarioError(
                f"fields '{where}.xyz' and 'bags[{k}].xyz': the wall and bag "
                f"{s.bags[k].name!r} spawn {d * 1e3:.0f} mm inside each other; allowed: at most "
                f"{SPAWN_OVERLAP_TOLERANCE * 1e3:.0f} mm: move the bag off the wall"
            )


def _check_color(s: Scenario, w: WallSpec, where: str) -> None:
    """At least perception.color_max_dist from every color of the robot's palette."""
    from pile_retrieval.diagrams.perception_config import config_from_scenario
    from pile_retrieval.systems.color_matching import color_distance

    cfg = config_from_scenario(s)
    if not cfg.colors:
        return
    palette = [c.rgb for c in cfg.colors]
    d = color_distance(np.asarray(w.color), palette, cfg.color_brightness_weight)
    k = int(np.argmin(d[0]))
    if d[0, k] < cfg.color_max_dist:
        raise ScenarioError(
            f"field '{where}.color': the wall's color {list(w.color)} is {d[0, k]:.2f} from the "
            f"palette's {cfg.colors[k].name!r} {list(cfg.colors[k].rgb)} (perception."
            f"color_max_dist {cfg.color_max_dist}): the robot would take it for a bag; "
            f"give it another color (the default grey {list(WallSpec().color)})"
        )
