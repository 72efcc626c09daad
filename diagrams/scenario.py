"""Scenario: everything one pile-retrieval run needs, loaded from one YAML file.

A scenario file (models/scenarios/*.yaml) names the bags of the pile, the target, the camera,
where the target must be placed and where removed bags go, and, optionally, the configuration
of every system of the run (station, perception, registration, planner, pick and place,
supervisor); fields left out keep the defaults below. One file plus `--set field=value`
overrides reproduces a run; every episode writes its resolved scenario back out
(diagrams/recording.py).

This module is the schema: the dataclasses, the field-by-field check of a raw YAML mapping
against them (check_raw) and `--set` overrides. diagrams/scenario_loader.py reads a file or text
into a checked Scenario; diagrams/scenario_checks.py checks what its fields mean.

Frames: W is the world, origin at the iiwa base, x forward, z up, the table top is z = 0.
"""

import copy
import dataclasses
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.systems.sensors import CameraInfo

from pile_retrieval.diagrams import plugins
from pile_retrieval.diagrams.plugins import absolute_name
from pile_retrieval.diagrams.randomization import RandomizationConfig
from pile_retrieval.diagrams.sensor_model import (
    CalibrationError,
    SensorModel,
    SensorNoise,
    expand_noise_name,
    resolve_noise,
)
from pile_retrieval.diagrams.station import StationConfig
from pile_retrieval.diagrams.task_metric import TaskMetricSpec
from pile_retrieval.models.strict_yaml import YamlError, load_yaml, short_repr
from pile_retrieval.models.world import WALL_COLOR
from pile_retrieval.systems.camera import CameraModel
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.pick_interface import PickAndPlaceParams
from pile_retrieval.systems.plan_types import PlannerConfig
from pile_retrieval.systems.push_action import PushParams
from pile_retrieval.systems.registration_config import RegistrationConfig
from pile_retrieval.systems.segmenter_config import SegmenterConfig
from pile_retrieval.systems.supervisor import SupervisorParams

# The largest integer a field may hold (C++ int64, which Drake and numpy take).
MAX_INT = 2**63 - 1
SCENARIO_DIR = Path(__file__).resolve().parent.parent / "models" / "scenarios"


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file and the field."""


# Fields a scenario sets in another place: the path a file may give -> the field that holds it.
SET_ELSEWHERE = {
    "perception.width": "camera.width",
    "perception.height": "camera.height",
    "perception.fov_y_deg": "camera.fov_y_deg",
    "perception.depth_range": "camera.depth_range",
    "perception.target_color": "target",
    "registration.adj_region_dist_th": "perception.adj_region_dist_th",
}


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
    # What the camera hardware does to the rendered images (diagrams/sensor_model.py, whose
    # presets cite their figures): a preset, "ideal" (the rendered images as they are), "d435"
    # or "kinect_v2", or a mapping {preset: NAME, FIELD: VALUE, ...} that overrides its fields.
    noise: SensorNoise = field(default_factory=SensorNoise)
    # Drawn error of the camera pose the robot's systems use (the true pose renders), seeded
    # by the trial.
    calibration_error: CalibrationError = field(default_factory=CalibrationError)

    def sensor_model(self) -> SensorModel:
        """The figures of `noise` (its preset with its overrides)."""
        return resolve_noise(self.noise)

    def info(self) -> CameraInfo:
        """The intrinsics as Drake's CameraInfo (width, height, fov_y in radians)."""
        return CameraInfo(self.width, self.height, np.radians(self.fov_y_deg))

    def model(self) -> CameraModel:
        """The camera as perception reads its images: the intrinsics and the depth range."""
        lo, hi = self.depth_range
        return CameraModel(self.info(), (lo, hi))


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
class WallSpec:
    # Edge lengths of the wall's box in its own frame, metres (e.g. long x thick x high).
    size: list[float] = field(default_factory=lambda: [0.40, 0.02, 0.08])
    # Position of the box's centre in W, metres; the box stands on the table (its lowest corner
    # at z = 0), at the pile area's edge.
    xyz: list[float] = field(default_factory=lambda: [0.6, 0.26, 0.04])
    # Roll, pitch, yaw of the box in W, degrees.
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Solid RGB color in [0, 1]; perception must take it for no bag (far from the palette).
    color: list[float] = field(default_factory=lambda: list(WALL_COLOR))


