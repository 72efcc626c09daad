"""The episode's Meshcat replay, recording.html: what happened, and what the robot saw.

A MeshcatVisualizer records the station's illustration geometry (the robot, lumped bags) as an
animation of transforms while the episode runs. `save_replay` then adds to the same recording,
before it is published and written as one self-contained HTML file:

- the perception of every decision, under /perception/decision_<k>/ (k as in episode.json and
  decision_<k>.png): "cloud", the segmented points colored by region (tab20, the colors of the
  step figures); "target_estimate", the target estimate T_e (yellow outline, or points);
  "best_bbox", the box to uncover *BBox (teal); "grasp", the chosen grasp's box (blue). Each
  group is drawn hidden and its "visible" property is animated: shown from its decision's time
  until the next decision's (the last one to the end). Overlays float LIFT above what they mark
  so that the bags' own surfaces do not hide them.
- FEM bags: Meshcat recordings animate transforms and properties but not SetObject, so the
  visualizer draws an FEM bag once, as it was at the end. A DeformableSampler (a side-branch
  system) keeps the bags' vertex positions at FEM_PERIOD; each bag's surface mesh is registered
  at every sample where it moved (by more than FEM_TOLERANCE) as its own object
  /fem_bags/<bag>/<i>, shown only until the next one, and the visualizer's static drawing is
  hidden (the workaround Drake's Meshcat documentation names).
- every push action that moved the arm (the supervisor's actions whose request is a
  PushRequest), under /pushes/action_<j> (j: its place in the actions, from 1, as episode.json's
  records): its path, an orange ribbon from the start along the direction for the distance at
  the push height, drawn hidden and shown by the animation from the push's t_start to t_end.
- a camera pose that frames the table and the pile.

Nothing here feeds the simulation: the sampler only reads the station's "deformable_positions".

Frames: W world (z up, table top z = 0).
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    GeometryConfigurationVector,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
)
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem

from pile_retrieval.diagrams.step_figures import BLUE, ORANGE, TEAL, YELLOW
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.push_action import PushRequest

PERCEPTION = "/perception"
FEM_BAGS = "/fem_bags"
PUSHES = "/pushes"
# Where the visualizer draws deformable geometry (its default prefix "visualizer").
VISUALIZER_DEFORMABLES = "/drake/visualizer/deformable_geometries"
# The replay's view: from above the far edge of the table, looking at the pile area's middle
# (the place and the drop bin stay in the picture), in W.
VIEW_CAMERA = np.array([1.3, -0.5, 1.0])
VIEW_TARGET = np.array([0.6, 0.0, 0.0])
# Vertical field of view of Meshcat's default camera, degrees.
VIEW_FOV_Y_DEG = 75.0
# Visualizer frame rate (the recording's frames per second), Hz.
REPLAY_RATE = 25.0
# FEM bags: sampling period of their vertices, s, and the least vertex motion since the last
# registered mesh that registers a new one, m.
FEM_PERIOD = 0.1
FEM_TOLERANCE = 0.002
# Overlays: height above what they mark, m; outline width, m; point size and spacing of the
# points kept of each region's cloud, m.
LIFT = 0.004
LINE_WIDTH = 0.005
POINT_SIZE = 0.005
CLOUD_SPACING = 0.004
# Width of a push path's ribbon, m.
PUSH_WIDTH = 0.008


# ---------------------------------------------------------------------------------------------
# Pure parts: schedules, colors, overlay geometry, FEM surfaces.


def view_pixel(p_W, width: int, height: int) -> np.ndarray:
    """(N, 2) pixel (column, row) where points p_W (N, 3) appear in a `width` x `height` window
    of the replay as it opens (the camera at VIEW_CAMERA looking at VIEW_TARGET, z up)."""
    f = VIEW_TARGET - VIEW_CAMERA
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r = r / np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(p_W, float).reshape(-1, 3) - VIEW_CAMERA
    focal = (height / 2) / np.tan(np.radians(VIEW_FOV_Y_DEG) / 2)
    depth = d @ f
    return np.column_stack(
        [width / 2 + focal * (d @ r) / depth, height / 2 - focal * (d @ u) / depth]
    )


def visibility_keyframes(starts: list) -> list:
    """The "visible" keyframes [(frame, visible), ...] of intervals that start at the
    nondecreasing frames `starts`: interval i is shown from starts[i] until starts[i + 1], the
    last one to the end of the animation. Hidden at frame 0 unless it starts there; an interval
    that is empty (the next one starts at the same frame) stays hidden."""
    out = []
    for i, s in enumerate(int(f) for f in starts):
        stop = int(starts[i + 1]) if i + 1 < len(starts) else None
        if stop is not None and stop <= s:
            out.append([(0, False)])
            continue
        keys = ([] if s == 0 else [(0, False)]) + [(s, True)]
        out.append(keys if stop is None else keys + [(stop, False)])
    return out


def interval_keyframes(intervals: list) -> list:
    """The "visible" keyframes [(frame, visible), ...] of each interval (start, stop) of
    frames: shown from start until stop (at least one frame), hidden before and after; hidden
    at frame 0 unless it starts there."""
    out = []
    for start, stop in intervals:
        s, e = int(start), max(int(stop), int(start) + 1)
        out.append(([] if s == 0 else [(0, False)]) + [(s, True), (e, False)])
    return out


def push_paths(actions: list) -> list:
    """[(j, path (2, 3) in W, t_start, t_end)] of the push actions among the supervisor's
    actions (ActionEntry: request, status) that moved the arm: j their place in `actions` from
    1, the path from the request's start along its direction for its distance."""
    out = []
    for j, a in enumerate(actions, start=1):
        req, st = a.request, a.status
        if not isinstance(req, PushRequest) or st.outcome == "unreachable":
            continue
        if not (np.isfinite(st.t_start) and np.isfinite(st.t_end)):
            continue
        p = np.asarray(req.p_W_start, float).reshape(3)
        d = np.asarray(req.direction, float).reshape(2)
        d = d / np.linalg.norm(d)
        out.append(
            (j, np.array([p, p + float(req.distance) * np.r_[d, 0.0]]), st.t_start, st.t_end)
        )
    return out


