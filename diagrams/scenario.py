"""Scenario: everything one pile-retrieval run needs, loaded from one YAML file.

A scenario file (models/scenarios/*.yaml) names the bags of the pile, the target, the camera,
where the target must be placed and where removed bags go, and, optionally, the configuration
of every system of the run (station, perception, registration, planner, pick and place,
supervisor); fields left out keep the defaults below. One file plus `--set field=value`
overrides reproduces a run; every episode writes its resolved scenario back out
(diagrams/recording.py).

It is loaded in three steps: the raw YAML is checked field by field against the dataclasses
below (a misspelt field or a wrong type gets one line naming the file and the field), Drake's
`yaml_load_typed` builds the dataclasses, and `validate_scenario` checks their meaning,
including each system config's own check (systems/checks.py).

Frames: W is the world, origin at the iiwa base, x forward, z up, the table top is z = 0.
"""

import copy
import dataclasses
import logging
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_typed

from diagrams.station import StationConfig, check_station_config
from diagrams.task_metric import TaskMetricSpec, check_task_metric_spec
from models.bags import IN_PLANE_LIMIT_DEG
from models.world import in_pile_area, pile_area_text
from systems.checks import ConfigError
from systems.perception import SegmenterConfig, check_segmenter_config
from systems.pick_and_place import PickAndPlaceParams, check_pick_and_place_params
from systems.planner import PlannerConfig, check_planner_config
from systems.registration import RegistrationConfig, check_registration_config
from systems.supervisor import SupervisorParams, check_supervisor_params

# Positions the arm may be asked to place or drop at: radial distance of the point from the
# shoulder axis (z = 0.36 m above the base) and height limits. The iiwa14 reaches 0.82 m from
# the shoulder; a top-down grasp needs the wrist and gripper (about 0.25 m) above the point.
REACH_SHOULDER_Z = 0.36
REACH_MAX = 0.80
REACH_MIN_XY = 0.25
REACH_Z = (0.0, 0.40)
BAG_MODELS = ("lumped", "fem")
# Planner names (PlannerSpec.name). The perception planners read only the camera ("nbo-task":
# NBO with the task-oriented grasp metric, for an object target with a task); "oracle" and
# "scripted" read the simulator's truth (truth/).
PLANNER_NAMES = ("nbo", "nbo-task", "baseline", "oracle", "scripted")
# Largest in-plane rest bend per hinge of a lumped bag: its in-plane hinge travel.
MAX_BEND_DEG = IN_PLANE_LIMIT_DEG
# SegmenterConfig fields that the episode fills from the scenario's camera and target.
DERIVED_PERCEPTION_FIELDS = {"width": "camera.width", "height": "camera.height",
                             "fov_y_deg": "camera.fov_y_deg", "depth_range": "camera.depth_range",
                             "target_color": "target"}
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "models" / "scenarios"
LOG = logging.getLogger(__name__)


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
    size: list[float] = field(default_factory=lambda: [0.14, 0.085, 0.04])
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
class ObjectPlacement:
    # The object's spec file (models/household.py: mesh, mass, color, tasks), relative to the
    # scenario file; resolved to an absolute path on load.
    spec: str = ""
    # Unique name among the bags and objects (the target may name it); "" takes the spec's.
    name: str = ""
    # Position of the object's mesh frame O in W before settling, metres; z = 0 puts O on the
    # table top (where the shipped meshes have their base). It settles under physics.
    xyz: list[float] = field(default_factory=lambda: [0.6, 0.0, 0.0])
    # Initial roll, pitch, yaw of O in W, degrees.
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # A saved demonstration set for the scenario's task (an .npz of diagrams/demo_scene.py),
    # relative to the scenario file; "" records them on first use and caches them.
    demonstrations: str = ""


