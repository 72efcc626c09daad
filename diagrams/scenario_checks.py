"""Scenario checks: what a loaded Scenario (diagrams/scenario.py) means, checked field by field.

`validate_scenario` raises ScenarioError, one line naming the field, for a scenario the run
cannot use: bags and objects outside the pile area or spawning inside each other or the
table, walls that break diagrams/wall_checks.py, a camera that does not see the pile, a place
or drop out of the arm's reach, a target the gripper cannot take or the robot cannot tell by
its color, a planner, segmenter or estimator name that names no built-in nor a plug-in
that loads (diagrams/plugins.py), or with a config that does not fit it, planner fields that
do not fit the planner, and each system config's own check (systems/checks.py) with its path
in the Scenario. It returns the warnings (one line each) of what the run can live with.

Frames: W is the world, origin at the iiwa base, x forward, z up, the table top is z = 0.
"""

from __future__ import annotations

import math
from operator import attrgetter
from pathlib import Path

import numpy as np

from pile_retrieval.diagrams import plugins
from pile_retrieval.diagrams import scenario_geometry as geom
from pile_retrieval.diagrams.randomization import check_randomization
from pile_retrieval.diagrams.scenario import (
    BagSpec,
    CameraConfig,
    ObjectPlacement,
    Scenario,
    ScenarioError,
)
from pile_retrieval.diagrams.scenario_geometry import SPAWN_OVERLAP_TOLERANCE
from pile_retrieval.diagrams.sensor_model import check_noise
from pile_retrieval.diagrams.station import StationConfig, check_station_config
from pile_retrieval.diagrams.task_metric import check_task_metric_spec
from pile_retrieval.diagrams.wall_checks import check_walls
from pile_retrieval.models.bags import IN_PLANE_LIMIT_DEG
from pile_retrieval.models.strict_yaml import short_repr
from pile_retrieval.models.world import (
    BIN_INNER,
    BIN_WALL_THICKNESS,
    PILE_MARGIN,
    PILE_X,
    PILE_Y,
    in_pile_area,
    pile_area_text,
)
from pile_retrieval.systems.camera import intrinsics, look_at
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.grasp_filters import max_object_width
from pile_retrieval.systems.pick_interface import check_pick_and_place_params
from pile_retrieval.systems.planner import check_planner_config
from pile_retrieval.systems.push_action import check_push_params
from pile_retrieval.systems.registration_config import check_registration_config
from pile_retrieval.systems.segmenter_config import check_segmenter_config
from pile_retrieval.systems.supervisor import check_supervisor_params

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
# The camera must see at least this fraction of the pile area (a grid over it at z = 0, in its
# image and inside its depth range; bags and the arm hiding it not counted).
MIN_PILE_VIEW = 0.90
# Image sides, pixels: Drake's CameraInfo puts the principal point at (side - 1) / 2 and
# refuses it unless strictly inside (0, side), so 1 pixel is refused at station build; a render
# of more than the largest allocates gigabytes (and CameraInfo takes a C int).
MIN_IMAGE_SIDE, MAX_IMAGE_SIDE = 2, 4096
# Longest scenario name, bytes of UTF-8: it names output folders (episodes/<name>_<planner>_t<k>)
# and a file system takes 255 bytes per name, the planner's part and the trial's included.
MAX_NAME_BYTES = 128
# Ranges of the times and counts that decide how long an episode runs (simulated seconds; an
# episode's CPU time grows with the simulated time over the time step): a time step under
# MIN_TIME_STEP, a supervisor period under MIN_PERIOD or a settle of hours would not end in a day.
MIN_TIME_STEP = 1e-4
MIN_PERIOD, MAX_PERIOD = 1e-3, 1.0
MAX_SETTLE_S = 60.0
MAX_PICK_TIMEOUT_S = 600.0
MAX_ACTIONS = 100
# Bounds of what a scenario describes: coordinates (m), a bag's sides (m; the pile area is
# 0.44 x 0.5 m) and mass (kg; the gripper holds 40 N per finger).
WORLD_BOUND = 100.0
MIN_BAG_SIZE, MAX_BAG_SIZE = 0.01, 0.5
MAX_BAG_MASS = 10.0
# The per-trial deviations of the start (m, degrees), as far as every shipped scenario still
# draws a valid start (check_start) for each of 100 trials within scenario.MAX_START_DRAWS
# draws, at both bounds together: at xy_std 0.04, or 0.03 with yaw_std_deg 30, a trial of the
# tightest (mugs among bags) finds none.
MAX_XY_STD = 0.03
MAX_YAW_STD_DEG = 20.0


