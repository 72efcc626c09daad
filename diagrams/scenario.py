"""Scenario: the description of one pile-retrieval world, loaded from YAML.

A scenario file (models/scenarios/*.yaml) names the bags of the pile, the target, the camera,
where the target must be placed and where removed bags go. It is loaded in two steps:
first the raw YAML is checked field by field against the dataclasses below (so that a misspelt
field or a wrong type gets one line naming the file and the field), then Drake's
`yaml_load_typed` builds the dataclasses.

Frames: W is the world, origin at the iiwa base, x forward, z up, the table top is z = 0.
"""


import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_typed

from models.bags import IN_PLANE_LIMIT_DEG

# The area of the table where piles are built (world frame, metres).
PILE_X = (0.40, 0.80)
PILE_Y = (-0.25, 0.25)
# Positions the arm may be asked to place or drop at: radial distance of the point from the
# shoulder axis (z = 0.36 m above the base) and height limits. The iiwa14 reaches 0.82 m from
# the shoulder; a top-down grasp needs the wrist and gripper (about 0.25 m) above the point.
REACH_SHOULDER_Z = 0.36
REACH_MAX = 0.80
REACH_MIN_XY = 0.25
REACH_Z = (0.0, 0.40)
BAG_MODELS = ("lumped", "fem")
# Largest in-plane rest bend per hinge of a lumped bag: its in-plane hinge travel.
MAX_BEND_DEG = IN_PLANE_LIMIT_DEG


def in_pile_area(p_W, margin: float = 0.0) -> bool:
    """Whether the xy of p_W lies in the pile area, grown by `margin` on every side (m)."""
    return bool(PILE_X[0] - margin <= p_W[0] <= PILE_X[1] + margin
                and PILE_Y[0] - margin <= p_W[1] <= PILE_Y[1] + margin)


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file and the field."""


@dataclass
class CameraConfig:
    # Position of the camera C in the world W, metres (p_WC).
    position: list[float] = field(default_factory=lambda: [0.60, 0.0, 0.95])
    # Point in W the optical axis passes through.
    look_at: list[float] = field(default_factory=lambda: [0.60, 0.0, 0.0])
    # Image size in pixels.
    width: int = 640
    height: int = 480
    # Vertical field of view in degrees.
    fov_y_deg: float = 45.0
    # Depth range the sensor reports, metres; outside it the depth image holds 0 / inf.
    depth_range: list[float] = field(default_factory=lambda: [0.10, 3.0])


@dataclass
class Perturbation:
    # Standard deviation of a per-trial offset of each bag's xy position, metres.
    xy_std: float = 0.0
    # Standard deviation of a per-trial rotation of each bag about z, degrees.
    yaw_std_deg: float = 0.0


@dataclass
class BagSpec:
    # Unique name; the target refers to it. Several bags may share a color.
    name: str = ""
    # Solid RGB color in [0, 1], used both for rendering and by perception.
    color: list[float] = field(default_factory=lambda: [0.5, 0.5, 0.5])
    # Length (x), width (y) and thickness (z) of the bag in its own frame, metres.
    size: list[float] = field(default_factory=lambda: [0.16, 0.11, 0.04])
    # Total mass, kg.
    mass: float = 0.15
    # Initial position of the bag's centre in W, metres, before settling.
    xyz: list[float] = field(default_factory=lambda: [0.6, 0.0, 0.025])
    # Initial roll, pitch, yaw of the bag in W, degrees.
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # In-plane bend at rest between consecutive cells, degrees (lumped bags only): the kidney
    # shape handling leaves a bean bag in; > 0 curls the ends towards the bag's +y. 0 keeps the
    # bag straight and bending only about its width; nonzero adds in-plane hinges.
    bend_deg: float = 0.0


@dataclass
class Scenario:
    # Short name used in logs and result tables.
    name: str = ""
    # How bags are simulated: "lumped" (rigid cells on compliant hinges) or "fem" (FEM deformable).
    bag_model: str = "lumped"
    # Base seed; trial k of an evaluation adds k.
    seed: int = 0
    # The overhead RGB-D camera.
    camera: CameraConfig = field(default_factory=CameraConfig)
    # Name of the bag to retrieve.
    target: str = ""
    # Optional task name for the task-oriented grasp metric.
    task: typing.Optional[str] = None
    # Where the retrieved target is placed (its centre, W, metres).
    place: list[float] = field(default_factory=lambda: [0.30, -0.45, 0.05])
    # Where removed bags are dropped (above the drop bin, W, metres).
    drop: list[float] = field(default_factory=lambda: [0.30, 0.45, 0.05])
    # Per-trial deviation of the start.
    perturbation: Perturbation = field(default_factory=Perturbation)
    # The pile, bottom layers first.
    bags: list[BagSpec] = field(default_factory=list)

    def bag(self, name: str) -> BagSpec:
        for b in self.bags:
            if b.name == name:
                return b
        raise KeyError(name)

    @property
    def target_bag(self) -> BagSpec:
        return self.bag(self.target)


# ---------------------------------------------------------------------------------------------
# Raw YAML checks: one clear line per problem, naming the field path.


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is list:
        return f"list of {_type_name(typing.get_args(tp)[0])}"
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return f"{_type_name(args[0])} or null"
    if dataclasses.is_dataclass(tp):
        return "mapping"
    return {float: "number", int: "integer", str: "string", bool: "boolean"}.get(tp, str(tp))


def _article(noun: str) -> str:
    return ("an " if noun[0] in "aeiou" else "a ") + noun


def _check_raw(value, tp, where: str) -> None:
    """Checks a raw YAML value against a dataclass field type; raises ScenarioError."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return
        _check_raw(value, args[0], where)
        return
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"field '{where}' must be a mapping, got {value!r}")
        hints = typing.get_type_hints(tp)
        names = [f.name for f in dataclasses.fields(tp)]
        for key, sub in value.items():
            if key not in names:
                prefix = f"{where}." if where else ""
                raise ScenarioError(
                    f"unknown field '{prefix}{key}'; allowed fields: {', '.join(names)}")
            _check_raw(sub, hints[key], f"{where}.{key}" if where else key)
        return
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(f"field '{where}' must be {_article(_type_name(tp))}, got {value!r}")
        for i, item in enumerate(value):
            _check_raw(item, item_tp, f"{where}[{i}]")
        return
    ok = {
        float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        int: lambda v: isinstance(v, int) and not isinstance(v, bool),
        str: lambda v: isinstance(v, str),
        bool: lambda v: isinstance(v, bool),
    }[tp](value)
    if not ok:
        raise ScenarioError(f"field '{where}' must be {_article(_type_name(tp))}, got {value!r}")