@dataclass
class PlannerSpec:
    # Which planner chooses what to pick: "nbo" (Next Best Option, paper 000 Alg. 1),
    # "baseline" (Alg. 6), "random" (a free graspable region drawn at random), "oracle"
    # (fewest removals, from the simulator's truth), "scripted" (removes `remove` in order,
    # then takes the target; from the simulator's truth), or a plug-in (diagrams/plugins.py):
    # "package.module:Class", "path/to/file.py:Class" (relative to the scenario file) or an
    # entry point of the group pile_retrieval.planners.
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
    task: str | None = None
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
    # Static boxes welded to the table at the pile area's edge, that piles lean on.
    walls: list[WallSpec] = field(default_factory=list)
    # The simulated world: time step, bag models, the robot's gains and gripper.
    station: StationConfig = field(default_factory=StationConfig)
    # What the simulator draws per trial from the seed (diagrams/randomization.py): friction,
    # bag mass, hinge stiffness and damping, the camera renderer's lights; each field a range
    # [lo, hi] or absent (not drawn: the station as configured).
    randomization: RandomizationConfig = field(default_factory=RandomizationConfig)
    # RGB2D segmentation and TOPADJACENTREGION. Its colors default to the bags' colors (the
    # palette the robot knows); its camera fields come from `camera`.
    perception: SegmenterConfig = field(default_factory=SegmenterConfig)
    # Target-shape estimation (Algorithm 3).
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)
    # Which planner, with its parameters.
    planner: PlannerSpec = field(default_factory=PlannerSpec)
    # The pick-and-place controller.
    pick_and_place: PickAndPlaceParams = field(default_factory=PickAndPlaceParams)
    # The push controller (the planners push when no region has a valid grasp:
    # planner.config.push).
    push_action: PushParams = field(default_factory=PushParams)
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
        from pile_retrieval.models.household import load_object_spec_once

        return load_object_spec_once(self.object(name).spec)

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

    def largest_bag(self) -> tuple:
        """(length, width, thickness) of the largest bag the pile may hold, m: each the largest
        over its bags (length the longer side in the table plane); zeros without bags. Like
        the palette, what bags the pile may hold, not how many of each."""
        sizes = [b.size for b in self.bags]
        if not sizes:
            return 0.0, 0.0, 0.0
        return (
            max(max(s[0], s[1]) for s in sizes),
            max(min(s[0], s[1]) for s in sizes),
            max(s[2] for s in sizes),
        )

    def planner_config(self) -> PlannerConfig:
        """planner.config as the episode's planners take it: the pads' reach
        (grasp.max_pad_depth) at most the thickest bag the pile may hold, and the seed the
        scenario's (its trial's) when the config names none."""
        cfg = copy.deepcopy(self.planner.config)
        if cfg.seed is None:
            cfg.seed = int(self.seed)
        thickest = self.largest_bag()[2]
        if cfg.grasp.max_pad_depth > 0 and thickest > 0:
            cfg.grasp.max_pad_depth = min(cfg.grasp.max_pad_depth, thickest)
        return cfg


# ---------------------------------------------------------------------------------------------
# Raw YAML checks: one clear line per problem, naming the field path.


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is list:
        return f"list of {_type_name(typing.get_args(tp)[0])}s"
    if origin in (typing.Union, types.UnionType):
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


# A number PyYAML takes for a string (YAML 1.1 needs "1.0e-3", not "1e-3" or "1.0e3").
_EXPONENT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