def validate_scenario(s: Scenario) -> list:
    """Checks meaning (not syntax); raises ScenarioError naming the field; returns warnings
    (one line each)."""
    if s.bag_model not in BAG_MODELS:
        raise ScenarioError(
            f"field 'bag_model' is {s.bag_model!r}; allowed values: {', '.join(BAG_MODELS)}"
        )
    if any(ch in s.name for ch in "/\\\0") or s.name in (".", ".."):
        raise ScenarioError(
            f"field 'name' is {short_repr(s.name)}; it names output files "
            f"(episodes/<name>_<planner>_t<k>): allowed: no '/', '\\' or NUL"
        )
    if len(s.name.encode("utf-8", "surrogatepass")) > MAX_NAME_BYTES:
        raise ScenarioError(
            f"field 'name' is {short_repr(s.name)}, {len(s.name.encode('utf-8', 'surrogatepass'))}"
            f" bytes; it names output files (episodes/<name>_<planner>_t<k>): allowed: at most "
            f"{MAX_NAME_BYTES} bytes"
        )
    if s.seed < 0:
        raise ScenarioError(f"field 'seed' must be >= 0, got {s.seed}")
    if not s.bags:
        raise ScenarioError("field 'bags' is empty; a scenario needs at least one bag")
    _check_camera(s.camera)
    pert = (s.perturbation.xy_std, s.perturbation.yaw_std_deg)
    if not (0 <= pert[0] <= MAX_XY_STD and 0 <= pert[1] <= MAX_YAW_STD_DEG):
        raise ScenarioError(
            f"fields 'perturbation.xy_std' and 'perturbation.yaw_std_deg' "
            f"must lie in [0, {MAX_XY_STD}] m and [0, {MAX_YAW_STD_DEG:g}] degrees (where a "
            f"start that keeps the spawn rules can still be drawn), got {list(pert)}"
        )
    seen = set()
    for i, b in enumerate(s.bags):
        _check_bag(b, f"bags[{i}]", s.bag_model)
        if b.name in seen:
            raise ScenarioError(f"field 'bags[{i}].name': duplicate bag name {b.name!r}")
        seen.add(b.name)
    for i, o in enumerate(s.objects):
        _check_object(o, f"objects[{i}]", s.task)
        if o.name in seen:
            raise ScenarioError(
                f"field 'objects[{i}].name': {o.name!r} names a bag or object already"
            )
        seen.add(o.name)
    _check_target_and_task(s)
    _check_spawn(s)
    _check_object_spawn(s)
    check_walls(s)
    _check_place_drop(s)
    _check_plugins(s)
    _check_planner(s)
    _check_system_configs(s)
    _check_station_limits(s.station)
    _check_supervisor_limits(s)
    _check_target_color(s)
    return _check_widths(s)


def _vec(values, n, where, bound: float = math.inf) -> None:
    """n finite numbers, each of magnitude <= bound."""
    if len(values) != n:
        raise ScenarioError(f"field '{where}' must have {n} numbers, got {len(values)}")
    if not all(np.isfinite(values)):
        raise ScenarioError(f"field '{where}' must be finite, got {values}")
    if max(abs(v) for v in values) > bound:
        raise ScenarioError(
            f"field '{where}' is {short_repr(values)}; allowed: numbers within +-{bound:g}"
        )


def _reach_ok(p) -> bool:
    r_xy = math.hypot(p[0], p[1])
    r = math.hypot(r_xy, p[2] - REACH_SHOULDER_Z)
    return r <= REACH_MAX and r_xy >= REACH_MIN_XY and REACH_Z[0] <= p[2] <= REACH_Z[1]