def region_colors(n: int) -> np.ndarray:
    """(n, 3) uint8 sRGB colors of regions 0..n-1: matplotlib's tab20, as the step figures."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    return np.array([[round(255 * v) for v in cmap(k % 20)[:3]] for k in range(n)], np.uint8)


def thin_xy(points, spacing: float) -> np.ndarray:
    """Indices of the points (N, 3) to keep so that at most one is left in every `spacing`
    square of the xy plane (the first one of each, in order)."""
    p = np.asarray(points, float).reshape(-1, 3)
    if not len(p) or spacing <= 0:
        return np.arange(len(p))
    cells = np.floor(p[:, :2] / spacing).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    return np.sort(first)


def region_cloud(region_points: list, spacing: float = CLOUD_SPACING, lift: float = LIFT) -> tuple:
    """(xyz (N, 3), rgb (N, 3) uint8 sRGB) of the regions' points (each (n_i, 3) in W),
    colored by region, thinned to one point per `spacing` square of each region (the camera
    sees a bag with many more points than a replay needs), lifted by `lift`."""
    pts = [np.asarray(p, float).reshape(-1, 3) for p in region_points]
    xyz = [p[thin_xy(p, spacing)] for p in pts]
    if not sum(len(p) for p in xyz):
        return np.zeros((0, 3)), np.zeros((0, 3), np.uint8)
    colors = region_colors(len(pts))
    rgb = [np.tile(colors[i], (len(p), 1)) for i, p in enumerate(xyz)]
    return np.concatenate(xyz) + [0.0, 0.0, lift], np.concatenate(rgb).astype(np.uint8)


def srgb_to_linear(rgb) -> np.ndarray:
    """uint8 sRGB colors -> uint8 linear ones (Meshcat's three.js takes a point cloud's colors
    as linear and encodes them as sRGB on the screen)."""
    c = np.asarray(rgb, float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.round(255 * lin).astype(np.uint8)


def ribbon(polyline, width: float = LINE_WIDTH, closed: bool = True, lift: float = LIFT) -> tuple:
    """A flat (horizontal) ribbon `width` wide along the polyline (M, 3) in W, lifted by
    `lift`: (vertices (4S, 3), faces (2S, 3) int) of one quad per segment (S segments). WebGL
    draws lines one pixel wide whatever width they ask for; the ribbon keeps outlines visible."""
    p = np.asarray(polyline, float).reshape(-1, 3)
    if closed and len(p) > 2:
        p = np.vstack([p, p[:1]])
    verts, faces = [], []
    for a, b in zip(p[:-1], p[1:]):
        d = b[:2] - a[:2]
        n = np.linalg.norm(d)
        if n < 1e-9:
            continue
        off = np.array([-d[1], d[0], 0.0]) / n * (width / 2)
        k = len(verts)
        verts += [a - off, a + off, b - off, b + off]
        faces += [[k, k + 2, k + 1], [k + 1, k + 2, k + 3]]
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    return np.array(verts) + [0.0, 0.0, lift], np.array(faces, np.int32)


def surface_of_tets(vertices, tets) -> tuple:
    """The boundary of a tetrahedral mesh: (ids (K,) of the vertices on it, faces (F, 3)
    indexing `ids`), each face wound counterclockwise seen from outside (its normal by the
    right-hand rule points out of its tetrahedron), whatever the tetrahedra's orientation."""
    v = np.asarray(vertices, float).reshape(-1, 3)
    t = np.asarray(tets, np.int64).reshape(-1, 4)
    # Each tetrahedron's faces, each with the vertex opposite it.
    opp = [(1, 2, 3, 0), (0, 2, 3, 1), (0, 1, 3, 2), (0, 1, 2, 3)]
    faces = np.concatenate([t[:, list(f[:3])] for f in opp])
    other = np.concatenate([t[:, f[3]] for f in opp])
    key = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    once = counts[inverse.ravel()] == 1
    faces, other = faces[once], other[once]
    a, b, c = (v[faces[:, m]] for m in range(3))
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), v[other] - a) > 0
    faces[inward] = faces[inward][:, [0, 2, 1]]
    ids, local = np.unique(faces, return_inverse=True)
    return ids, local.reshape(-1, 3).astype(np.int32)