@dataclass
class PlannerSpec:
    # Which planner chooses what to pick: "nbo" (Next Best Option, paper 000 Alg. 1),
    # "baseline" (Alg. 6), "oracle" (fewest removals, from the simulator's truth) or "scripted"
    # (removes `remove` in order, then takes the target; from the simulator's truth).
    name: str = "nbo"
    # Parameters of the perception planners and the oracle (grasp filters, caps, *BBox cost).
    config: PlannerConfig = field(default_factory=PlannerConfig)
    # Scripted planner: bags to take off the pile, in order, before the target. Empty: the bags
    # covering the target (and those covering them), top first, found again at each decision.
    remove: list[str] = field(default_factory=list)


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
    # The task the target is retrieved for (an object target only): one of the tasks of its
    # spec ("pour", "handover", ...); the grasp metric rates grasps for it. null: any grasp.
    task: typing.Optional[str] = None
    # Where the retrieved target is placed: its centre once it rests there (W, metres); a bag
    # 4 cm thick rests with its centre 2 cm above the table. The target is let go
    # supervisor.place_release_height above it.
    place: list[float] = field(default_factory=lambda: [0.30, -0.45, 0.02])
    # Where removed bags are dropped (above the drop bin, W, metres).
    drop: list[float] = field(default_factory=lambda: [0.30, 0.45, 0.05])
    # Per-trial deviation of the start.
    perturbation: Perturbation = field(default_factory=Perturbation)
    # The pile, bottom layers first.
    bags: list[BagSpec] = field(default_factory=list)
    # Rigid household objects in the pile (models/household.py specs); the target may be one.
    objects: list[ObjectPlacement] = field(default_factory=list)
    # The simulated world: time step, bag models, the robot's gains and gripper.
    station: StationConfig = field(default_factory=StationConfig)
    # RGB2D segmentation and TOPADJACENTREGION. Its colors default to the bags' colors (the
    # palette the robot knows); its camera fields come from `camera`.
    perception: SegmenterConfig = field(default_factory=SegmenterConfig)
    # Target-shape estimation (Algorithm 3).
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    # Which planner, with its parameters.
    planner: PlannerSpec = field(default_factory=PlannerSpec)
    # The pick-and-place controller.
    pick_and_place: PickAndPlaceParams = field(default_factory=PickAndPlaceParams)
    # The episode's state machine: settling, action budget, retries.
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    # The task-oriented grasp metric (an object target with a task): demonstrator, metric,
    # candidate grasps, suitability, the object's pose estimate.
    grasp_metric: TaskMetricSpec = field(default_factory=TaskMetricSpec)

    def bag(self, name: str) -> BagSpec:
        for b in self.bags:
            if b.name == name:
                return b
        raise KeyError(name)

    @property
    def target_bag(self) -> BagSpec:
        return self.bag(self.target)

    def object(self, name: str) -> ObjectPlacement:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)

    def object_spec(self, name: str):
        """The loaded ObjectSpec (models/household.py) of the object called `name`."""
        return _load_spec(self.object(name).spec)

    def item_color(self, name: str) -> list:
        """RGB of the bag or object called `name`."""
        for b in self.bags:
            if b.name == name:
                return list(b.color)
        return list(self.object_spec(name).color)

    @property
    def target_is_object(self) -> bool:
        return any(o.name == self.target for o in self.objects)

    @property
    def item_names(self) -> list:
        """Every bag's and object's name, bags first."""
        return [b.name for b in self.bags] + [o.name for o in self.objects]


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


_SCALAR_OK = {
    float: lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    int: lambda v: isinstance(v, int) and not isinstance(v, bool),
    str: lambda v: isinstance(v, str),
    bool: lambda v: isinstance(v, bool),
}


def _check_raw(value, tp, where: str) -> None:
    """Checks a raw YAML value against a dataclass field type; raises ScenarioError."""
    origin = typing.get_origin(tp)
    if origin is typing.Union:
        if value is not None:
            _check_raw(value, [a for a in typing.get_args(tp) if a is not type(None)][0], where)
        return
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(f"field '{where or '<top level>'}' must be a mapping, got {value!r}")
        hints = typing.get_type_hints(tp)
        names = [f.name for f in dataclasses.fields(tp)]
        for key, sub in value.items():
            path = f"{where}.{key}" if where else str(key)
            if key not in names:
                raise ScenarioError(f"unknown field '{path}'; allowed fields: {', '.join(names)}")
            _check_raw(sub, hints[key], path)
        return
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(f"field '{where}' must be {_article(_type_name(tp))}, got {value!r}")
        for i, item in enumerate(value):
            _check_raw(item, item_tp, f"{where}[{i}]")
        return
    if not _SCALAR_OK[tp](value):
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