def _check_camera(cam: CameraConfig) -> None:
    _vec(cam.position, 3, "camera.position", WORLD_BOUND)
    _vec(cam.look_at, 3, "camera.look_at", WORLD_BOUND)
    _vec(cam.depth_range, 2, "camera.depth_range", WORLD_BOUND)
    sides = (MIN_IMAGE_SIDE, MAX_IMAGE_SIDE)
    if not (sides[0] <= cam.width <= sides[1] and sides[0] <= cam.height <= sides[1]):
        raise ScenarioError(
            f"fields 'camera.width' and 'camera.height' must lie in {sides[0]} .. {sides[1]} "
            f"pixels (Drake's camera refuses fewer than {sides[0]}), got {cam.width} x "
            f"{cam.height}"
        )
    if not 1.0 < cam.fov_y_deg < 170.0:
        raise ScenarioError(
            f"field 'camera.fov_y_deg' must lie in (1, 170) degrees, got {cam.fov_y_deg}"
        )
    near, far = cam.depth_range
    if not 0 < near < far:
        raise ScenarioError(
            f"field 'camera.depth_range' must be [near, far] with 0 < near < "
            f"far, metres, got {cam.depth_range}"
        )
    if np.linalg.norm(np.subtract(cam.look_at, cam.position)) < 1e-6:
        raise ScenarioError("fields 'camera.position' and 'camera.look_at' coincide")
    if not cam.position[2] > 0:
        raise ScenarioError(
            f"field 'camera.position' {cam.position} is not above the table top "
            f"(z = 0), which would hide the pile; allowed: z > 0"
        )
    problem = check_noise(cam.noise)
    if problem:
        raise ScenarioError(problem)
    for name in ("xyz_std", "rpy_std_deg"):
        value = getattr(cam.calibration_error, name)
        if not (np.isfinite(value) and value >= 0):
            raise ScenarioError(
                f"field 'camera.calibration_error.{name}' must be a number >= 0, got {value}"
            )
    _check_camera_view(cam)


def _check_camera_view(cam: CameraConfig) -> None:
    """Rejects a camera that sees less than MIN_PILE_VIEW of the pile area."""
    X_WC = look_at(cam.position, cam.look_at).GetAsMatrix4()
    K = intrinsics(cam.width, cam.height, cam.fov_y_deg)
    grid = geom.pile_grid()
    in_image = geom.visible_fraction(grid, X_WC, K, cam.width, cam.height)
    seen = geom.visible_fraction(grid, X_WC, K, cam.width, cam.height, cam.depth_range)
    if seen >= MIN_PILE_VIEW:
        return
    want = f"it must see at least {MIN_PILE_VIEW:.0%} of it"
    seen_pc, in_image_pc = int(100 * seen), int(100 * in_image)  # 89.6 % is not "90 %"
    if in_image >= MIN_PILE_VIEW:
        raise ScenarioError(
            f"field 'camera.depth_range' {cam.depth_range}: only {seen_pc}% of the pile area "
            f"({pile_area_text()}) lies inside it as seen from camera.position "
            f"{cam.position}; {want}"
        )
    raise ScenarioError(
        f"fields 'camera.position' {cam.position}, 'camera.look_at' {cam.look_at} and "
        f"'camera.fov_y_deg' {cam.fov_y_deg}: the camera's view holds {in_image_pc}% of the "
        f"pile area ({pile_area_text()}); {want} (the default camera, at [0.6, 0.0, 0.95] "
        f"looking at [0.6, 0.0, 0.0] with 45 degrees, sees all of it)"
    )


def _check_bag(b: BagSpec, where: str, bag_model: str) -> None:
    if not b.name:
        raise ScenarioError(f"field '{where}.name' is missing or empty")
    _vec(b.color, 3, f"{where}.color")
    if not all(0.0 <= c <= 1.0 for c in b.color):
        raise ScenarioError(f"field '{where}.color' must lie in [0, 1], got {b.color}")
    _vec(b.size, 3, f"{where}.size")
    if not MIN_BAG_SIZE <= min(b.size) <= max(b.size) <= MAX_BAG_SIZE:
        raise ScenarioError(
            f"field '{where}.size' must lie in [{MIN_BAG_SIZE}, {MAX_BAG_SIZE}] m, got {b.size}"
        )
    if not 0 < b.mass <= MAX_BAG_MASS:
        raise ScenarioError(
            f"field '{where}.mass' must lie in (0, {MAX_BAG_MASS}] kg, got {b.mass}"
        )
    _vec(b.xyz, 3, f"{where}.xyz")
    _vec(b.rpy_deg, 3, f"{where}.rpy_deg")
    if not (np.isfinite(b.bend_deg) and abs(b.bend_deg) <= MAX_BEND_DEG):
        raise ScenarioError(
            f"field '{where}.bend_deg' must lie in [-{MAX_BEND_DEG}, "
            f"{MAX_BEND_DEG}] degrees, got {b.bend_deg}"
        )
    if b.bend_deg != 0.0 and bag_model != "lumped":
        raise ScenarioError(
            f"field '{where}.bend_deg' is {b.bend_deg}, but only lumped "
            f"bags bend in plane (bag_model is {bag_model!r})"
        )
    x, y, z = b.xyz
    if not in_pile_area(b.xyz):
        raise ScenarioError(
            f"field '{where}.xyz': bag {b.name!r} centre ({x}, {y}) lies outside "
            f"the pile area ({pile_area_text()})"
        )
    if z < 0:
        raise ScenarioError(f"field '{where}.xyz': z = {z} is below the table top (z = 0)")


