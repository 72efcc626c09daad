"""Household objects for the task-oriented grasp metric: mesh generator and spec loader.

Object frame O: metres, z up, the object rests on the plane z = 0, the origin on its vertical
axis (mugs, bottles) or under its handle (drill).

Each object is an OBJ mesh plus a spec YAML beside it:

    name: mug_a
    mesh: mug_a.obj          # relative to the spec file
    mass: 0.3
    color: [0.9, 0.9, 0.9]
    tasks:                   # thesis Table 4.1: which part each task grasps
      pour:     {part: {center: [...], size: [...]}, approach: {axis: [-1, 0, 0], cone_deg: 30}}
      handover: {part: {center: [...], size: [...]}, approach: {axis: [0, 0, -1], cone_deg: 30}}

`part` is a box in O (centre, full edge lengths) that holds the contact points of the task (the
shipped specs use the grip region of the part: the middle of a handle, the rim away from it);
`approach` is the direction the gripper moves in as it closes on the object, and the spread
of demonstrated approaches around it.

`load_object_spec` refuses, in one line naming the file and the field, a key given twice in
one mapping (models/strict_yaml.py), unknown fields at every level, missing ones, a mesh that
is not there or holds no triangles (any format Open3D reads: OBJ, PLY, STL, OFF, glTF), and a
part box outside the mesh's bounds. Drake's renderer needs
an OBJ with vertex normals: any other mesh is loaded through a copy with them
(models/meshes.render_mesh).

Generate the shipped set with `python -m models.household [--out models/objects]`.
"""

# NOTE: no `from __future__ import annotations` here: it breaks pydrake's yaml_load_typed.

import argparse
import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_typed

from pile_retrieval.models.meshes import MESH_SUFFIXES, MeshError, read_mesh, render_mesh
from pile_retrieval.models.strict_yaml import YamlError, load_yaml, short_repr

OBJECTS_DIR = Path(__file__).resolve().parent / "objects"


class SpecError(ValueError):
    """A spec that cannot be used; the message names the file and the field."""


# ---------------------------------------------------------------------------------------------
# Spec dataclasses (loadable with yaml_load_typed).


@dataclass
class PartBox:
    # Centre of the part box in the object frame O, metres.
    center: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Full edge lengths of the box along O's x, y, z, metres; all must be > 0.
    size: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class Approach:
    # Direction (in O) the gripper moves in as it closes on the object; normalised on load.
    axis: list[float] = field(default_factory=lambda: [0.0, 0.0, -1.0])
    # Half-angle of the cone of demonstrated approach directions around `axis`, degrees.
    cone_deg: float = 30.0


@dataclass
class TaskSpec:
    # The object part this task grasps.
    part: PartBox = field(default_factory=PartBox)
    # How the gripper comes in.
    approach: Approach = field(default_factory=Approach)


@dataclass
class ObjectSpec:
    # Unique object name (used in result tables).
    name: str = ""
    # Mesh file, relative to the spec file (resolved to an absolute path on load).
    mesh: str = ""
    # Mass, kg.
    mass: float = 0.3
    # RGB in [0, 1].
    color: list[float] = field(default_factory=lambda: [0.8, 0.8, 0.8])
    # Task name -> part and approach.
    tasks: dict[str, TaskSpec] = field(default_factory=dict)

    def task(self, name: str) -> TaskSpec:
        if name not in self.tasks:
            raise SpecError(
                f"object '{self.name}': unknown task '{name}' "
                f"(allowed: {', '.join(sorted(self.tasks))})"
            )
        return self.tasks[name]


_TOP_FIELDS = {f.name for f in dataclasses.fields(ObjectSpec)}
_TASK_FIELDS = {f.name for f in dataclasses.fields(TaskSpec)}
_PART_FIELDS = {f.name for f in dataclasses.fields(PartBox)}
_APPROACH_FIELDS = {f.name for f in dataclasses.fields(Approach)}