def moved_keyframes(positions: list, tolerance: float = FEM_TOLERANCE) -> list:
    """Indices of the samples (each (N, 3) vertex positions) that register a mesh: the first,
    and every one whose vertices moved more than `tolerance` (largest vertex displacement)
    from the last registered."""
    if not len(positions):
        return []
    kept = [0]
    for i in range(1, len(positions)):
        d = np.asarray(positions[i], float) - np.asarray(positions[kept[-1]], float)
        if np.max(np.linalg.norm(d.reshape(-1, 3), axis=1)) > tolerance:
            kept.append(i)
    return kept


def box_top_W(grasp) -> np.ndarray | None:
    """(4, 3) corners in W of a Grasp's footprint (corners_W) at its z_top, or None."""
    if grasp is None:
        return None
    c = np.asarray(grasp.corners_W, float).reshape(-1, 2)
    return np.column_stack([c, np.full(len(c), float(grasp.z_top))])


@dataclass
class Overlay:
    """One Meshcat object of a decision's perception: a point cloud (a color per point, `rgb`)
    or a flat triangle mesh (`faces`, one color `rgba`)."""

    name: str
    vertices: np.ndarray
    rgb: np.ndarray | None = None
    faces: np.ndarray | None = None
    rgba: tuple = (1.0, 1.0, 1.0, 1.0)


def decision_overlays(cap) -> list:
    """The overlays of one diagrams.recording.Capture: "cloud" (the Segmentation's region
    points, colored by region), "target_estimate" (T_e: its closed outline as a ribbon, else
    its points), "best_bbox" (*BBox's top) and "grasp" (the chosen grasp's box top), each only
    when the decision has it."""
    out = []
    d, seg, te = cap.decision, cap.segmentation, cap.target_estimate
    if seg is not None and seg.regions:
        xyz, rgb = region_cloud([r.points for r in seg.regions])
        if len(xyz):
            out.append(Overlay("cloud", xyz, rgb=rgb))
    if te is not None and len(te.outline) > 2:
        v, f = ribbon(te.outline, lift=2 * LIFT)
        out.append(Overlay("target_estimate", v, faces=f, rgba=(*YELLOW, 1.0)))
    elif te is not None and len(te.points):
        xyz = np.asarray(te.points, float).reshape(-1, 3) + [0.0, 0.0, 2 * LIFT]
        out.append(
            Overlay(
                "target_estimate",
                xyz,
                rgb=np.tile(np.round(255 * np.array(YELLOW)).astype(np.uint8), (len(xyz), 1)),
            )
        )
    best_bbox = d.nbo.best_bbox if d.nbo is not None else None
    for name, grasp, color in (("best_bbox", best_bbox, TEAL), ("grasp", d.grasp, BLUE)):
        top = box_top_W(grasp)
        if top is not None:
            v, f = ribbon(top, lift=3 * LIFT)
            out.append(Overlay(name, v, faces=f, rgba=(*color, 1.0)))
    return out