def _check_object(o: ObjectPlacement, where: str, task) -> None:
    """Loads the spec (one line on a bad one) and checks the placement."""
    from pile_retrieval.models.household import SpecError, load_object_spec_once

    if not o.spec:
        raise ScenarioError(f"field '{where}.spec' is missing or empty")
    try:
        spec = load_object_spec_once(o.spec)
    except SpecError as e:
        raise ScenarioError(f"field '{where}.spec': {e}") from None
    if not o.name:
        o.name = spec.name
    _vec(o.xyz, 3, f"{where}.xyz")
    _vec(o.rpy_deg, 3, f"{where}.rpy_deg")
    if not in_pile_area(o.xyz):
        raise ScenarioError(
            f"field '{where}.xyz': object {o.name!r} at ({o.xyz[0]}, "
            f"{o.xyz[1]}) lies outside the pile area ({pile_area_text()})"
        )
    if o.xyz[2] < 0:
        raise ScenarioError(f"field '{where}.xyz': z = {o.xyz[2]} is below the table top (z = 0)")
    if o.demonstrations:
        _check_demonstrations(o, spec, where, task)


def _check_demonstrations(o: ObjectPlacement, spec, where: str, task) -> None:
    """A saved demonstration set: a file of diagrams/demo_scene.save_demonstrations, recorded on
    this object (by name) for the scenario's task."""
    import zipfile

    from pile_retrieval.diagrams.demo_scene import load_demonstrations

    field_ = f"field '{where}.demonstrations'"
    if not Path(o.demonstrations).is_file():
        raise ScenarioError(f"{field_}: file {o.demonstrations} not found")
    try:
        d = load_demonstrations(o.demonstrations)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        lacks = f", with no {e.args[0]!r} in it" if isinstance(e, KeyError) and e.args else ""
        raise ScenarioError(
            f"{field_}: {o.demonstrations} is not a demonstration set (an .npz "
            f"that diagrams/demo_scene.save_demonstrations writes{lacks})"
        ) from None
    if d.object != spec.name:
        raise ScenarioError(
            f"{field_}: {o.demonstrations} holds demonstrations of object "
            f"{d.object!r}, not of {spec.name!r} ({o.spec})"
        )
    if task is not None and d.task != task:
        raise ScenarioError(
            f"{field_}: {o.demonstrations} holds demonstrations of task "
            f"{d.task!r}; the scenario's task is {task!r}"
        )


def _check_target_and_task(s: Scenario) -> None:
    bags, objects = [b.name for b in s.bags], [o.name for o in s.objects]
    if s.target not in bags + objects:
        raise ScenarioError(
            f"field 'target' is {s.target!r}, which names no bag or object; bags: "
            f"{', '.join(bags)}" + (f"; objects: {', '.join(objects)}" if objects else "")
        )
    if s.task is None:
        return
    if s.target not in objects:
        raise ScenarioError(
            f"field 'task' is {s.task!r}, but the target {s.target!r} is a "
            f"bag; tasks belong to object targets (objects: "
            f"{', '.join(objects) or 'none'})"
        )
    spec = s.object_spec(s.target)
    if s.task not in spec.tasks:
        raise ScenarioError(
            f"field 'task' is {s.task!r}, which the target's spec "
            f"{s.object(s.target).spec} does not define; allowed values: "
            f"{', '.join(sorted(spec.tasks))}"
        )


