"""Demonstration scene of the grasp-metric experiment (thesis Sec. 3.2-3.3, Fig. 3.2) and its
scripted demonstrator.

Scene: a table (top at z = 0), one household object (a rigid mesh on a free body, posed by the
demonstrator between grasps) and an RGB-D camera on a tripod in front of the table looking
obliquely down at the object, rendered by RenderEngineVtk. The depth image goes through a
Kinect v1 noise model (`kinect_v1_depth_noise`) and is back-projected (thesis Eq. 2.2) into a
point cloud in the camera frame.

Frames: W world (z up, table top z = 0); O object (models/household.py); C camera (Drake's
convention: x right, y down, z along the optical axis; the cloud is expressed in C);
G the robot's gripper frame (models/robot.py: origin at the pad centre, +z_G the approach,
+y_G the closing direction, +x_G = y_G x z_G).

The demonstrator stands in for the thesis's teleoperation UI: per grasp it samples a visible
surface point inside the task's part box (the "clicked" contact point), an approach inside the
task's cone and the jaw direction a person would pick (across the thin side of the part, sometimes
flipped by 180 deg: the gripper is symmetric), and records the scene cloud, X_CG and p_C; the
gripper's fingertips reach `grasp_depth` past the contact point. Every
`grasps_per_pose` grasps the object is moved and turned on the table so that the part stays
visible. Demonstrations are cached on disk and regenerate identically from their seed.
"""

# NOTE: no `from __future__ import annotations`: DemoConfig is loadable with yaml_load_typed.

import dataclasses
import hashlib
import json
import zipfile
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    ClippingRange,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    Mesh,
    RenderCameraCore,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, RgbdSensor

from pile_retrieval.models.files import written_whole
from pile_retrieval.models.household import ObjectSpec
from pile_retrieval.models.robot import GRIPPER, GripperGeometry
from pile_retrieval.systems.camera import look_at, pixels_to_camera
from pile_retrieval.systems.lifetime import weak

RENDERER = "vtk"
DEMO_FORMAT_VERSION = 4  # bump when the recorded content changes (invalidates caches)


@dataclass
class KinectV1Noise:
    """Depth noise of a Kinect v1 (structured light), after Nguyen, Izadi & Lovell (2012):
    axial sigma_z(z) = a + b (z - z0)^2, lateral sigma_L (pixels), 1/8-pixel disparity
    quantisation (depth steps of z^2 / (8 f b)), dropouts and flying pixels at depth edges."""

    # Axial noise sigma_z(z) = axial_a + axial_b * (z - axial_z0)^2, metres.
    axial_a: float = 0.0012
    axial_b: float = 0.0019
    axial_z0: float = 0.4
    # Lateral noise, pixels (of the 640 px Kinect image; scaled to this image's focal length).
    lateral_px: float = 0.8
    # Disparity quantisation: IR focal length (px), projector-camera baseline (m), subpixel steps.
    focal_px: float = 580.0
    baseline: float = 0.075
    subpixel: float = 8.0
    # Valid range of the sensor, metres (outside it: no depth).
    min_depth: float = 0.5
    max_depth: float = 4.0
    # At depth edges (jump > edge_jump m to a 4-neighbour): probability a pixel is dropped,
    # probability it becomes a flying pixel (depth mixed between the two sides).
    edge_jump: float = 0.02
    edge_dropout: float = 0.3
    edge_flying: float = 0.25


@dataclass
class DemoConfig:
    # Camera position in W (tripod in front of the table), metres, and the point it looks at.
    camera_position: list[float] = field(default_factory=lambda: [0.0, -0.60, 0.42])
    camera_look_at: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.06])
    # Depth image size (Kinect v1 QVGA mode) and vertical field of view, degrees.
    width: int = 320
    height: int = 240
    fov_y_deg: float = 43.0
    noise: KinectV1Noise = field(default_factory=KinectV1Noise)
    # Grasps per object and task, and how many are recorded before the object is moved.
    grasps: int = 30
    grasps_per_pose: int = 3
    # Object placements: xy uniform in +-xy_range around the origin of W, yaw uniform.
    xy_range: float = 0.06
    # A pose is accepted when at least this many cloud points fall in the task's part box.
    min_part_points: int = 25
    # The recorded scene cloud is cropped to this distance from the contact point (storage).
    crop_radius: float = 0.30
    # Demonstrator's hand: roll noise about the approach (deg) and chance of the 180-deg flip.
    roll_std_deg: float = 8.0
    flip_prob: float = 0.15
    # The demonstrated gripper, and how far its fingertips reach past the contact point along
    # the approach, metres (at most the pad height).
    gripper: GripperGeometry = field(default_factory=lambda: dataclasses.replace(GRIPPER))
    grasp_depth: float = 0.03
    seed: int = 0


