"""The fixed world: table, drop bin, place marker, a scenario's walls, and the render labels of
everything.

Frames: W world (origin at the iiwa base, x forward, z up); the table top is the plane z = 0.
All bodies here are welded to the world (registered on the world body).
"""

import math

import numpy as np
from pydrake.geometry import (
    Box,
    Cylinder,
    GeometryInstance,
    IllustrationProperties,
    PerceptionProperties,
    ProximityProperties,
    RenderLabel,
    Rgba,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant

from pile_retrieval.models.robot import TOP_DOWN_REACH

# Render labels (camera.label_image). Bag i of the scenario gets BAG_LABEL_BASE + i; all other
# geometry has a label below BAG_LABEL_BASE.
TABLE_LABEL = 1
ROBOT_LABEL = 2
BIN_LABEL = 3
WALL_LABEL = 4
BAG_LABEL_BASE = 100
MAX_BAGS = 1000

# The pile area, where piles are built (W, metres): in front of the robot, within
# PILE_HALF_WIDTH of the x axis, and within the arm's top-down reach (robot.TOP_DOWN_REACH:
# PILE_R from the base's axis), so that every bag in it can be grasped from above. Scenario
# bags start over it, and a bag counts as in the pile while its centre lies within PILE_MARGIN
# of it. PILE_X and PILE_Y bound it.
PILE_R = TOP_DOWN_REACH
PILE_HALF_WIDTH = 0.25
PILE_X = (math.sqrt(PILE_R[0] ** 2 - PILE_HALF_WIDTH**2), PILE_R[1])
PILE_Y = (-PILE_HALF_WIDTH, PILE_HALF_WIDTH)
PILE_MARGIN = 0.06


def in_pile_area(p_W, margin: float = 0.0) -> bool:
    """Whether the xy of p_W lies in the pile area, grown by `margin` on every side (m)."""
    r = math.hypot(p_W[0], p_W[1])
    return bool(
        p_W[0] > 0
        and PILE_R[0] - margin <= r <= PILE_R[1] + margin
        and abs(p_W[1]) <= PILE_HALF_WIDTH + margin
    )


def pile_area_text() -> str:
    return (
        f"{PILE_R[0]}-{PILE_R[1]} m from the robot's base axis, |y| <= {PILE_HALF_WIDTH} m, x > 0"
    )


# Table: a box welded to the world, top at z = 0; it spans the robot base, the pile area
# (x in [0.4, 0.8], y in [-0.25, 0.25]), the place spot and the drop bin.
TABLE_SIZE = (1.5, 1.5, 0.05)
TABLE_CENTER_XY = (0.35, 0.0)
TABLE_COLOR = (0.62, 0.62, 0.60, 1.0)
TABLE_FRICTION = 0.6
# Contact stiffness (N/m) of the rigid world geometry (table, bin).
RIGID_STIFFNESS = 1.0e5
RIGID_DISSIPATION = 5.0  # Hunt-Crossley, s/m

# Drop bin: an open box on the table centred below scenario.drop.
BIN_INNER = (0.28, 0.28)
BIN_WALL_HEIGHT = 0.04
BIN_WALL_THICKNESS = 0.01
BIN_COLOR = (0.35, 0.25, 0.15, 1.0)

# Walls (a scenario's `walls`): static boxes standing on the table at the pile area's edge; the
# default color, a grey darker than the table's that no bag color is near; their friction is
# the table's.
WALL_COLOR = (0.45, 0.45, 0.45)

# Place marker: thin disc, visual only (no collision).
PLACE_MARKER_RADIUS = 0.06
PLACE_MARKER_COLOR = (0.95, 0.95, 0.95, 1.0)


def proximity(
    friction: float, stiffness: float, dissipation: float, relaxation_time: float = 0.01
) -> ProximityProperties:
    """Point-contact properties (friction, stiffness N/m, Hunt-Crossley dissipation s/m)."""
    props = ProximityProperties()
    props.AddProperty("material", "coulomb_friction", CoulombFriction(friction, friction))
    props.AddProperty("material", "point_contact_stiffness", float(stiffness))
    props.AddProperty("material", "hunt_crossley_dissipation", float(dissipation))
    props.AddProperty("material", "relaxation_time", float(relaxation_time))
    return props


def visual_instances(X_BG: RigidTransform, shape, name: str, rgba, label: int):
    """A GeometryInstance with illustration and perception roles (color + render label)."""
    inst = GeometryInstance(X_BG, shape, name)
    color = Rgba(*rgba)
    ill = IllustrationProperties()
    ill.AddProperty("phong", "diffuse", color)
    per = PerceptionProperties()
    per.AddProperty("phong", "diffuse", color)
    per.AddProperty("label", "id", RenderLabel(int(label)))
    inst.set_illustration_properties(ill)
    inst.set_perception_properties(per)
    return inst


def _add_fixed_box(
    plant: MultibodyPlant,
    name: str,
    size,
    p_W,
    rgba,
    label: int,
    friction: float,
    rpy_deg=(0.0, 0.0, 0.0),
) -> None:
    X_W = RigidTransform(RollPitchYaw(np.radians(rpy_deg)), np.asarray(p_W, dtype=float))
    world = plant.world_body()
    box = Box(*size)
    plant.RegisterVisualGeometry(world, visual_instances(X_W, box, name, rgba, label))
    plant.RegisterCollisionGeometry(
        world, X_W, box, name, proximity(friction, RIGID_STIFFNESS, RIGID_DISSIPATION)
    )


def add_table(plant: MultibodyPlant, friction: float = TABLE_FRICTION) -> None:
    sx, sy, sz = TABLE_SIZE
    _add_fixed_box(
        plant,
        "table",
        TABLE_SIZE,
        (TABLE_CENTER_XY[0], TABLE_CENTER_XY[1], -sz / 2),
        TABLE_COLOR,
        TABLE_LABEL,
        friction,
    )


def add_drop_bin(plant: MultibodyPlant, drop_xyz, friction: float = TABLE_FRICTION) -> None:
    """Four low walls around (drop_x, drop_y) on the table."""
    cx, cy = float(drop_xyz[0]), float(drop_xyz[1])
    ix, iy = BIN_INNER
    t, h = BIN_WALL_THICKNESS, BIN_WALL_HEIGHT
    walls = {
        "bin_wall_px": ((t, iy + 2 * t, h), (cx + ix / 2 + t / 2, cy)),
        "bin_wall_nx": ((t, iy + 2 * t, h), (cx - ix / 2 - t / 2, cy)),
        "bin_wall_py": ((ix, t, h), (cx, cy + iy / 2 + t / 2)),
        "bin_wall_ny": ((ix, t, h), (cx, cy - iy / 2 - t / 2)),
    }
    for name, (size, (x, y)) in walls.items():
        _add_fixed_box(plant, name, size, (x, y, h / 2), BIN_COLOR, BIN_LABEL, friction)


def add_place_marker(plant: MultibodyPlant, place_xyz) -> None:
    """A thin white disc on the table under scenario.place (visual only)."""
    p_WM = [float(place_xyz[0]), float(place_xyz[1]), 0.0005]
    X_W = RigidTransform(p_WM)  # type: ignore[call-overload]
    plant.RegisterVisualGeometry(
        plant.world_body(),
        visual_instances(
            X_W,
            Cylinder(PLACE_MARKER_RADIUS, 0.001),
            "place_marker",
            PLACE_MARKER_COLOR,
            TABLE_LABEL,
        ),
    )


def add_walls(plant: MultibodyPlant, walls, friction: float = TABLE_FRICTION) -> None:
    """Each wall (a diagrams.scenario.WallSpec: size, xyz, rpy_deg, color) as a box welded to
    the world, "wall_<k>", with collision, illustration and perception (WALL_LABEL)."""
    for k, w in enumerate(walls):
        rgba = (*w.color, 1.0)
        _add_fixed_box(plant, f"wall_{k}", w.size, w.xyz, rgba, WALL_LABEL, friction, w.rpy_deg)


def add_world(plant: MultibodyPlant, scenario, friction: float = TABLE_FRICTION) -> None:
    """Table, drop bin at scenario.drop, place marker at scenario.place, scenario.walls; the
    table, bin and walls with Coulomb friction `friction`."""
    add_table(plant, friction)
    add_drop_bin(plant, scenario.drop, friction)
    add_place_marker(plant, scenario.place)
    add_walls(plant, scenario.walls, friction)