# ---------------------------------------------------------------------------------------------
# --set overrides on the raw YAML (so that they pass the same checks as the file).

_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


def apply_overrides(raw: dict, overrides) -> dict:
    """A copy of the raw scenario mapping with each "dotted.path=value" applied; the value is
    read as YAML ("0.002", "[0.3, 0, 0.05]", "removals"); list items as "bags[2].mass=0.1"."""
    out = copy.deepcopy(raw)
    for item in overrides:
        key, sep, text = str(item).partition("=")
        if not sep or not key.strip():
            raise ScenarioError(f"--set {item!r}: expected FIELD=VALUE, e.g. station.time_step=0.002")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ScenarioError(f"--set {item!r}: the value is not valid YAML") from None
        node, steps = out, key.strip().split(".")
        for k, step in enumerate(steps):
            m = _STEP.fullmatch(step)
            if not m:
                raise ScenarioError(f"--set {item!r}: {step!r} is not a field name")
            name, indices = m.group(1), [int(i) for i in re.findall(r"\d+", m.group(2))]
            last = k == len(steps) - 1 and not indices
            if last:
                node[name] = value
                break
            node = node.setdefault(name, [] if indices else {})
            for n, i in enumerate(indices):
                if not isinstance(node, list) or i >= len(node):
                    raise ScenarioError(f"--set {item!r}: {name} has no item {i}")
                if k == len(steps) - 1 and n == len(indices) - 1:
                    node[i] = value
                else:
                    node = node[i]
            if not isinstance(node, (dict, list)):
                raise ScenarioError(f"--set {item!r}: {name} is not a mapping")
    return out


# ---------------------------------------------------------------------------------------------
# Meaning.


def _vec(values, n, where) -> None:
    if len(values) != n:
        raise ScenarioError(f"field '{where}' must have {n} numbers, got {len(values)}")
    if not all(np.isfinite(values)):
        raise ScenarioError(f"field '{where}' must be finite, got {values}")


def _reach_ok(p) -> bool:
    r_xy = math.hypot(p[0], p[1])
    r = math.hypot(r_xy, p[2] - REACH_SHOULDER_Z)
    return r <= REACH_MAX and r_xy >= REACH_MIN_XY and REACH_Z[0] <= p[2] <= REACH_Z[1]


def _check_camera(cam: CameraConfig) -> None:
    _vec(cam.position, 3, "camera.position")
    _vec(cam.look_at, 3, "camera.look_at")
    _vec(cam.depth_range, 2, "camera.depth_range")
    if cam.width <= 0 or cam.height <= 0:
        raise ScenarioError(f"fields 'camera.width' and 'camera.height' must be positive, got "
                            f"{cam.width} x {cam.height}")
    if not 1.0 < cam.fov_y_deg < 170.0:
        raise ScenarioError(
            f"field 'camera.fov_y_deg' must lie in (1, 170) degrees, got {cam.fov_y_deg}")
    if np.linalg.norm(np.subtract(cam.look_at, cam.position)) < 1e-6:
        raise ScenarioError("fields 'camera.position' and 'camera.look_at' coincide")


def _check_bag(b: BagSpec, where: str, bag_model: str) -> None:
    if not b.name:
        raise ScenarioError(f"field '{where}.name' is missing or empty")
    _vec(b.color, 3, f"{where}.color")
    if not all(0.0 <= c <= 1.0 for c in b.color):
        raise ScenarioError(f"field '{where}.color' must lie in [0, 1], got {b.color}")
    _vec(b.size, 3, f"{where}.size")
    if min(b.size) <= 0:
        raise ScenarioError(f"field '{where}.size' must be positive, got {b.size}")
    if not b.mass > 0:
        raise ScenarioError(f"field '{where}.mass' must be positive, got {b.mass}")
    _vec(b.xyz, 3, f"{where}.xyz")
    _vec(b.rpy_deg, 3, f"{where}.rpy_deg")
    if not (np.isfinite(b.bend_deg) and abs(b.bend_deg) <= MAX_BEND_DEG):
        raise ScenarioError(f"field '{where}.bend_deg' must lie in [-{MAX_BEND_DEG}, "
                            f"{MAX_BEND_DEG}] degrees, got {b.bend_deg}")
    if b.bend_deg != 0.0 and bag_model != "lumped":
        raise ScenarioError(f"field '{where}.bend_deg' is {b.bend_deg}, but only lumped "
                            f"bags bend in plane (bag_model is {bag_model!r})")
    x, y, z = b.xyz
    if not in_pile_area(b.xyz):
        raise ScenarioError(f"field '{where}.xyz': bag {b.name!r} centre ({x}, {y}) lies outside "
                            f"the pile area ({pile_area_text()})")
    if z < 0:
        raise ScenarioError(f"field '{where}.xyz': z = {z} is below the table top (z = 0)")