# ---------------------------------------------------------------------------------------------
# Pure functions: noise model and back-projection.


def kinect_v1_depth_noise(depth, focal_px, noise: KinectV1Noise, rng) -> np.ndarray:
    """Noisy copy of a (H, W) depth image in metres (inf/0/nan = no return; output uses nan)."""
    z = np.array(depth, dtype=np.float64)
    z[~np.isfinite(z) | (z <= 0)] = np.nan
    H, W = z.shape
    # Depth edges: compare with the 4-neighbours (nan counts as far).
    zf = np.where(np.isnan(z), 1e3, z)
    pad = np.pad(zf, 1, mode="edge")
    neigh = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
    far_neigh = np.max(neigh, axis=0)
    near_neigh = np.min(neigh, axis=0)
    edge = (np.abs(neigh - zf).max(axis=0) > noise.edge_jump) & ~np.isnan(z)
    u = rng.random((H, W))
    # Flying pixels: depth between this pixel and its most different neighbour (mixed returns).
    fly = edge & (u < noise.edge_flying)
    other = np.where(far_neigh - zf > zf - near_neigh, far_neigh, near_neigh)
    other = np.where(other > noise.max_depth, zf + 0.15, other)  # background beyond range
    mix = rng.random((H, W))
    z = np.where(fly, zf + mix * (other - zf), z)
    drop = edge & ~fly & (u < noise.edge_flying + noise.edge_dropout)
    z[drop] = np.nan
    # Axial noise, then disparity quantisation.
    sigma = noise.axial_a + noise.axial_b * (z - noise.axial_z0) ** 2
    z = z + sigma * rng.standard_normal((H, W))
    fb = noise.focal_px * noise.baseline
    disp = np.round(fb / z * noise.subpixel) / noise.subpixel
    z = fb / disp
    z[(z < noise.min_depth) | (z > noise.max_depth)] = np.nan
    return z.astype(np.float32)


def back_project(depth, fx, fy, cx, cy, lateral_sigma_px=0.0, rng=None):
    """Points p_C (N, 3) of the valid pixels of a depth image (thesis Eq. 2.2) and their pixel
    indices (N,) into the flattened image. Optional lateral noise jitters u, v (pixels)."""
    H, W = depth.shape
    v, u = np.mgrid[0:H, 0:W]
    z = depth.reshape(-1).astype(np.float64)
    ok = np.isfinite(z) & (z > 0)
    idx = np.flatnonzero(ok)
    uu, vv, zz = u.reshape(-1)[idx].astype(float), v.reshape(-1)[idx].astype(float), z[idx]
    if lateral_sigma_px > 0:
        uu = uu + lateral_sigma_px * rng.standard_normal(len(idx))
        vv = vv + lateral_sigma_px * rng.standard_normal(len(idx))
    pts = pixels_to_camera(uu, vv, zz, fx, fy, cx, cy)
    return pts.astype(np.float32), idx