def _check_plugins(s: Scenario) -> None:
    """Each plug-in name (planner.name, perception.name, registration.name) loads, its
    kind's config mapping holds an instance of the plug-in's config_type, and that config's
    own check() (a config_type may define one, raising ConfigError) passes; an object
    target's estimator is the built-in one (its pose comes from its mesh)."""
    for kind, k in plugins.KINDS.items():
        top, key = k.field.split(".")
        name = getattr(getattr(s, top), key)
        if name in k.wired:
            continue
        try:
            tp = plugins.config_type(kind, plugins.load_plugin(kind, name))
        except ConfigError as e:
            raise ScenarioError(str(e)) from None
        cfg = attrgetter(k.config_field)(s)
        if not isinstance(cfg, tp):
            raise ScenarioError(
                f"field '{k.config_field}' is a {type(cfg).__name__}, but {k.field} "
                f"{name!r} takes a {tp.__name__} (its config_type)"
            )
        if callable(getattr(cfg, "check", None)):
            try:
                cfg.check()
            except ConfigError as e:
                raise ScenarioError(str(e.within(k.config_field))) from None
    builtin = next(iter(plugins.KINDS["estimator"].builtins))
    if s.target_is_object and s.registration.name != builtin:
        raise ScenarioError(
            f"field 'registration.name' is {s.registration.name!r}, but the target "
            f"{s.target!r} is an object, whose pose is estimated from its mesh "
            f"(grasp_metric.object_pose); allowed: {builtin}"
        )


def _check_planner(s: Scenario) -> None:
    names = s.item_names
    for i, n in enumerate(s.planner.remove):
        where = f"planner.remove[{i}]"
        if n not in names:
            raise ScenarioError(
                f"field '{where}' is {n!r}, which names no bag or object; "
                f"allowed: {', '.join(names)}"
            )
        if n == s.target:
            raise ScenarioError(f"field '{where}' is the target {n!r}; it is retrieved last anyway")
        if n in s.planner.remove[:i]:
            raise ScenarioError(f"field '{where}': {n!r} is listed twice")
    if s.planner.name == "nbo-task" and not (s.target_is_object and s.task):
        raise ScenarioError(
            "field 'planner.name' is 'nbo-task', which needs an object target "
            "with a task (fields 'objects', 'target', 'task')"
        )
    if not s.station.render and s.planner.name != "scripted":
        raise ScenarioError(
            f"field 'station.render' is false, but the {s.planner.name!r} "
            f"planner's episode reads the camera; allowed: true (only the "
            f"scripted planner runs without the camera)"
        )
    if s.planner.remove and s.planner.name != "scripted":
        raise ScenarioError(
            f"field 'planner.remove' is only read by the scripted planner "
            f"(planner.name is {s.planner.name!r})"
        )


def widest_graspable(s: Scenario) -> float:
    """The widest bag the gripper can take, m: its opening less the grasp clearance on both
    sides (the planners' grasp filters look for nothing wider)."""
    return max_object_width(s.planner.config.grasp, s.station.gripper)


def _check_widths(s: Scenario) -> list:
    """Raises for a target wider than the gripper can take; returns a warning per other bag
    that wide (it can never be removed, though it may not need to be)."""
    w = widest_graspable(s)
    why = (
        f"station.gripper.max_opening {s.station.gripper.max_opening} less 2 x "
        f"planner.config.grasp.clearance {s.planner.config.grasp.clearance}"
    )
    out = []
    for i, b in enumerate(s.bags):
        width = min(b.size[:2])
        if width <= w + 1e-9:
            continue
        if b.name == s.target:
            raise ScenarioError(
                f"field 'bags[{i}].size': the target {b.name!r} is {width} m "
                f"wide, wider than the widest bag the gripper can take ({w:.3f} "
                f"m: {why})"
            )
        out.append(
            f"field 'bags[{i}].size': bag {b.name!r} is {width} m wide, wider than the "
            f"widest bag the gripper can take ({w:.3f} m); it can never be removed"
        )
    return out


def _check_target_color(s: Scenario) -> None:
    """The robot tells the target by its color alone (systems.perception): raises for another
    bag or object of a color it cannot tell from the target's (closer than
    perception.color_max_dist in its color_distance), and for a palette (perception.colors)
    whose entry the segmenter takes for the target (target_palette_index) is not that close to
    the target's color."""
    from pile_retrieval.systems.color_matching import color_distance, target_palette_index

    p = s.perception
    target = np.asarray(s.item_color(s.target), float)

    def dist(rgb) -> float:
        return float(
            color_distance(target, np.asarray(rgb, float), p.color_brightness_weight)[0, 0]
        )

    # (field holding the color, what it is, name, color)
    items = [(f"bags[{i}].color", "bag", b.name, b.color) for i, b in enumerate(s.bags)]
    items += [
        (f"objects[{i}].spec", "object", o.name, s.object_spec(o.name).color)
        for i, o in enumerate(s.objects)
    ]
    for where, kind, name, color in items:
        d = dist(color)
        if name != s.target and d < p.color_max_dist:
            raise ScenarioError(
                f"field '{where}': {kind} {name!r} of color {list(color)} is {d:.2f} from the "
                f"target's color {target.tolist()} (perception.color_max_dist "
                f"{p.color_max_dist}): the robot tells the target by its color and could not "
                f"tell them apart; give one of them another color"
            )
    if p.colors:
        near = p.colors[target_palette_index([c.rgb for c in p.colors], target)]
        if dist(near.rgb) > p.color_max_dist:
            raise ScenarioError(
                f"field 'perception.colors': the entry the robot takes for the target's color "
                f"{target.tolist()} (the nearest in RGB), {near.name!r}, is "
                f"{dist(near.rgb):.2f} from it, farther than perception.color_max_dist "
                f"({p.color_max_dist}): the robot could never see the target; add its color"
            )