def check_raw(value, tp, where: str, plugin_types: dict | None = None) -> None:
    """Checks a raw YAML value against a dataclass field type; raises ScenarioError.
    plugin_types: {field path: the type that field holds instead of its declared one} (the
    plug-ins' configs, plugin_config_types)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        if value is not None:
            check_raw(
                value,
                [a for a in typing.get_args(tp) if a is not type(None)][0],
                where,
                plugin_types,
            )
        return
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(
                f"field '{where or '<top level>'}' must be a mapping, got {short_repr(value)}"
            )
        hints = typing.get_type_hints(tp)
        names = [f.name for f in dataclasses.fields(tp)]
        for key, sub in value.items():
            path = f"{where}.{key}" if where else str(key)
            if path in SET_ELSEWHERE:
                raise ScenarioError(
                    f"field '{path}' is set as '{SET_ELSEWHERE[path]}'; set it there"
                )
            if key not in names:
                raise ScenarioError(f"unknown field '{path}'; allowed fields: {', '.join(names)}")
            check_raw(sub, (plugin_types or {}).get(path, hints[key]), path, plugin_types)
        return
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(
                f"field '{where}' must be {_article(_type_name(tp))}, got {short_repr(value)}"
            )
        for i, item in enumerate(value):
            check_raw(item, item_tp, f"{where}[{i}]", plugin_types)
        return
    if not _SCALAR_OK[tp](value):
        hint = ""
        if tp is float and isinstance(value, str) and _EXPONENT.fullmatch(value.strip()):
            hint = (
                " (YAML 1.1 reads a number with an exponent as text unless it has a dot "
                "and a signed exponent: write 1.0e-3 or 1.0e+3)"
            )
        raise ScenarioError(
            f"field '{where}' must be {_article(_type_name(tp))}, got {short_repr(value)}{hint}"
        )
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_INT:
        raise ScenarioError(
            f"field '{where}' is {short_repr(value)}, out of range; allowed: "
            f"{_type_name(tp)}s of magnitude below 2**63"
        )


def promote_ints(value, tp, where: str = "", plugin_types: dict | None = None):
    """yaml_load_typed does not promote 1 to 1.0 in every position; do it here.
    plugin_types: as check_raw's."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else promote_ints(value, args[0], where, plugin_types)
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        out = {}
        for k, v in value.items():
            path = f"{where}.{k}" if where else str(k)
            out[k] = promote_ints(v, (plugin_types or {}).get(path, hints[k]), path, plugin_types)
        return out
    if origin is list:
        (item_tp,) = typing.get_args(tp)
        return [
            promote_ints(v, item_tp, f"{where}[{i}]", plugin_types) for i, v in enumerate(value)
        ]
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
            raise ScenarioError(
                f"--set {item!r}: expected FIELD=VALUE, e.g. station.time_step=0.002"
            )
        try:
            value = load_yaml(text)
        except YamlError:
            raise ScenarioError(f"--set {item!r}: the value is not valid YAML") from None
        _set_path(out, item, key.strip().split("."), value)
    return out


def _set_path(node: dict, item: str, steps: list, value) -> None:
    """Sets the field at `steps` (["bags[2]", "mass"]) of the raw mapping `node` to `value`;
    `item` is the --set argument, for messages."""
    for k, step in enumerate(steps):
        m = _STEP.fullmatch(step)
        if not m:
            raise ScenarioError(f"--set {item!r}: {step!r} is not a field name")
        if not isinstance(node, dict):
            parent = ".".join(steps[:k])
            hint = (
                f"a list: name an item, e.g. {parent}[0]"
                if isinstance(node, list)
                else "not a mapping"
            )
            raise ScenarioError(f"--set {item!r}: {parent} is {hint}")
        name, indices = m.group(1), [int(i) for i in re.findall(r"\d+", m.group(2))]
        if k == len(steps) - 1 and not indices:
            node[name] = value
            return
        node = node.setdefault(name, [] if indices else {})
        for n, i in enumerate(indices):
            if not isinstance(node, list) or i >= len(node):
                raise ScenarioError(f"--set {item!r}: {name} has no item {i}")
            if k == len(steps) - 1 and n == len(indices) - 1:
                node[i] = value
                return
            node = node[i]


# ---------------------------------------------------------------------------------------------
# Loading.


def expand_camera_noise(raw: dict) -> dict:
    """The raw mapping with camera.noise given as a preset's name written as the mapping
    {"preset": name} that the schema holds."""
    camera = raw.get("camera") if isinstance(raw, dict) else None
    if not isinstance(camera, dict) or "noise" not in camera:
        return raw
    return dict(raw, camera=dict(camera, noise=expand_noise_name(camera["noise"])))


def resolve_object_paths(raw: dict, filename: str) -> dict:
    """The raw mapping with each objects[i].spec and .demonstrations made absolute, relative
    to the scenario file's folder (the working directory for a scenario given as text)."""
    objects = raw.get("objects") if isinstance(raw, dict) else None
    if not isinstance(objects, list):
        return raw
    base = scenario_folder(filename)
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


def resolve_plugin_names(raw: dict, filename: str) -> dict:
    """The raw mapping with planner.name, perception.name and registration.name, where one
    names a class in a file ("path/to/file.py:Class", diagrams/plugins.py), made absolute
    relative to the scenario file's folder (the working directory for a scenario given as
    text), so that the resolved scenario an episode writes out names the same file wherever it
    is read."""
    if not isinstance(raw, dict):
        return raw
    out = dict(raw)
    for kind in plugins.KINDS.values():
        top, key = kind.field.split(".")
        spec = out.get(top)
        if isinstance(spec, dict) and isinstance(spec.get(key), str):
            out[top] = dict(spec, **{key: absolute_name(spec[key], scenario_folder(filename))})
    return out