def _is_number(v) -> bool:
    """A finite int or float (not a bool: YAML's yes/no are not numbers)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an int beyond float range
        return False


def _mapping(path, value, where: str, allowed: set, required=()) -> dict:
    """`value` as a mapping with only `allowed` fields and every `required` one; `where` is its
    field path ('' at the top level)."""
    name = f"field '{where}'" if where else "the top level"
    if not isinstance(value, dict):
        raise SpecError(
            f"{path}: {name} must be a mapping with fields {', '.join(sorted(allowed))}, "
            f"got {short_repr(value)}"
        )
    for key in value:
        if key not in allowed:
            key_path = f"{where}.{key}" if where else str(key)
            raise SpecError(
                f"{path}: unknown field '{key_path}' (allowed: {', '.join(sorted(allowed))})"
            )
    for key in required:
        if key not in value:
            raise SpecError(f"{path}: missing field '{where + '.' if where else ''}{key}'")
    return value


def _vec3(path, v, where: str) -> list:
    if not (isinstance(v, list) and len(v) == 3 and all(_is_number(x) for x in v)):
        raise SpecError(f"{path}: {where} must be a list of 3 finite numbers, got {short_repr(v)}")
    return [float(x) for x in v]


def _check_task(path, tname, t) -> dict:
    """The raw task `tname`, checked, its numbers made floats."""
    where = f"tasks.{tname}"
    _mapping(path, t, where, _TASK_FIELDS, required=("part", "approach"))
    part = _mapping(path, t["part"], f"{where}.part", _PART_FIELDS, required=("center", "size"))
    for key in ("center", "size"):
        part[key] = _vec3(path, part[key], f"{where}.part.{key}")
    if min(part["size"]) <= 0.0:
        raise SpecError(
            f"{path}: {where}.part.size must be > 0 on every axis (empty part box), "
            f"got {part['size']}"
        )
    app = _mapping(path, t["approach"], f"{where}.approach", _APPROACH_FIELDS, required=("axis",))
    app["axis"] = _vec3(path, app["axis"], f"{where}.approach.axis")
    if np.linalg.norm(app["axis"]) < 1e-9:
        raise SpecError(f"{path}: {where}.approach.axis must be non-zero")
    if "cone_deg" in app:
        c = app["cone_deg"]
        if not (_is_number(c) and 0.0 <= c <= 90.0):
            raise SpecError(
                f"{path}: {where}.approach.cone_deg must be a number in [0, 90], "
                f"got {short_repr(c)}"
            )
        app["cone_deg"] = float(c)
    return t


def _check_top(path, raw) -> dict:
    """The raw spec's top-level fields, checked (tasks left to _check_task)."""
    _mapping(path, raw, "", _TOP_FIELDS, required=("name", "mesh", "tasks"))
    for key in ("name", "mesh"):
        if not (isinstance(raw[key], str) and raw[key].strip()):
            raise SpecError(
                f"{path}: field '{key}' must be a non-empty string, got {short_repr(raw[key])}"
            )
    if Path(raw["mesh"]).suffix.lower() not in MESH_SUFFIXES:
        raise SpecError(
            f"{path}: field 'mesh' must name a mesh file ({', '.join(MESH_SUFFIXES)}), "
            f"got {raw['mesh']!r}"
        )
    if "mass" in raw:
        if not (_is_number(raw["mass"]) and raw["mass"] > 0):
            raise SpecError(
                f"{path}: field 'mass' must be a positive number, got {short_repr(raw['mass'])}"
            )
        raw["mass"] = float(raw["mass"])
    if "color" in raw:
        c = raw["color"]
        if not (
            isinstance(c, list)
            and len(c) in (3, 4)
            and all(_is_number(x) and 0 <= x <= 1 for x in c)
        ):
            raise SpecError(
                f"{path}: field 'color' must be 3 numbers in [0, 1], got {short_repr(c)}"
            )
        raw["color"] = [float(x) for x in c][:3]
    tasks = raw["tasks"]
    if not isinstance(tasks, dict) or len(tasks) == 0:
        raise SpecError(
            f"{path}: field 'tasks' must map task names to {{part, approach}}, "
            f"got {short_repr(tasks)}"
        )
    for tname in tasks:
        if not (isinstance(tname, str) and tname.strip()):
            raise SpecError(
                f"{path}: field 'tasks': task names must be non-empty strings, "
                f"got {short_repr(tname)}"
            )
    return raw