_SPECS = {}


def _load_spec(path: str):
    """models.household.load_object_spec, once per file (specs are small and never change
    during a run)."""
    from models.household import load_object_spec
    if path not in _SPECS:
        _SPECS[path] = load_object_spec(path)
    return _SPECS[path]


def resolve_object_paths(raw: dict, filename: str) -> dict:
    """The raw mapping with each objects[i].spec and .demonstrations made absolute, relative
    to the scenario file's folder (the working directory for a scenario given as text)."""
    objects = raw.get("objects") if isinstance(raw, dict) else None
    if not isinstance(objects, list):
        return raw
    base = Path(filename).resolve().parent if Path(filename).is_file() else Path.cwd()
    out = dict(raw)
    out["objects"] = []
    for o in objects:
        if isinstance(o, dict):
            o = dict(o)
            for key in ("spec", "demonstrations"):
                if isinstance(o.get(key), str) and o[key]:
                    o[key] = str((base / o[key]).resolve())
        out["objects"].append(o)
    return out


def _check_object(o: ObjectPlacement, where: str, task) -> None:
    """Loads the spec (one line on a bad one) and checks the placement."""
    from models.household import SpecError
    if not o.spec:
        raise ScenarioError(f"field '{where}.spec' is missing or empty")
    try:
        spec = _load_spec(o.spec)
    except SpecError as e:
        raise ScenarioError(f"field '{where}.spec': {e}") from None
    if not o.name:
        o.name = spec.name
    _vec(o.xyz, 3, f"{where}.xyz")
    _vec(o.rpy_deg, 3, f"{where}.rpy_deg")
    if not in_pile_area(o.xyz):
        raise ScenarioError(f"field '{where}.xyz': object {o.name!r} at ({o.xyz[0]}, "
                            f"{o.xyz[1]}) lies outside the pile area ({pile_area_text()})")
    if o.xyz[2] < 0:
        raise ScenarioError(f"field '{where}.xyz': z = {o.xyz[2]} is below the table top "
                            f"(z = 0)")
    if o.demonstrations and not Path(o.demonstrations).is_file():
        raise ScenarioError(f"field '{where}.demonstrations': file {o.demonstrations} not found")


def _check_target_and_task(s: Scenario) -> None:
    bags, objects = [b.name for b in s.bags], [o.name for o in s.objects]
    if s.target not in bags + objects:
        raise ScenarioError(
            f"field 'target' is {s.target!r}, which names no bag or object; bags: "
            f"{', '.join(bags)}" + (f"; objects: {', '.join(objects)}" if objects else ""))
    if s.task is None:
        return
    if s.target not in objects:
        raise ScenarioError(f"field 'task' is {s.task!r}, but the target {s.target!r} is a "
                            f"bag; tasks belong to object targets (objects: "
                            f"{', '.join(objects) or 'none'})")
    spec = s.object_spec(s.target)
    if s.task not in spec.tasks:
        raise ScenarioError(f"field 'task' is {s.task!r}, which the target's spec "
                            f"{s.object(s.target).spec} does not define; allowed values: "
                            f"{', '.join(sorted(spec.tasks))}")