class DepthNoiseToCloud(LeafSystem):
    """Kinect v1 noise on a rendered depth image, then back-projection to a cloud in C.

    Inputs: "depth_image" (ImageDepth32F), "seed" (abstract int: the noise draw; no hidden
    generator, so the output cache is honest). Output: "point_cloud" (abstract (N, 3) float32
    ndarray, camera frame C)."""

    def __init__(self, camera_info: CameraInfo, noise: KinectV1Noise):
        super().__init__()
        self.set_name("kinect_v1_noise")
        self._info = camera_info
        self._noise = noise
        self._depth = self.DeclareAbstractInputPort(
            name="depth_image", model_value=AbstractValue.Make(ImageDepth32F())
        )
        self._seed = self.DeclareAbstractInputPort(name="seed", model_value=AbstractValue.Make(0))
        self.DeclareAbstractOutputPort(
            name="point_cloud",
            alloc=lambda: AbstractValue.Make(np.zeros((0, 3), np.float32)),
            calc=weak(self._calc),
            prerequisites_of_calc={self._depth.ticket(), self._seed.ticket()},
        )

    def _calc(self, context, out):
        img = self._depth.Eval(context)
        depth = np.array(img.data, copy=False).reshape(img.height(), img.width())
        rng = np.random.default_rng(int(self._seed.Eval(context)))
        info = self._info
        noisy = kinect_v1_depth_noise(depth, info.focal_x(), self._noise, rng)
        lateral = self._noise.lateral_px * info.focal_x() / self._noise.focal_px
        pts, _ = back_project(
            noisy, info.focal_x(), info.focal_y(), info.center_x(), info.center_y(), lateral, rng
        )
        out.set_value(pts)


@dataclass
class DemoScene:
    diagram: object
    plant: object
    body: object
    sensor: object
    noise: DepthNoiseToCloud
    camera_info: CameraInfo
    X_WC: RigidTransform


def build_demo_scene(spec: ObjectSpec, config: DemoConfig) -> DemoScene:
    """Table + the object (free rigid body, visual mesh) + tripod RGB-D camera + noise."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    plant.set_name("plant")
    scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
    # Table T: a 1.2 m x 1.2 m slab whose top is z = 0.
    plant.RegisterVisualGeometry(
        plant.world_body(),
        RigidTransform([0.0, 0.0, -0.025]),
        Box(1.2, 1.2, 0.05),
        "table",
        np.array([0.55, 0.45, 0.35, 1.0]),
    )
    body = plant.AddRigidBody(
        spec.name, SpatialInertia(spec.mass, np.zeros(3), UnitInertia.SolidSphere(0.05))
    )
    plant.RegisterVisualGeometry(
        body,
        RigidTransform(),
        Mesh(spec.mesh),
        f"{spec.name}_visual",
        np.array(list(spec.color) + [1.0]),
    )
    plant.Finalize()
    info = CameraInfo(config.width, config.height, np.deg2rad(config.fov_y_deg))
    core = RenderCameraCore(RENDERER, info, ClippingRange(0.05, 10.0), RigidTransform())
    depth_cam = DepthRenderCamera(core, DepthRange(0.1, 8.0))
    X_WC = look_at(config.camera_position, config.camera_look_at, up_W=(0.0, 0.0, 1.0))
    sensor = builder.AddSystem(
        RgbdSensor(scene_graph.world_frame_id(), X_WC, depth_cam, show_window=False)
    )
    sensor.set_name("tripod_camera")
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    noise = builder.AddSystem(DepthNoiseToCloud(info, config.noise))
    builder.Connect(sensor.depth_image_32F_output_port(), noise.GetInputPort("depth_image"))
    builder.ExportInput(noise.GetInputPort("seed"), "seed")
    builder.ExportOutput(noise.GetOutputPort("point_cloud"), "point_cloud")
    builder.ExportOutput(sensor.depth_image_32F_output_port(), "depth_image")
    diagram = builder.Build()
    diagram.set_name("demo_scene")
    return DemoScene(diagram, plant, body, sensor, noise, info, X_WC)


# ---------------------------------------------------------------------------------------------
# Scripted demonstrator.


def _box_mask(p_O, center, size):
    return np.all(np.abs(p_O - np.asarray(center)) <= 0.5 * np.asarray(size), axis=1)


def _cone_sample(axis, cone_deg, rng):
    """Uniform direction on the spherical cap of half-angle cone_deg around axis."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    cos_max = np.cos(np.deg2rad(cone_deg))
    c = 1.0 - rng.random() * (1.0 - cos_max)
    s = np.sqrt(max(0.0, 1.0 - c * c))
    t = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    t /= np.linalg.norm(t)
    b = np.cross(axis, t)
    ang = rng.random() * 2 * np.pi
    return c * axis + s * (np.cos(ang) * t + np.sin(ang) * b)