def _check_mesh(path, spec: ObjectSpec) -> None:
    """The mesh file exists and holds a triangle mesh; every task's part box overlaps its
    bounds. spec.mesh becomes its absolute path (that of a copy Drake renders when it has no
    normals or is not an OBJ: models/meshes.render_mesh)."""
    try:
        mesh = (path.parent / spec.mesh).resolve()
        found = mesh.is_file()
    except (OSError, ValueError):  # a name too long, or holding a NUL
        mesh, found = path.parent / spec.mesh, False
    if not found:
        raise SpecError(f"{path}: field 'mesh': file '{spec.mesh}' not found (looked at {mesh})")
    try:
        V, _ = read_mesh(mesh)
    except MeshError as e:
        raise SpecError(f"{path}: field 'mesh': {e}") from None
    lo, hi = V.min(axis=0), V.max(axis=0)
    for tname, t in spec.tasks.items():
        c, h = np.asarray(t.part.center), 0.5 * np.asarray(t.part.size)
        if np.any(c + h < lo) or np.any(c - h > hi):
            bounds = ", ".join(f"{a} {low:.3f}..{up:.3f}" for a, low, up in zip("xyz", lo, hi))
            raise SpecError(
                f"{path}: tasks.{tname}.part lies outside the mesh's bounds ({bounds} m): "
                f"its box (center {t.part.center}, size {t.part.size}) holds none of the object"
            )
    spec.mesh = str(render_mesh(mesh))


def load_object_spec(path) -> ObjectSpec:
    """Loads and checks one spec file; every problem is one SpecError line naming file and field."""
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"{path}: spec file not found")
    try:
        raw = load_yaml(path.read_text(errors="replace"))
    except YamlError as e:
        raise SpecError(f"{path}: {e}") from None
    raw = _check_top(path, raw)
    for tname, t in raw["tasks"].items():
        _check_task(path, tname, t)
    try:
        spec = yaml_load_typed(schema=ObjectSpec, data=yaml.safe_dump(raw))
    except Exception as e:  # the raw checks above should make this unreachable
        raise SpecError(f"{path}: {str(e).splitlines()[0]}") from None
    _check_mesh(path, spec)
    for t in spec.tasks.values():
        a = np.asarray(t.approach.axis, float)
        t.approach.axis = list(a / np.linalg.norm(a))
    return spec


_LOADED = {}


def load_object_spec_once(path) -> ObjectSpec:
    """load_object_spec, once per file (specs are small and never change during a run)."""
    if path not in _LOADED:
        _LOADED[path] = load_object_spec(path)
    return _LOADED[path]


def load_object_dir(directory) -> list[ObjectSpec]:
    """All specs (*.yaml) of a directory, sorted by name; each object needs >= 2 tasks."""
    directory = Path(directory)
    if not directory.is_dir():
        raise SpecError(f"{directory}: objects directory not found")
    paths = sorted(directory.glob("*.yaml"))
    specs = [load_object_spec(p) for p in paths]
    if not specs:
        raise SpecError(f"{directory}: no *.yaml object specs found")
    first = {}
    for p, spec in zip(paths, specs):  # results are keyed by name: one name, one object
        if spec.name in first:
            raise SpecError(
                f"{p}: field 'name': {spec.name!r} names the object of "
                f"{first[spec.name]} already; names must differ"
            )
        first[spec.name] = p
    return specs


# ---------------------------------------------------------------------------------------------
# Mesh generation (vectorised numpy; meshes are a few thousand triangles).


def _ring_strip_faces(rows, cols):
    """Triangles joining a (rows x cols) grid of vertices, row-major, whose columns wrap around
    (rings stacked along a path): two triangles per quad."""
    k, s = np.meshgrid(np.arange(rows - 1), np.arange(cols), indexing="ij")
    a = k * cols + s
    b = k * cols + (s + 1) % cols
    c = (k + 1) * cols + (s + 1) % cols
    d = (k + 1) * cols + s
    return np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )


def _lathe(profile, segments=48, sx=1.0, sy=1.0):
    """Surface of revolution of a (r, z) polyline about z; x and y scaled by sx, sy (ovals)."""
    profile = np.asarray(profile, float)
    K = len(profile)
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    r, z = profile[:, 0][:, None], profile[:, 1][:, None]
    V = np.stack(
        [sx * r * np.cos(phi), sy * r * np.sin(phi), np.repeat(z, segments, axis=1)], axis=-1
    ).reshape(-1, 3)
    return V, _ring_strip_faces(K, segments)