# ---------------------------------------------------------------------------------------------
# The FEM bags' vertices during the run.


@dataclass
class FemBag:
    """What the replay needs of one FEM bag: its geometry in "deformable_positions", its color
    and its surface (ids of the FEM vertices on it, faces indexing ids)."""

    name: str
    geometry_id: object
    rgba: tuple
    surface_ids: np.ndarray
    faces: np.ndarray


def fem_bags_of(handles) -> list:
    """The FemBag of every FEM bag of a built station (diagrams.station.StationHandles)."""
    model = handles.plant.deformable_model()
    inspector = handles.scene_graph.model_inspector()
    specs = {s.name: s for s in handles.scenario.bags}
    out = []
    for name, body_id in handles.bag_deformables.items():
        gid = model.GetGeometryId(body_id)
        mesh = inspector.GetReferenceMesh(gid)
        verts = np.array([mesh.vertex(i) for i in range(mesh.num_vertices())])
        tets = np.array([[e.vertex(m) for m in range(4)] for e in mesh.tetrahedra()])
        ids, faces = surface_of_tets(verts, tets)
        out.append(FemBag(name, gid, (*specs[name].color, 1.0), ids, faces))
    return out


class DeformableSampler(LeafSystem):
    """Keeps the FEM bags' vertex positions every `period` (a side branch: no outputs).
    Input "deformable_positions" (the station's GeometryConfigurationVector); `samples`:
    [(t, {bag name: (N, 3) positions in W})]."""

    def __init__(self, bags: list, period: float = FEM_PERIOD):
        super().__init__()
        self.set_name("fem_sampler")
        self._ids = {b.name: b.geometry_id for b in bags}
        self.samples: list = []
        self._q = self.DeclareAbstractInputPort(
            name="deformable_positions",
            model_value=AbstractValue.Make(GeometryConfigurationVector()),
        )
        self.DeclarePeriodicPublishEvent(
            period_sec=period, offset_sec=0.0, publish=weak(self._publish)
        )

    def _publish(self, context):
        q = self._q.Eval(context)
        t = context.get_time()
        if self.samples and self.samples[-1][0] == t:
            return
        self.samples.append(
            (t, {n: np.array(q.value(g), float).reshape(-1, 3) for n, g in self._ids.items()})
        )


# ---------------------------------------------------------------------------------------------
# Wiring and writing.


@dataclass
class Replay:
    """The replay's systems in the episode diagram."""

    visualizer: MeshcatVisualizer
    sampler: DeformableSampler | None = None
    fem_bags: list = field(default_factory=list)


def add_replay(builder, station, meshcat, handles) -> Replay:
    """A MeshcatVisualizer of the station's illustration geometry (REPLAY_RATE frames per
    second) and, with FEM bags, a DeformableSampler on "deformable_positions"."""
    vis = MeshcatVisualizer.AddToBuilder(
        builder,
        station.GetOutputPort("query_object"),
        meshcat,
        MeshcatVisualizerParams(publish_period=1 / REPLAY_RATE, role=Role.kIllustration),
    )
    bags = fem_bags_of(handles) if handles.bag_deformables else []
    sampler = None
    if bags:
        sampler = builder.AddSystem(DeformableSampler(bags))
        builder.Connect(
            station.GetOutputPort("deformable_positions"),
            sampler.GetInputPort("deformable_positions"),
        )
    return Replay(vis, sampler, bags)