def _check_system_configs(s: Scenario) -> None:
    """Each system config's own check, with its path in the Scenario."""
    checks = (
        ("station", lambda: check_station_config(s.station)),
        ("randomization", lambda: check_randomization(s.randomization)),
        ("perception", lambda: check_segmenter_config(s.perception)),
        ("registration", lambda: check_registration_config(s.registration)),
        ("planner.config", lambda: check_planner_config(s.planner.config, s.station.gripper)),
        ("pick_and_place", lambda: check_pick_and_place_params(s.pick_and_place)),
        ("push_action", lambda: check_push_params(s.push_action)),
        ("supervisor", lambda: check_supervisor_params(s.supervisor)),
        ("grasp_metric", lambda: check_task_metric_spec(s.grasp_metric)),
    )
    for prefix, check in checks:
        try:
            check()
        except ConfigError as e:
            raise ScenarioError(str(e.within(prefix))) from None


def check_start(s: Scenario) -> None:
    """The spawn rules of a scenario file, for a start drawn from it (scenario.perturbed): no
    bag or object reaches into the table, another or a wall deeper than
    SPAWN_OVERLAP_TOLERANCE, and every centre lies where a bag counts as in the pile (the pile
    area grown by PILE_MARGIN; a file's must lie in the area itself, a drawn one may move a
    centre on its edge a little past it). Raises ScenarioError naming the fields."""
    items = [("bags", b) for b in s.bags] + [("objects", o) for o in s.objects]
    for key, item in items:
        if not in_pile_area(item.xyz, PILE_MARGIN):
            k = (s.bags if key == "bags" else s.objects).index(item)
            raise ScenarioError(
                f"field '{key}[{k}].xyz': {item.name!r} is drawn at ({item.xyz[0]:.3f}, "
                f"{item.xyz[1]:.3f}), outside the pile area ({pile_area_text()}) grown by "
                f"{PILE_MARGIN} m, where it would count as taken off already"
            )
    _check_spawn(s)
    _check_object_spawn(s)
    check_walls(s)


def _check_spawn(s: Scenario) -> None:
    """Rejects bags whose spawn boxes (size at xyz, rpy_deg) reach into the table or into each
    other deeper than SPAWN_OVERLAP_TOLERANCE."""
    c, R, h = geom.box_frames(
        [b.size for b in s.bags], [b.xyz for b in s.bags], [b.rpy_deg for b in s.bags]
    )
    tol = SPAWN_OVERLAP_TOLERANCE
    allowed = f"allowed: at most {tol * 1e3:.0f} mm"
    low = geom.lowest_z(c, R, h)
    for k in np.flatnonzero(low < -tol)[:1]:
        raise ScenarioError(
            f"field 'bags[{k}].xyz': bag {s.bags[k].name!r} spawns {-low[k] * 1e3:.0f} mm into "
            f"the table (its box, size {s.bags[k].size} at rpy_deg {s.bags[k].rpy_deg}, "
            f"reaches z = {low[k]:.3f} m); {allowed}"
        )
    i, j, depth = geom.box_penetration(c, R, h)
    bad = np.flatnonzero(depth > tol)
    if len(bad):
        a, b, d = int(i[bad[0]]), int(j[bad[0]]), float(depth[bad[0]])
        more = f" (and {len(bad) - 1} more pairs)" if len(bad) > 1 else ""
        raise ScenarioError(
            f"fields 'bags[{a}].xyz' and 'bags[{b}].xyz': bags {s.bags[a].name!r} and "
            f"{s.bags[b].name!r} spawn {d * 1e3:.0f} mm inside each other{more} (their boxes: "
            f"size at xyz, rpy_deg); {allowed}: move one aside, or up onto the other"
        )