def _tube_arc(center, major, minor, phi0, phi1, n_phi=24, n_theta=16):
    """Arc of a torus in the x-z plane (a mug handle): centre, major/minor radius, angle range."""
    phi = np.linspace(phi0, phi1, n_phi)
    th = np.linspace(0.0, 2 * np.pi, n_theta, endpoint=False)
    P, T = np.meshgrid(phi, th, indexing="ij")
    rr = major + minor * np.cos(T)
    V = np.stack([rr * np.cos(P), minor * np.sin(T), rr * np.sin(P)], -1).reshape(
        -1, 3
    ) + np.asarray(center)
    return V, _ring_strip_faces(n_phi, n_theta)


def box_mesh(lo, hi):
    """Closed axis-aligned box mesh (V, F) from corner lo to corner hi; V in x, y, z bit order."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    V = lo + corners * (hi - lo)
    F = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    return V, F


def _cylinder_x(x0, x1, radius, center_yz, segments=32):
    """Closed cylinder along x (drill body, chuck, bit)."""
    prof = [(0.0, x0), (radius, x0), (radius, x1), (0.0, x1)]
    V, F = _lathe(prof, segments)
    V = V[:, [2, 0, 1]] + np.array([0.0, center_yz[0], center_yz[1]])  # lathe z -> x
    return V, F


def _merge(parts):
    Vs, Fs, off = [], [], 0
    for V, F in parts:
        Vs.append(V)
        Fs.append(F + off)
        off += len(V)
    V, F = np.concatenate(Vs), np.concatenate(Fs)
    area2 = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    return V, F[area2 > 1e-12]


def write_obj(path, V, F):
    """OBJ with per-vertex normals (area-weighted), which Drake's renderer uses for shading."""
    N = np.zeros_like(V)
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    for i in range(3):
        np.add.at(N, F[:, i], fn)
    N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-12)
    lines = ["# generated by models/household.py"]
    lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in V]
    lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in N]
    lines += [f"f {a}//{a} {b}//{b} {c}//{c}" for a, b, c in F + 1]
    Path(path).write_text("\n".join(lines) + "\n")


def mug(radius, height, handle_major, handle_minor=0.006, wall=0.004):
    """Open mug: outer wall, rim, inner wall and bottom; a handle arc on +x. Returns V, F, tasks."""
    R, H = radius, height
    prof = [
        (0.0, 0.0),
        (R * 0.92, 0.0),
        (R, 0.006),
        (R, H),
        (R - wall, H),
        (R - wall, 0.008),
        (0.0, 0.008),
    ]
    zc = 0.52 * H
    body = _lathe(prof, 48)
    handle = _tube_arc(
        [R - 0.003, 0.0, zc], handle_major, handle_minor, -np.pi / 2 + 0.15, np.pi / 2 - 0.15
    )
    V, F = _merge([body, handle])
    reach = R - 0.003 + handle_major + handle_minor  # outermost x of the handle
    tasks = {
        # Thesis Table 4.1: pour -> handle; the gripper comes from the handle side moving in -x.
        "pour": {
            "part": {
                "center": [R + 0.5 * (reach - R) + 0.003, 0.0, zc],
                "size": [reach - R + 0.004, 2 * handle_minor + 0.008, 1.2 * handle_major],
            },
            "approach": {"axis": [-1.0, 0.0, 0.0], "cone_deg": 30.0},
        },
        # handover -> rim, top grasp (anywhere round it: what part of the rim the hand takes is
        # not a matter of the part, and no local registration tells one side from another).
        "handover": {
            "part": {
                "center": [0.0, 0.0, H - 0.008],
                "size": [2 * R + 0.006, 2 * R + 0.006, 0.018],
            },
            "approach": {"axis": [0.0, 0.0, -1.0], "cone_deg": 30.0},
        },
    }
    return V, F, tasks