def _promote_ints(value, tp):
    """yaml_load_typed does not promote 1 to 1.0 in every position; do it here."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _promote_ints(value, args[0])
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        return {k: _promote_ints(v, hints[k]) for k, v in value.items()}
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        return [_promote_ints(v, item_tp) for v in value]
    if tp is float:
        return float(value)
    return value


def _reach_ok(p) -> bool:
    r_xy = math.hypot(p[0], p[1])
    r = math.hypot(r_xy, p[2] - REACH_SHOULDER_Z)
    return r <= REACH_MAX and r_xy >= REACH_MIN_XY and REACH_Z[0] <= p[2] <= REACH_Z[1]


def validate_scenario(s: Scenario) -> None:
    """Checks meaning (not syntax); raises ScenarioError naming the field."""
    if s.bag_model not in BAG_MODELS:
        raise ScenarioError(
            f"field 'bag_model' is {s.bag_model!r}; allowed values: {', '.join(BAG_MODELS)}")
    if not s.bags:
        raise ScenarioError("field 'bags' is empty; a scenario needs at least one bag")

    def vec(values, n, where):
        if len(values) != n:
            raise ScenarioError(f"field '{where}' must have {n} numbers, got {len(values)}")
        if not all(np.isfinite(values)):
            raise ScenarioError(f"field '{where}' must be finite, got {values}")

    cam = s.camera
    vec(cam.position, 3, "camera.position")
    vec(cam.look_at, 3, "camera.look_at")
    vec(cam.depth_range, 2, "camera.depth_range")
    if cam.width <= 0 or cam.height <= 0:
        raise ScenarioError(
            f"fields 'camera.width' and 'camera.height' must be positive, got "
            f"{cam.width} x {cam.height}")
    if not 1.0 < cam.fov_y_deg < 170.0:
        raise ScenarioError(
            f"field 'camera.fov_y_deg' must lie in (1, 170) degrees, got {cam.fov_y_deg}")
    if np.linalg.norm(np.subtract(cam.look_at, cam.position)) < 1e-6:
        raise ScenarioError("fields 'camera.position' and 'camera.look_at' coincide")
    if s.perturbation.xy_std < 0 or s.perturbation.yaw_std_deg < 0:
        raise ScenarioError("fields 'perturbation.xy_std' and 'perturbation.yaw_std_deg' "
                            "must be >= 0")

    seen = set()
    for i, b in enumerate(s.bags):
        where = f"bags[{i}]"
        if not b.name:
            raise ScenarioError(f"field '{where}.name' is missing or empty")
        if b.name in seen:
            raise ScenarioError(f"field '{where}.name': duplicate bag name {b.name!r}")
        seen.add(b.name)
        vec(b.color, 3, f"{where}.color")
        if not all(0.0 <= c <= 1.0 for c in b.color):
            raise ScenarioError(f"field '{where}.color' must lie in [0, 1], got {b.color}")
        vec(b.size, 3, f"{where}.size")
        if min(b.size) <= 0:
            raise ScenarioError(f"field '{where}.size' must be positive, got {b.size}")
        if not b.mass > 0:
            raise ScenarioError(f"field '{where}.mass' must be positive, got {b.mass}")
        vec(b.xyz, 3, f"{where}.xyz")
        vec(b.rpy_deg, 3, f"{where}.rpy_deg")
        if not (np.isfinite(b.bend_deg) and abs(b.bend_deg) <= MAX_BEND_DEG):
            raise ScenarioError(f"field '{where}.bend_deg' must lie in [-{MAX_BEND_DEG}, "
                                f"{MAX_BEND_DEG}] degrees, got {b.bend_deg}")
        if b.bend_deg != 0.0 and s.bag_model != "lumped":
            raise ScenarioError(f"field '{where}.bend_deg' is {b.bend_deg}, but only lumped "
                                f"bags bend in plane (bag_model is {s.bag_model!r})")
        x, y, z = b.xyz
        if not (PILE_X[0] <= x <= PILE_X[1] and PILE_Y[0] <= y <= PILE_Y[1]):
            raise ScenarioError(
                f"field '{where}.xyz': bag {b.name!r} centre ({x}, {y}) lies outside the pile "
                f"area x in [{PILE_X[0]}, {PILE_X[1]}], y in [{PILE_Y[0]}, {PILE_Y[1]}]")
        if z < 0:
            raise ScenarioError(f"field '{where}.xyz': z = {z} is below the table top (z = 0)")
    names = [b.name for b in s.bags]
    if s.target not in names:
        raise ScenarioError(
            f"field 'target' is {s.target!r}, which names no bag; bags: {', '.join(names)}")
    for key in ("place", "drop"):
        p = getattr(s, key)
        vec(p, 3, key)
        if not _reach_ok(p):
            raise ScenarioError(
                f"field '{key}' {p} is out of the arm's reach (horizontal distance from the "
                f"base >= {REACH_MIN_XY} m, distance from the shoulder <= {REACH_MAX} m, "
                f"z in [{REACH_Z[0]}, {REACH_Z[1]}])")


def load_scenario_text(text: str, filename: str = "<string>") -> Scenario:
    """Parses and validates a scenario; errors are ScenarioError('<filename>: ...')."""
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ScenarioError(f"{filename}: not valid YAML: {e}".replace("\n", " ")) from None
    if raw is None:
        raw = {}
    try:
        _check_raw(raw, Scenario, "")
        data = yaml.safe_dump(_promote_ints(raw, Scenario), sort_keys=False)
        scenario = yaml_load_typed(schema=Scenario, data=data,
                                   allow_schema_with_no_yaml=True)
        validate_scenario(scenario)
    except ScenarioError as e:
        raise ScenarioError(f"{filename}: {e}") from None
    except RuntimeError as e:  # yaml_load_typed's own complaint, should the checks miss one
        raise ScenarioError(f"{filename}: {str(e).splitlines()[0]}") from None
    return scenario


def load_scenario(path: "str | Path") -> Scenario:
    """Loads models/scenarios/*.yaml (or any path) into a validated Scenario."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read the scenario file ({e.strerror})") from None
    return load_scenario_text(text, str(path))


def perturbed(s: Scenario, trial: int) -> Scenario:
    """The scenario with trial k's start deviation: every bag's xy and yaw get Gaussian offsets
    drawn from a generator seeded with s.seed + trial; the result's seed is s.seed + trial."""
    out = dataclasses.replace(s, seed=s.seed + trial,
                              bags=[dataclasses.replace(b) for b in s.bags])
    rng = np.random.default_rng(s.seed + trial)
    for b in out.bags:
        dx, dy = rng.normal(0.0, s.perturbation.xy_std, size=2)
        dyaw = rng.normal(0.0, s.perturbation.yaw_std_deg)
        b.xyz = [b.xyz[0] + float(dx), b.xyz[1] + float(dy), b.xyz[2]]
        b.rpy_deg = [b.rpy_deg[0], b.rpy_deg[1], b.rpy_deg[2] + float(dyaw)]
    return out


SCENARIO_DIR = Path(__file__).resolve().parent.parent / "models" / "scenarios"