def _check_planner(s: Scenario) -> None:
    names = s.item_names
    if s.planner.name not in PLANNER_NAMES:
        raise ScenarioError(f"field 'planner.name' is {s.planner.name!r}; allowed values: "
                            f"{', '.join(PLANNER_NAMES)}")
    for i, n in enumerate(s.planner.remove):
        where = f"planner.remove[{i}]"
        if n not in names:
            raise ScenarioError(f"field '{where}' is {n!r}, which names no bag or object; "
                                f"allowed: {', '.join(names)}")
        if n == s.target:
            raise ScenarioError(f"field '{where}' is the target {n!r}; it is retrieved last anyway")
        if n in s.planner.remove[:i]:
            raise ScenarioError(f"field '{where}': {n!r} is listed twice")
    if s.planner.name == "nbo-task" and not (s.target_is_object and s.task):
        raise ScenarioError("field 'planner.name' is 'nbo-task', which needs an object target "
                            "with a task (fields 'objects', 'target', 'task')")
    if s.planner.remove and s.planner.name != "scripted":
        raise ScenarioError(f"field 'planner.remove' is only read by the scripted planner "
                            f"(planner.name is {s.planner.name!r})")


def widest_graspable(s: Scenario) -> float:
    """The widest bag the gripper can take, m: its opening less the grasp clearance on both
    sides (the planners' grasp filters look for nothing wider)."""
    return s.station.gripper.max_opening - 2 * s.planner.config.grasp.clearance


def _check_widths(s: Scenario) -> list:
    """Raises for a target wider than the gripper can take; returns a warning per other bag
    that wide (it can never be removed, though it may not need to be)."""
    w = widest_graspable(s)
    why = (f"station.gripper.max_opening {s.station.gripper.max_opening} less 2 x "
           f"planner.config.grasp.clearance {s.planner.config.grasp.clearance}")
    out = []
    for i, b in enumerate(s.bags):
        width = min(b.size[:2])
        if width <= w + 1e-9:
            continue
        if b.name == s.target:
            raise ScenarioError(f"field 'bags[{i}].size': the target {b.name!r} is {width} m "
                                f"wide, wider than the widest bag the gripper can take ({w:.3f} "
                                f"m: {why})")
        out.append(f"field 'bags[{i}].size': bag {b.name!r} is {width} m wide, wider than the "
                   f"widest bag the gripper can take ({w:.3f} m); it can never be removed")
    return out


def _check_system_configs(s: Scenario, raw: dict) -> None:
    """Each system config's own check, with its path in the Scenario."""
    for key, where in DERIVED_PERCEPTION_FIELDS.items():
        if key in (raw.get("perception") or {}):
            raise ScenarioError(f"field 'perception.{key}' is set from '{where}'; set it there")
    checks = (("station", lambda: check_station_config(s.station)),
              ("perception", lambda: check_segmenter_config(s.perception)),
              ("registration", lambda: check_registration_config(s.registration)),
              ("planner.config", lambda: check_planner_config(s.planner.config, s.station.gripper)),
              ("pick_and_place", lambda: check_pick_and_place_params(s.pick_and_place)),
              ("supervisor", lambda: check_supervisor_params(s.supervisor)),
              ("grasp_metric", lambda: check_task_metric_spec(s.grasp_metric)))
    for prefix, check in checks:
        try:
            check()
        except ConfigError as e:
            raise ScenarioError(str(e.within(prefix))) from None


def validate_scenario(s: Scenario, raw: typing.Optional[dict] = None) -> list:
    """Checks meaning (not syntax); raises ScenarioError naming the field; returns warnings
    (one line each). `raw`: the mapping the scenario was loaded from, to tell set fields from
    defaults."""
    if s.bag_model not in BAG_MODELS:
        raise ScenarioError(
            f"field 'bag_model' is {s.bag_model!r}; allowed values: {', '.join(BAG_MODELS)}")
    if s.seed < 0:
        raise ScenarioError(f"field 'seed' must be >= 0, got {s.seed}")
    if not s.bags:
        raise ScenarioError("field 'bags' is empty; a scenario needs at least one bag")
    _check_camera(s.camera)
    if s.perturbation.xy_std < 0 or s.perturbation.yaw_std_deg < 0:
        raise ScenarioError("fields 'perturbation.xy_std' and 'perturbation.yaw_std_deg' "
                            "must be >= 0")
    seen = set()
    for i, b in enumerate(s.bags):
        _check_bag(b, f"bags[{i}]", s.bag_model)
        if b.name in seen:
            raise ScenarioError(f"field 'bags[{i}].name': duplicate bag name {b.name!r}")
        seen.add(b.name)
    for i, o in enumerate(s.objects):
        _check_object(o, f"objects[{i}]", s.task)
        if o.name in seen:
            raise ScenarioError(f"field 'objects[{i}].name': {o.name!r} names a bag or "
                                f"object already")
        seen.add(o.name)
    _check_target_and_task(s)
    for key in ("place", "drop"):
        p = getattr(s, key)
        _vec(p, 3, key)
        if not _reach_ok(p):
            raise ScenarioError(
                f"field '{key}' {p} is out of the arm's reach (horizontal distance from the "
                f"base >= {REACH_MIN_XY} m, distance from the shoulder <= {REACH_MAX} m, "
                f"z in [{REACH_Z[0]}, {REACH_Z[1]}])")
    _check_planner(s)
    _check_system_configs(s, raw or {})
    return _check_widths(s)