def shampoo_bottle(half_x, half_y, height, cap_height):
    """Oval bottle (thin along x) with shoulders, a neck and an oval flip cap."""
    H, hc = height, cap_height
    neck_r = 0.55  # of the body radius, as a fraction (oval neck)
    prof = [
        (0.0, 0.0),
        (0.92, 0.0),
        (1.0, 0.008),
        (1.0, 0.78 * H),
        (0.85, 0.9 * H),
        (neck_r, 0.97 * H),
        (neck_r, H),
        (0.0, H),
    ]
    body = _lathe(prof, 48, sx=half_x, sy=half_y)
    cap_prof = [(0.0, H), (1.0, H), (1.0, H + hc - 0.004), (0.85, H + hc), (0.0, H + hc)]
    cap = _lathe(cap_prof, 32, sx=neck_r * half_x * 1.05, sy=neck_r * half_y * 0.9)
    V, F = _merge([body, cap])
    cap_hx, cap_hy = neck_r * half_x * 1.05, neck_r * half_y * 0.9
    tasks = {
        # Thesis Table 4.1: squeeze -> body, side grasp (from the narrow +y edge, jaws on the wide
        # faces).
        "squeeze": {
            "part": {
                "center": [0.0, 0.5 * half_y + 0.002, 0.42 * H],
                "size": [2 * half_x + 0.006, half_y + 0.006, 0.3 * H],
            },
            "approach": {"axis": [0.0, -1.0, 0.0], "cone_deg": 30.0},
        },
        # handover -> top, top grasp on the cap.
        "handover": {
            "part": {
                "center": [0.0, 0.0, H + 0.5 * hc],
                "size": [2 * cap_hx + 0.006, 2 * cap_hy + 0.006, hc + 0.01],
            },
            "approach": {"axis": [0.0, 0.0, -1.0], "cone_deg": 30.0},
        },
    }
    return V, F, tasks


def drill(scale=1.0):
    """Cordless drill: battery base, handle, horizontal body along +x, chuck and bit."""
    s = scale
    zb = 0.175 * s  # body axis height
    rb = 0.03 * s  # body radius
    parts = [
        box_mesh([-0.055 * s, -0.037 * s, 0.0], [0.035 * s, 0.037 * s, 0.035 * s]),  # battery
        box_mesh([-0.030 * s, -0.016 * s, 0.035 * s], [0.010 * s, 0.016 * s, zb]),  # handle
        box_mesh([0.010 * s, -0.005 * s, 0.120 * s], [0.022 * s, 0.005 * s, 0.140 * s]),  # trigger
        _cylinder_x(-0.075 * s, 0.085 * s, rb, (0.0, zb)),  # body
        _cylinder_x(0.085 * s, 0.125 * s, 0.018 * s, (0.0, zb)),  # chuck
        _cylinder_x(0.125 * s, 0.175 * s, 0.004 * s, (0.0, zb)),  # bit
    ]
    V, F = _merge(parts)
    tasks = {
        # Thesis Table 4.1: drill -> handle, the hand comes from behind (moving in +x).
        "drill": {
            "part": {
                "center": [-0.010 * s, 0.0, 0.095 * s],
                "size": [0.046 * s, 0.038 * s, 0.06 * s],
            },
            "approach": {"axis": [1.0, 0.0, 0.0], "cone_deg": 30.0},
        },
        # handover -> top of the body, top grasp.
        "handover": {
            "part": {
                "center": [0.0, 0.0, zb + rb - 0.004],
                "size": [0.08 * s, 0.04 * s, 0.016 * s],
            },
            "approach": {"axis": [0.0, 0.0, -1.0], "cone_deg": 30.0},
        },
    }
    return V, F, tasks


# The shipped set: 3 mugs, 3 shampoo bottles, 1 drill (thesis Fig. 4.1), sizes varying within a
# class.
CATALOG = {
    "mug_a": (mug, dict(radius=0.040, height=0.095, handle_major=0.030), 0.30, [0.92, 0.92, 0.90]),
    "mug_b": (mug, dict(radius=0.045, height=0.105, handle_major=0.034), 0.35, [0.80, 0.25, 0.20]),
    "mug_c": (mug, dict(radius=0.036, height=0.085, handle_major=0.026), 0.25, [0.25, 0.45, 0.75]),
    "shampoo_a": (
        shampoo_bottle,
        dict(half_x=0.022, half_y=0.038, height=0.17, cap_height=0.025),
        0.35,
        [0.30, 0.60, 0.85],
    ),
    "shampoo_b": (
        shampoo_bottle,
        dict(half_x=0.020, half_y=0.033, height=0.15, cap_height=0.022),
        0.30,
        [0.95, 0.75, 0.30],
    ),
    "shampoo_c": (
        shampoo_bottle,
        dict(half_x=0.025, half_y=0.042, height=0.19, cap_height=0.028),
        0.45,
        [0.40, 0.75, 0.45],
    ),
    "drill": (drill, dict(scale=1.0), 1.3, [0.85, 0.55, 0.10]),
}