def plugin_config_types(raw: dict) -> dict:
    """{field path: config class} of the raw mapping's plug-ins that declare a config_type of
    their own (diagrams/plugins.py): the path of their kind's config mapping (planner.config,
    perception, registration) and the class it is parsed into. Loads each plug-in the mapping
    names (its names made absolute: resolve_plugin_names); a name that does not load raises
    ScenarioError, one line naming the field. Names that are no strings are left to
    check_raw."""
    out: dict = {}
    if not isinstance(raw, dict):
        return out
    for kind, k in plugins.KINDS.items():
        top, key = k.field.split(".")
        spec = raw.get(top)
        name = spec.get(key) if isinstance(spec, dict) else None
        if not isinstance(name, str) or name in k.wired:
            continue
        try:
            cls = plugins.load_plugin(kind, name)
        except ConfigError as e:
            raise ScenarioError(str(e)) from None
        config_type = plugins.config_type(kind, cls)
        if config_type is not plugins.config_base(kind):
            out[k.config_field] = config_type
    return out


def scenario_folder(filename: str) -> Path:
    """The folder that a scenario's relative paths are relative to: its file's, or the working
    directory for a scenario given as text."""
    return Path(filename).resolve().parent if Path(filename).is_file() else Path.cwd()


def scenario_to_dict(s: Scenario) -> dict:
    """The resolved scenario as plain data (JSON / YAML ready); scenario_from_raw reads it back."""
    return dataclasses.asdict(s)


def scenario_yaml(s: Scenario) -> str:
    return yaml.safe_dump(scenario_to_dict(s), sort_keys=False, default_flow_style=None, width=110)


# Draws of a trial's start before it is refused: the first from the trial's seed, each later
# one from a seed derived from it and the draw's number.
MAX_START_DRAWS = 20


def perturbed(s: Scenario, trial: int) -> Scenario:
    """The scenario with trial k's start deviation: every bag's (then every object's) xy and
    yaw get Gaussian offsets drawn from a generator seeded with s.seed + trial; the result's
    seed is s.seed + trial. The start is checked with a scenario file's spawn rules
    (scenario_checks.check_start); one that breaks them is drawn again from the seeds
    [s.seed + trial, n], n = 1, 2, ..., up to MAX_START_DRAWS draws in all, else refused
    (ScenarioError with the last draw's reason). A first draw that passes is kept as it is."""
    if isinstance(trial, bool) or not isinstance(trial, (int, np.integer)) or trial < 0:
        raise ScenarioError(f"trial must be an integer >= 0, got {trial!r}")
    seed = s.seed + int(trial)
    if s.perturbation.xy_std == 0 and s.perturbation.yaw_std_deg == 0:
        return _drawn_start(s, seed, np.random.default_rng(seed))
    from pile_retrieval.diagrams.scenario_checks import check_start

    reason = ""
    for n in range(MAX_START_DRAWS):
        out = _drawn_start(s, seed, np.random.default_rng(seed if n == 0 else [seed, n]))
        try:
            check_start(out)
            return out
        except ScenarioError as e:
            reason = str(e)
    raise ScenarioError(
        f"scenario {s.name!r}, trial {trial}: none of {MAX_START_DRAWS} draws of the start "
        f"(perturbation.xy_std {s.perturbation.xy_std} m, yaw_std_deg "
        f"{s.perturbation.yaw_std_deg}) keeps the spawn rules; the last: {reason}"
    )


def _drawn_start(s: Scenario, seed: int, rng) -> Scenario:
    """s with seed `seed` and every bag's (then every object's) xy and yaw offset by rng."""
    out = dataclasses.replace(
        s,
        seed=seed,
        bags=[dataclasses.replace(b) for b in s.bags],
        objects=[dataclasses.replace(o) for o in s.objects],
    )
    for b in out.bags + out.objects:
        dx, dy = rng.normal(0.0, s.perturbation.xy_std, size=2)
        dyaw = rng.normal(0.0, s.perturbation.yaw_std_deg)
        b.xyz = [b.xyz[0] + float(dx), b.xyz[1] + float(dy), b.xyz[2]]
        b.rpy_deg = [b.rpy_deg[0], b.rpy_deg[1], b.rpy_deg[2] + float(dyaw)]
    return out