def closing_direction(a_O, p_O, center, size):
    """The jaw direction a person picks (in O), perpendicular to the approach a_O: across the
    thinner of the part box's two sides facing the approach; for a square part (a rim), from the
    box centre towards the contact point (radial, across the wall)."""
    a = a_O / np.linalg.norm(a_O)
    E = np.eye(3)
    align = np.abs(E @ a)
    i, j = [k for k in np.argsort(align)[:2]]  # the two box axes most perpendicular to a
    si, sj = size[i], size[j]
    cand = None
    if min(si, sj) / max(si, sj) < 0.8:
        cand = E[i] if si < sj else E[j]
    else:
        r = p_O - np.asarray(center)
        r = r - a * (r @ a)
        if np.linalg.norm(r) > 0.3 * 0.5 * max(si, sj):
            cand = r
        else:
            cand = E[i]
    x = cand - a * (cand @ a)
    return x / np.linalg.norm(x)


def gripper_pose(
    p_cp, approach, closing, gripper: GripperGeometry, grasp_depth: float
) -> np.ndarray:
    """4x4 pose of the robot's G grasping at p_cp: z_G = approach, y_G = closing (orthogonalised),
    x_G = y_G x z_G; G (the pad centre) on the approach line through p_cp, placed so that the
    fingertips reach grasp_depth past it."""
    if not 0.0 < grasp_depth <= gripper.pad_height:
        raise ValueError(
            f"grasp_depth {grasp_depth} must be in (0, pad height {gripper.pad_height}]"
        )
    z = approach / np.linalg.norm(approach)
    y = closing - z * (closing @ z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([x, y, z])
    X[:3, 3] = p_cp + (grasp_depth - gripper.tip_offset) * z
    return X


def _rot_about(axis, ang):
    """Rotation matrix of angle ang about axis (Rodrigues)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


@dataclass
class Demonstrations:
    """Recorded grasps of one object and task (all in the camera frame C of their shot)."""

    object: str
    task: str
    clouds: list  # (N_i, 3) float32 scene clouds, C
    X_CG: np.ndarray  # (n, 4, 4) gripper poses (robot G)
    p_C: np.ndarray  # (n, 3) contact points
    X_CO: np.ndarray  # (n, 4, 4) true object poses (ground truth, for checks and labels)


def record_demonstrations(
    spec: ObjectSpec, task: str, config: DemoConfig, scene: DemoScene = None, progress=None
) -> Demonstrations:
    """The scripted demonstrator: config.grasps grasps of `spec` for `task` (deterministic in
    config.seed, the object name and the task name)."""
    tspec = spec.task(task)
    scene = scene or build_demo_scene(spec, config)
    diagram, plant = scene.diagram, scene.plant
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyMutableContextFromRoot(ctx)
    key = zlib.crc32(f"{spec.name}/{task}".encode())
    rng = np.random.default_rng([config.seed, key])
    X_CW = scene.X_WC.inverse()
    info = scene.camera_info
    clouds, Xs, ps, Xos = [], [], [], []
    n_pose = int(np.ceil(config.grasps / config.grasps_per_pose))
    for _ in range(n_pose):
        for _attempt in range(60):
            yaw = rng.uniform(-np.pi, np.pi)
            xy = rng.uniform(-config.xy_range, config.xy_range, 2)
            X_WO = RigidTransform(RotationMatrix.MakeZRotation(yaw), [xy[0], xy[1], 0.0])
            plant.SetFreeBodyPose(pctx, scene.body, X_WO)
            img = diagram.GetOutputPort("depth_image").Eval(ctx)
            depth = np.array(img.data, copy=True).reshape(img.height(), img.width())
            depth[depth > config.noise.max_depth] = np.nan
            clean, _ = back_project(
                depth, info.focal_x(), info.focal_y(), info.center_x(), info.center_y()
            )
            X_CO = (X_CW @ X_WO).GetAsMatrix4()
            p_O = (clean.astype(np.float64) - X_CO[:3, 3]) @ X_CO[:3, :3]
            in_part = _box_mask(p_O, tspec.part.center, tspec.part.size)
            # Visible points only: the approach must come from the camera's side of the part
            # (a person clicks what they see), so the part's points must be plentiful.
            if in_part.sum() >= config.min_part_points:
                break
        else:
            raise RuntimeError(f"{spec.name}/{task}: part never visible in 60 placements")
        for _g in range(config.grasps_per_pose):
            if len(Xs) >= config.grasps:
                break
            seed = int(rng.integers(2**31))
            diagram.GetInputPort("seed").FixValue(ctx, seed)
            cloud = np.asarray(diagram.GetOutputPort("point_cloud").Eval(ctx), np.float32)
            cands = np.flatnonzero(in_part)
            q_O = p_O[rng.choice(cands)]
            a_O = _cone_sample(tspec.approach.axis, tspec.approach.cone_deg, rng)
            y_O = closing_direction(
                a_O, q_O, np.asarray(tspec.part.center), np.asarray(tspec.part.size)
            )
            roll = np.deg2rad(config.roll_std_deg) * rng.standard_normal()
            if rng.random() < config.flip_prob:
                roll += np.pi
            y_O = _rot_about(a_O, roll) @ y_O
            X_OG = gripper_pose(q_O, a_O, y_O, config.gripper, config.grasp_depth)
            X_CG = X_CO @ X_OG
            # The recorded contact point is the cloud point the user would click: the nearest
            # noisy point to the chosen surface point.
            q_C = X_CO[:3, :3] @ q_O + X_CO[:3, 3]
            d2 = np.sum((cloud - q_C) ** 2, axis=1)
            p_cp = cloud[np.argmin(d2)].astype(np.float64)
            keep = d2 <= config.crop_radius**2
            clouds.append(cloud[keep])
            Xs.append(X_CG)
            ps.append(p_cp)
            Xos.append(X_CO)
            if progress is not None:
                progress.update(1)
    return Demonstrations(spec.name, task, clouds, np.array(Xs), np.array(ps), np.array(Xos))


def demo_cache_key(spec: ObjectSpec, task: str, config: DemoConfig) -> str:
    """Digest of everything the recorded demonstrations depend on (mesh, task, config, format)."""
    h = hashlib.sha1()
    h.update(Path(spec.mesh).read_bytes())
    h.update(
        json.dumps(
            {
                "v": DEMO_FORMAT_VERSION,
                "task": task,
                "spec": asdict(spec.tasks[task]),
                "color": spec.color,
                "cfg": asdict(config),
            },
            sort_keys=True,
        ).encode()
    )
    return h.hexdigest()[:16]


def save_demonstrations(path, d: Demonstrations, key: str):
    """Writes the demonstrations to path whole or not at all: to a file of this process's own,
    then renamed over path (episodes in parallel workers record the same set at once, and a
    reader must never open a half-written file)."""
    sizes = np.array([len(c) for c in d.clouds])
    with written_whole(path, ".npz") as tmp:
        np.savez_compressed(
            tmp,
            key=key,
            object=d.object,
            task=d.task,
            sizes=sizes,
            points=np.concatenate(d.clouds).astype(np.float32),
            X_CG=d.X_CG,
            p_C=d.p_C,
            X_CO=d.X_CO,
        )


def load_demonstrations(path, key: str = None):
    with np.load(path, allow_pickle=False) as z:
        if key is not None and str(z["key"]) != key:
            return None
        splits = np.cumsum(z["sizes"])[:-1]
        return Demonstrations(
            str(z["object"]),
            str(z["task"]),
            np.split(z["points"], splits),
            z["X_CG"],
            z["p_C"],
            z["X_CO"],
        )


def cached_demonstrations(
    spec: ObjectSpec, task: str, config: DemoConfig, cache_dir, progress=None
):
    """Demonstrations from cache_dir/<object>__<task>.npz, recorded (and saved) if missing/stale."""
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    key = demo_cache_key(spec, task, config)
    path = cache_dir / f"{spec.name}__{task}.npz"
    if path.exists():
        try:
            d = load_demonstrations(path, key)
        except (zipfile.BadZipFile, EOFError, KeyError, ValueError):
            d = None  # not a whole file (a crash mid-write before writes were atomic): again
        if d is not None:
            if progress is not None:
                progress.update(len(d.clouds))
            return d
    d = record_demonstrations(spec, task, config, progress=progress)
    save_demonstrations(path, d, key)
    return d