# Mugs of proportions unlike the shipped three (random_mugs): radius, height, handle major and
# minor radius drawn uniformly from these ranges (m), kept where their proportions (radius /
# 2 cm, height / 4 cm, handle / 2 cm in one space) lie at least RANDOM_MUG_APART from every
# shipped mug's and from each other's.
RANDOM_MUG_RANGES = {
    "radius": (0.030, 0.050),
    "height": (0.080, 0.120),
    "handle_major": (0.018, 0.040),
    "handle_minor": (0.0045, 0.0075),
}
RANDOM_MUG_APART = 0.35
# The shipped mugs' masses, kg: a heavier one (0.43 kg for 5 x 11 cm) held by its handle
# turned in the pads on the way and fell over where it was set down.
RANDOM_MUG_MASS = (0.25, 0.35)
RANDOM_MUG_COLORS = ([0.92, 0.92, 0.90], [0.80, 0.25, 0.20])  # a pile's bags are neither


def _mug_proportions(kw) -> np.ndarray:
    return np.array([kw["radius"] / 0.02, kw["height"] / 0.04, kw["handle_major"] / 0.02])


def random_mugs(seed: int, n: int = 6) -> dict:
    """n mugs {name: CATALOG entry} drawn from numpy.random.default_rng(seed) (module
    constants above), named mug_<seed>_<k>; masses follow the wall's area (mug_a's 0.30 kg
    for its 4 x 9.5 cm) within RANDOM_MUG_MASS, colors alternate between
    RANDOM_MUG_COLORS."""
    rng = np.random.default_rng(seed)
    taken = [_mug_proportions(kw) for fn, kw, _, _ in CATALOG.values() if fn is mug]
    out: dict = {}
    while len(out) < n:
        kw = {k: round(float(rng.uniform(*r)), 4) for k, r in RANDOM_MUG_RANGES.items()}
        p = _mug_proportions(kw)
        if min(np.linalg.norm(p - q) for q in taken) < RANDOM_MUG_APART:
            continue
        taken.append(p)
        area = kw["radius"] * kw["height"] / (0.04 * 0.095)
        mass = round(float(np.clip(0.30 * area, *RANDOM_MUG_MASS)), 2)
        color = RANDOM_MUG_COLORS[len(out) % 2]
        out[f"mug_{seed}_{len(out)}"] = (mug, kw, mass, list(color))
    return out


def _round(x):
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_round(v) for v in x]
    if isinstance(x, float):
        return round(x, 4)
    return x