# ---------------------------------------------------------------------------------------------
# Loading.


def scenario_from_raw(raw, filename: str = "<string>") -> Scenario:
    """Checks and builds a Scenario from a parsed YAML mapping; errors are ScenarioError
    ('<filename>: ...')."""
    if raw is None:
        raw = {}
    try:
        _check_raw(raw, Scenario, "")
        raw = resolve_object_paths(raw, filename)
        data = yaml.safe_dump(_promote_ints(raw, Scenario), sort_keys=False)
        scenario = yaml_load_typed(schema=Scenario, data=data, allow_schema_with_no_yaml=True)
        for message in validate_scenario(scenario, raw):
            LOG.warning(f"warning: {filename}: {message}")
    except ScenarioError as e:
        raise ScenarioError(f"{filename}: {e}") from None
    except RuntimeError as e:  # yaml_load_typed's own complaint, should the checks miss one
        raise ScenarioError(f"{filename}: {str(e).splitlines()[0]}") from None
    return scenario


def load_scenario_text(text: str, filename: str = "<string>", overrides=()) -> Scenario:
    """Parses, overrides (see apply_overrides) and validates a scenario."""
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ScenarioError(f"{filename}: not valid YAML: {e}".replace("\n", " ")) from None
    if overrides:
        if raw is not None and not isinstance(raw, dict):
            raise ScenarioError(f"{filename}: the top level must be a mapping")
        try:
            raw = apply_overrides(raw or {}, overrides)
        except ScenarioError as e:
            raise ScenarioError(f"{filename}: {e}") from None
    return scenario_from_raw(raw, filename)


def load_scenario(path: "str | Path", overrides=()) -> Scenario:
    """Loads models/scenarios/*.yaml (or any path) into a validated Scenario."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read the scenario file ({e.strerror})") from None
    return load_scenario_text(text, str(path), overrides)


def scenario_to_dict(s: Scenario) -> dict:
    """The resolved scenario as plain data (JSON / YAML ready); scenario_from_raw reads it back.
    The perception fields filled from the camera and the target are left out."""
    out = dataclasses.asdict(s)
    for key in DERIVED_PERCEPTION_FIELDS:
        out["perception"].pop(key)
    return out


def scenario_yaml(s: Scenario) -> str:
    return yaml.safe_dump(scenario_to_dict(s), sort_keys=False, default_flow_style=None,
                          width=110)


def perturbed(s: Scenario, trial: int) -> Scenario:
    """The scenario with trial k's start deviation: every bag's (then every object's) xy and
    yaw get Gaussian offsets drawn from a generator seeded with s.seed + trial; the result's
    seed is s.seed + trial."""
    if isinstance(trial, bool) or not isinstance(trial, (int, np.integer)) or trial < 0:
        raise ScenarioError(f"trial must be an integer >= 0, got {trial!r}")
    out = dataclasses.replace(s, seed=s.seed + int(trial),
                              bags=[dataclasses.replace(b) for b in s.bags],
                              objects=[dataclasses.replace(o) for o in s.objects])
    rng = np.random.default_rng(s.seed + int(trial))
    for b in out.bags + out.objects:
        dx, dy = rng.normal(0.0, s.perturbation.xy_std, size=2)
        dyaw = rng.normal(0.0, s.perturbation.yaw_std_deg)
        b.xyz = [b.xyz[0] + float(dx), b.xyz[1] + float(dy), b.xyz[2]]
        b.rpy_deg = [b.rpy_deg[0], b.rpy_deg[1], b.rpy_deg[2] + float(dyaw)]
    return out