def _check_object_spawn(s: Scenario) -> None:
    """Each object's collision pieces (models.meshes.convex_pieces, what the station adds) at
    its spawn pose: no larger than the pile area (a mesh in millimetres would be), and no
    deeper than SPAWN_OVERLAP_TOLERANCE into the table or into a bag's spawn box."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from pile_retrieval.models.meshes import MeshError, convex_pieces

    if not s.objects:
        return
    tol = SPAWN_OVERLAP_TOLERANCE
    allowed = f"allowed: at most {tol * 1e3:.0f} mm"
    span = math.hypot(PILE_X[1] - PILE_X[0], PILE_Y[1] - PILE_Y[0])
    c, R, h = geom.box_frames(
        [b.size for b in s.bags], [b.xyz for b in s.bags], [b.rpy_deg for b in s.bags]
    )
    for k, o in enumerate(s.objects):
        where = f"objects[{k}]"
        try:
            pieces = convex_pieces(s.object_spec(o.name).mesh)
        except MeshError as e:  # its text names the copy Drake renders: name the spec instead
            raise ScenarioError(
                f"field '{where}.spec': {o.spec}: field 'mesh': {str(e).split(': ', 1)[-1]}"
            ) from None
        X = RigidTransform(RollPitchYaw(np.radians(o.rpy_deg)), o.xyz).GetAsMatrix4()
        p = np.vstack(pieces) @ X[:3, :3].T + X[:3, 3]
        size = p.max(axis=0) - p.min(axis=0)
        if np.linalg.norm(size) > span:
            raise ScenarioError(
                f"field '{where}.spec': object {o.name!r} is {size[0]:.3g} x {size[1]:.3g} x "
                f"{size[2]:.3g} m, larger than the pile area ({span:.2f} m across): meshes are "
                f"in metres (is {o.spec} in millimetres?)"
            )
        if p[:, 2].min() < -tol:
            raise ScenarioError(
                f"field '{where}.xyz': object {o.name!r} spawns {-p[:, 2].min() * 1e3:.0f} mm "
                f"into the table (its collision pieces at xyz {o.xyz}, rpy_deg {o.rpy_deg} reach "
                f"z = {p[:, 2].min():.3f} m); {allowed}: raise it"
            )
        for j in range(len(s.bags)):
            local = np.abs((p - c[j]) @ R[j])
            depth = float(np.max(np.min(h[j] - local, axis=1), initial=-np.inf))
            if depth > tol:
                raise ScenarioError(
                    f"fields '{where}.xyz' and 'bags[{j}].xyz': object {o.name!r} and bag "
                    f"{s.bags[j].name!r} spawn {depth * 1e3:.0f} mm inside each other; "
                    f"{allowed}: move one aside, or up onto the other"
                )


def _check_place_drop(s: Scenario) -> None:
    """The place and the drop: within reach, and clear of the pile area and of each other."""
    for key in ("place", "drop"):
        p = getattr(s, key)
        _vec(p, 3, key)
        if not _reach_ok(p):
            raise ScenarioError(
                f"field '{key}' {p} is out of the arm's reach (horizontal distance from the "
                f"base >= {REACH_MIN_XY} m, distance from the shoulder <= {REACH_MAX} m, "
                f"z in [{REACH_Z[0]}, {REACH_Z[1]}])"
            )
    if in_pile_area(s.place, PILE_MARGIN):
        raise ScenarioError(
            f"field 'place' {s.place} lies in the pile area ({pile_area_text()}) or within "
            f"{PILE_MARGIN} m of it, where a bag counts as still in the pile; allowed: outside"
        )
    hx, hy = (0.5 * w + BIN_WALL_THICKNESS for w in BIN_INNER)
    grid = geom.pile_grid()
    if np.any((abs(grid[:, 0] - s.drop[0]) <= hx) & (abs(grid[:, 1] - s.drop[1]) <= hy)):
        raise ScenarioError(
            f"field 'drop' {s.drop}: the drop bin around it ({2 * hx:.2f} x {2 * hy:.2f} m) "
            f"would stand in the pile area ({pile_area_text()}); allowed: a drop whose bin "
            f"clears the pile area"
        )
    r = _target_half_extent(s)
    if abs(s.place[0] - s.drop[0]) <= hx + r and abs(s.place[1] - s.drop[1]) <= hy + r:
        raise ScenarioError(
            f"fields 'place' {s.place} and 'drop' {s.drop}: the target set down at the place "
            f"would lie in or on the drop bin ({2 * hx:.2f} x {2 * hy:.2f} m around the drop); "
            f"allowed: a place at least {r:.2f} m clear of the bin"
        )


def _target_half_extent(s: Scenario) -> float:
    """Half the largest horizontal extent of the target (a bag's size, an object's mesh), m."""
    if s.target_is_object:
        from pile_retrieval.models.meshes import read_mesh

        V, _ = read_mesh(s.object_spec(s.target).mesh)
        return 0.5 * float(max(np.ptp(V[:, :2], axis=0)))
    return 0.5 * max(s.target_bag.size[:2])


def _check_station_limits(c: StationConfig) -> None:
    """Station values check_station_config lets through that Drake or the bag models refuse
    (or take hours over) when the station is built."""
    b, f = c.bag, c.fem_bag
    step = f"{MIN_TIME_STEP:g} .. 0.02 s (a smaller step takes days of CPU per episode)"
    limits = (
        ("time_step", MIN_TIME_STEP <= c.time_step, step),
        ("fem_time_step", MIN_TIME_STEP <= c.fem_time_step, step),
        ("settle_time", c.settle_time <= MAX_SETTLE_S, f"0 .. {MAX_SETTLE_S:g} s"),
        ("iiwa_kp", all(v >= 0 for v in c.iiwa_kp), "7 gains >= 0"),
        ("iiwa_kd", all(v >= 0 for v in c.iiwa_kd), "7 gains >= 0"),
        ("gripper_force_limit", c.gripper_force_limit > 0, "a force > 0 N"),
        ("bag.cells", b.cells <= 50, "an integer in 1 .. 50"),
        ("bag.hinge_limit_deg", 0 <= b.hinge_limit_deg <= 180, "0 .. 180 degrees"),
        (
            "bag.in_plane_limit_deg",
            MAX_BEND_DEG <= b.in_plane_limit_deg <= 180,
            f"{MAX_BEND_DEG:g} .. 180 degrees (a bag's bend_deg may be up to {MAX_BEND_DEG:g})",
        ),
        (
            "bag.knuckle_mass_fraction",
            0 < b.knuckle_mass_fraction and (b.cells - 1) * b.knuckle_mass_fraction < 1,
            "a fraction > 0 that leaves the cells a share of the mass: (bag.cells - 1) x it < 1",
        ),
        (
            "bag.sphere_spacing",
            0.1 <= b.sphere_spacing <= 10,
            "0.1 .. 10 sphere radii (smaller builds tens of thousands of spheres per bag)",
        ),
        ("fem_bag.divisions", max(f.divisions) <= 50, "three integers in 1 .. 50"),
        ("fem_bag.youngs_modulus", f.youngs_modulus > 0, "a number > 0 Pa"),
        ("fem_bag.poissons_ratio", 0 <= f.poissons_ratio < 0.5, "0 <= value < 0.5"),
    )
    _refuse_outside("station", c, limits)


def _check_supervisor_limits(s: Scenario) -> None:
    """Supervisor values check_supervisor_params lets through that make an episode run for
    days: an update period that is hardly longer than nothing, settles and timeouts of hours,
    action budgets no pile needs."""
    p = s.supervisor
    settle = f"0 .. {MAX_SETTLE_S:g} s"
    limits = (
        (
            "period",
            MIN_PERIOD <= p.period <= MAX_PERIOD,
            f"{MIN_PERIOD:g} .. {MAX_PERIOD:g} s (each period runs the supervisor once)",
        ),
        ("settle_s", p.settle_s <= MAX_SETTLE_S, settle),
        ("between_s", p.between_s <= MAX_SETTLE_S, settle),
        (
            "pick_timeout_s",
            p.pick_timeout_s <= MAX_PICK_TIMEOUT_S,
            f"0 .. {MAX_PICK_TIMEOUT_S:g} s",
        ),
        ("max_actions", p.max_actions <= MAX_ACTIONS, f"an integer in 1 .. {MAX_ACTIONS}"),
    )
    _refuse_outside("supervisor", p, limits)


def _refuse_outside(prefix: str, config, limits) -> None:
    """Raises ScenarioError "field '<prefix>.<name>' is <value>; allowed: <allowed>" for the
    first (name, ok, allowed) of `limits` that is not ok (name: a dotted path in `config`)."""
    for name, ok, allowed in limits:
        if not ok:
            value = short_repr(attrgetter(name)(config))
            raise ScenarioError(f"field '{prefix}.{name}' is {value}; allowed: {allowed}")