def _draw(meshcat, path: str, ov: Overlay) -> None:
    if ov.faces is not None:
        meshcat.SetTriangleMesh(path, ov.vertices.T, ov.faces.T, Rgba(*ov.rgba))
        return
    cloud = PointCloud(len(ov.vertices), Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = ov.vertices.T
    cloud.mutable_rgbs()[:] = srgb_to_linear(ov.rgb).T
    meshcat.SetObject(path, cloud, point_size=POINT_SIZE)


def _animate_visibility(meshcat, animation, paths: list, times: list) -> None:
    """Hides `paths` in the scene and shows path i in the animation from times[i] until
    times[i + 1] (the last one to the end)."""
    frames = [animation.frame(t) for t in times]
    for path, keys in zip(paths, visibility_keyframes(frames)):
        meshcat.SetProperty(path, "visible", False)
        for frame, visible in keys:
            animation.SetProperty(frame, path, "visible", visible)


def add_perception(meshcat, animation, decisions: list) -> list:
    """Draws every decision's overlays under /perception/decision_<k>/ and animates their
    visibility; decisions: [(k, t, Capture or None)]. Returns the groups' paths."""
    paths, times = [], []
    for k, t, cap in decisions:
        if cap is None:
            continue
        path = f"{PERCEPTION}/decision_{k}"
        for ov in decision_overlays(cap):
            _draw(meshcat, f"{path}/{ov.name}", ov)
        paths.append(path)
        times.append(t)
    _animate_visibility(meshcat, animation, paths, times)
    return paths


def add_pushes(meshcat, animation, actions: list) -> list:
    """Draws every push action's path (push_paths) as an orange ribbon /pushes/action_<j>,
    hidden, and animates its visibility from the push's start to its end. Returns the paths."""
    paths = []
    for j, seg, t0, t1 in push_paths(actions):
        path = f"{PUSHES}/action_{j}"
        v, f = ribbon(seg, width=PUSH_WIDTH, closed=False)
        meshcat.SetTriangleMesh(path, v.T, f.T, Rgba(*ORANGE, 1.0))
        meshcat.SetProperty(path, "visible", False)
        (keys,) = interval_keyframes([(animation.frame(t0), animation.frame(t1))])
        for frame, visible in keys:
            animation.SetProperty(frame, path, "visible", visible)
        paths.append(path)
    return paths


def add_fem_keyframes(meshcat, animation, replay: Replay) -> int:
    """Registers every FEM bag's surface mesh where it moved (FEM_TOLERANCE) as its own object
    /fem_bags/<bag>/<i>, animates their visibility and hides the visualizer's static drawing.
    Returns the number of meshes registered."""
    if replay.sampler is None or not replay.sampler.samples:
        return 0
    times = [t for t, _ in replay.sampler.samples]
    n = 0
    for bag in replay.fem_bags:
        positions = [q[bag.name] for _, q in replay.sampler.samples]
        kept = moved_keyframes(positions)
        paths = [f"{FEM_BAGS}/{bag.name}/{i:05d}" for i in kept]
        for path, i in zip(paths, kept):
            meshcat.SetTriangleMesh(
                path, positions[i][bag.surface_ids].T, bag.faces.T, Rgba(*bag.rgba)
            )
        _animate_visibility(meshcat, animation, paths, [times[i] for i in kept])
        n += len(paths)
    meshcat.SetProperty(VISUALIZER_DEFORMABLES, "visible", False)
    return n


def save_replay(replay: Replay, meshcat, decisions: list, path, actions: list = ()) -> int:
    """Stops the recording started with StartRecording, adds the perception overlays, the push
    paths (actions: the supervisor's SupervisorState.actions) and the FEM keyframes
    (decisions: [(k, t, Capture or None)]), frames the pile, publishes the recording and
    writes it as one HTML file. Returns the file's size in bytes."""
    replay.visualizer.StopRecording()
    animation = meshcat.get_mutable_recording()
    add_perception(meshcat, animation, decisions)
    add_pushes(meshcat, animation, list(actions))
    add_fem_keyframes(meshcat, animation, replay)
    meshcat.SetCameraPose(VIEW_CAMERA, VIEW_TARGET)
    replay.visualizer.PublishRecording()
    data = meshcat.StaticHtml().encode()
    Path(path).write_bytes(data)
    return len(data)