def generate(out_dir=OBJECTS_DIR, catalog=None, origin: str = ""):
    """Writes <name>.obj and <name>.yaml for every entry of catalog (CATALOG by default);
    returns the spec paths. origin: how the entries were drawn, for the files' first line."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, (fn, kw, mass, color) in (CATALOG if catalog is None else catalog).items():
        V, F, tasks = fn(**kw)
        write_obj(out_dir / f"{name}.obj", V, F)
        spec = {
            "name": name,
            "mesh": f"{name}.obj",
            "mass": mass,
            "color": color,
            "tasks": _round(tasks),
        }
        text = yaml.safe_dump(spec, sort_keys=False, default_flow_style=None, width=200)
        (out_dir / f"{name}.yaml").write_text(
            f"# generated by models/household.py ({fn.__name__} {kw}){origin}\n" + text
        )
        paths.append(out_dir / f"{name}.yaml")
        print(f"{name}: {len(V)} vertices, {len(F)} triangles")
    return paths


_PILE_BAGS = (  # name, color: the bags of the shipped mug_pour.yaml pile
    ("green", [0.10, 0.65, 0.20]),
    ("cyan", [0.10, 0.70, 0.75]),
    ("purple", [0.55, 0.20, 0.70]),
    ("blue", [0.10, 0.25, 0.80]),
    ("orange", [0.95, 0.55, 0.10]),
    ("yellow", [0.90, 0.80, 0.10]),
)


def mug_task_pile(name: str, spec: str, kw: dict, task: str, side: int, header: str) -> str:
    """Scenario YAML of the mug_pour.yaml pile laid around a mug of proportions kw (mug()'s
    arguments): the mug at (0.6, 0) with its handle towards side * y_W, a bag lying over the
    handle's outer half on another beyond it, a stack on the far side of the rim with a bag
    leaning from it onto the rim, a bag beside it towards the robot. spec: the object file
    relative to the scenario; header: the comment lines that open the file."""
    R, H = kw["radius"], kw["height"]
    handle_top = 0.52 * H + kw["handle_major"] + kw.get("handle_minor", 0.006)
    xyz = {
        "green": (0.600, side * (R + 0.090), 0.021),
        "cyan": (0.600, -side * (R + 0.085), 0.021),
        "purple": (0.600 - R - 0.095, 0.0, 0.021),
        "blue": (0.600, side * (R + 0.055), max(handle_top + 0.021, 0.066)),
        "orange": (0.600, -side * (R + 0.085), 0.062),
        "yellow": (0.600, -side * (R + 0.030), max(H + 0.035, 0.105)),
    }
    bags = [
        f"  - {{name: {n}, color: {c}, size: [0.14, 0.085, 0.04], mass: 0.12, "
        f"xyz: [{xyz[n][0]:.3f}, {xyz[n][1]:.3f}, {xyz[n][2]:.3f}], "
        f"rpy_deg: [0, 0, {90 if n == 'purple' else 0}]}}"
        for n, c in _PILE_BAGS
    ]
    lines = [
        *(f"# {h}" for h in header.splitlines()),
        f"name: {name}",
        "bag_model: lumped",
        "seed: 0",
        "camera: {position: [0.60, 0.0, 0.95], look_at: [0.60, 0.0, 0.0], width: 640, "
        "height: 480, fov_y_deg: 45}",
        "target: mug",
        f"task: {task}",
        "place: [0.30, -0.45, 0.05]",
        "drop: [0.30, 0.45, 0.05]",
        "perturbation: {xy_std: 0.004, yaw_std_deg: 2.0}",
        "objects:",
        f"  - {{spec: {spec}, name: mug, xyz: [0.60, 0.0, 0.0], rpy_deg: [0, 0, {90 * side}]}}",
        "bags:",
        *bags,
    ]
    return "\n".join(lines) + "\n"


def generate_random_piles(seed: int, n: int, objects_dir, scenarios_dir) -> list:
    """random_mugs(seed, n) written into objects_dir, and one task pile each into
    scenarios_dir (mug_task_pile; pour and handover alternating, the handle to the left and
    the right in turn); returns the scenario paths."""
    objects_dir, scenarios_dir = Path(objects_dir), Path(scenarios_dir)
    scenarios_dir.mkdir(parents=True, exist_ok=True)
    mugs = random_mugs(seed, n)
    origin = (
        f", random_mugs(seed={seed}, n={n}): "
        f"python -m models.household --random-mugs {n} --seed {seed}"
    )
    generate(objects_dir, mugs, origin)
    out = []
    for k, (name, (_, kw, _, _)) in enumerate(mugs.items()):
        task = ("pour", "handover")[k % 2]
        side = (1, -1)[(k // 2) % 2]
        spec = Path(os.path.relpath(objects_dir / f"{name}.yaml", scenarios_dir)).as_posix()
        header = (
            f"A generated mug, {name} (random_mugs(seed={seed}, n={n}) in models/household.py:\n"
            f"radius {kw['radius']}, height {kw['height']}, handle {kw['handle_major']} / "
            f"{kw['handle_minor']} m), in the pile of mug_pour.yaml\n"
            f"laid around it; the task: {task}. Written by\n"
            f"python -m models.household --random-mugs {n} --seed {seed}."
        )
        path = scenarios_dir / f"{name}_{task}.yaml"
        path.write_text(mug_task_pile(f"{name}_{task}", spec, kw, task, side, header))
        out.append(path)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        default=None,
        help=f"directory the meshes and specs are written to (default: {OBJECTS_DIR}; with "
        "--random-mugs its folder mugs_<seed>, apart from the thesis's objects)",
    )
    ap.add_argument(
        "--random-mugs",
        type=int,
        default=0,
        help="instead: this many mugs of proportions unlike the shipped ones (random_mugs), "
        "each with a task pile written into --scenarios",
    )
    ap.add_argument("--seed", type=int, default=2812, help="seed of --random-mugs (%(default)s)")
    ap.add_argument(
        "--scenarios",
        default=str(OBJECTS_DIR.parent / "scenarios"),
        help="directory the --random-mugs piles are written to (default: %(default)s)",
    )
    args = ap.parse_args(argv)
    if args.random_mugs:
        out = args.out or OBJECTS_DIR / f"mugs_{args.seed}"
        for p in generate_random_piles(args.seed, args.random_mugs, out, args.scenarios):
            print(p)
        return
    for p in generate(args.out or OBJECTS_DIR):
        load_object_spec(p)


if __name__ == "__main__":
    main()
