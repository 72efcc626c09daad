"""The pose of a household object target from one RGB-D frame: its mesh fitted to its region.

A rigid object's shape is known (its spec's mesh), so its shape estimate T_e is the mesh at an
estimated pose X_WO. `estimate_object_pose` fits it to the target region's points (W):
  1. starts: the model turned about the vertical in `yaw_starts` steps (objects rest upright in
     their spec's frame far more often than not), centred on the region in xy, its top at the
     region's top; and one global start from FPFH features and RANSAC (Open3D) for anything
     else (a toppled object); when the best of these explains too little of the region or is
     itself tilted, the model leaning (`tilted_starts`: on a neighbour, or on its side) too;
  2. each start refined by point-to-plane ICP (Open3D) of the region onto the model, 6 DoF
     (the start itself competes with its refinement: with little of the object in view ICP
     may slide it off);
  3. lifted onto the table where it would reach into it, searched around on a small grid (the
     best few), and scored by the fraction of the
     region's points the posed model explains (within `inlier_distance`) less
     `free_space_weight` x the fraction of the model's camera-facing
     surface that the camera looks past: the depth image shows something farther away than the
     model there (a z-buffer of the model's points against the measured depth). Occluders are
     no violation (they are nearer), so a handle hidden under a bag may lie there, but not where
     the table is seen. That free-space test is what tells the handle's side of a mug whose
     handle is hidden: only poses that hide it under something fit.
The best score wins; T_e is the posed model's surface points.

Frames: W world (table top z = 0); O the object's mesh frame; C the camera (Drake: +z optical
axis, +x right, +y down); the depth image holds z_C per pixel.
"""

import time
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from pile_retrieval.systems import checks
from pile_retrieval.systems import rigid_registration as rr
from pile_retrieval.systems.camera import as_matrix, intrinsics, pixel_coordinates, world_to_camera
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.rigid_registration import (
    PreprocessParams,
    RansacParams,
    RefineParams,
    RigidRegistrationParams,
)
from pile_retrieval.systems.segmentation_types import Segmentation


@dataclass
class ObjectPoseConfig:
    # Rotations about the vertical tried as ICP starts (evenly spaced).
    yaw_starts: int = 18
    # Also try a start from FPFH features + RANSAC (Open3D) for a toppled object.
    global_start: bool = True
    # Leaning starts, tried when the best upright or global pose explains less than
    # `tilt_below_fitness` of the region or is itself tilted by more than `tilt_above_deg`:
    # the model tilted by each of `tilt_starts_deg` toward `tilt_azimuths` directions, turned
    # about its own axis in `tilt_yaws` steps (a mug leaning on a bag, or on its side: ICP from
    # upright starts does not find a lean of 45 deg, and RANSAC may put a mug lying on its side
    # the wrong way round). Empty: upright and global starts only.
    tilt_starts_deg: list[float] = field(default_factory=lambda: [45.0, 90.0])
    tilt_azimuths: int = 6
    tilt_yaws: int = 4
    tilt_below_fitness: float = 0.9
    tilt_above_deg: float = 10.0
    # Open3D's pipeline (systems/rigid_registration.py): the region and the model thinned to a
    # voxel, FPFH, RANSAC (mutual matches) for the global start, and coarse-to-fine
    # point-to-plane ICP of the region onto the model for every start.
    registration: RigidRegistrationParams = field(
        default_factory=lambda: RigidRegistrationParams(
            preprocess=PreprocessParams(voxel=0.004, normal_radius=0.012, fpfh_radius=0.03),
            ransac=RansacParams(
                distance=0.016, max_iterations=20000, confidence=0.999, mutual_filter=True
            ),
            refine=RefineParams(
                method="point_to_plane",
                coarse_distance=0.03,
                coarse_iterations=30,
                distance=0.008,
                iterations=30,
            ),
        )
    )
    # A region point is explained by the model within this distance, m.
    inlier_distance: float = 0.005
    # Free space: a model point the camera looks past by more than free_space_margin (m)
    # counts against the pose, weighted by free_space_weight.
    free_space_margin: float = 0.01
    free_space_weight: float = 1.0

    # The best poses searched around on a small grid (xy steps of local_step m, +-1 step, and
    # yaw steps of local_yaw_deg, +-2 steps), after ICP.
    local_search: int = 3
    local_step: float = 0.003
    local_yaw_deg: float = 5.0
    # Fewer region points than this: no estimate.
    min_points: int = 30
    seed: int = 0


def check_object_pose_config(c: ObjectPoseConfig) -> None:
    checks.require(c.yaw_starts >= 1, "yaw_starts", c.yaw_starts, "an integer >= 1")
    checks.require(
        all(0.0 < float(a) <= 180.0 for a in c.tilt_starts_deg),
        "tilt_starts_deg",
        c.tilt_starts_deg,
        "angles in (0, 180] deg",
    )
    for name in ("tilt_azimuths", "tilt_yaws"):
        checks.require(getattr(c, name) >= 1, name, getattr(c, name), "an integer >= 1")
    checks.at_least(c, ("tilt_below_fitness", "tilt_above_deg"), 0.0)
    checks.at_least(c, ("inlier_distance",), 0.0, strict=True)
    checks.at_least(c, ("free_space_margin", "free_space_weight", "seed"), 0.0)
    checks.require(c.local_search >= 0, "local_search", c.local_search, "an integer >= 0")
    checks.at_least(c, ("local_step", "local_yaw_deg"), 0.0)
    checks.require(c.min_points >= 3, "min_points", c.min_points, "an integer >= 3")
    try:
        rr.check_rigid_registration_params(c.registration)
    except checks.ConfigError as e:
        raise e.within("registration") from None
    checks.require(
        c.registration.preprocess.voxel > 0,
        "registration.preprocess.voxel",
        c.registration.preprocess.voxel,
        "a number > 0.0",
    )


@dataclass
class ObjectModel:
    """An object's surface as the estimator uses it: points and outward normals in O, and a
    denser sample for the free-space test (finer than a pixel of the camera at a metre, so a
    z-buffer of them has no holes through which the back surface would show)."""

    points: np.ndarray
    normals: np.ndarray
    dense: np.ndarray | None = None
    dense_normals: np.ndarray | None = None


def object_model(
    mesh_path, n_points: int = 3000, seed: int = 0, dense_spacing: float = 0.0015
) -> ObjectModel:
    """Points spread uniformly over a mesh's surface with normals (Open3D, seeded), and a
    dense sample about `dense_spacing` apart."""
    import open3d as o3d

    from pile_retrieval.models.meshes import read_mesh

    V, F = read_mesh(mesh_path)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F.astype(np.int32))
    )
    mesh.compute_vertex_normals()
    o3d.utility.random.seed(seed)
    pcd = mesh.sample_points_uniformly(n_points, use_triangle_normal=True)
    n_dense = int(min(20000, max(n_points, mesh.get_surface_area() / dense_spacing**2)))
    dense = mesh.sample_points_uniformly(n_dense, use_triangle_normal=True)
    return ObjectModel(
        np.asarray(pcd.points, float),
        np.asarray(pcd.normals, float),
        np.asarray(dense.points, float),
        np.asarray(dense.normals, float),
    )


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def seen_from_above(model: ObjectModel) -> np.ndarray:
    """The model's points a camera far above it sees (Open3D hidden point removal), in O."""
    P = model.points
    top = np.array([P[:, 0].mean(), P[:, 1].mean(), P[:, 2].max() + 5.0])
    _, keep = rr.point_cloud(P).hidden_point_removal(top, 1000.0)
    return P[np.asarray(keep, int)]


def yaw_starts(model: ObjectModel, points_W: np.ndarray, n: int) -> list:
    """X_WO starts: the model upright, turned by k 2 pi / n, the centre of what a camera above
    sees of it on the region's centre, its top at the region's top."""
    c_O = seen_from_above(model).mean(axis=0)
    top_O = model.points[:, 2].max()
    c_W = np.median(points_W, axis=0)
    z_top = np.percentile(points_W[:, 2], 98)
    out = []
    for k in range(n):
        R = _rz(2 * np.pi * k / n)
        X = np.eye(4)
        X[:3, :3] = R
        X[:2, 3] = c_W[:2] - (R @ c_O)[:2]
        X[2, 3] = z_top - top_O
        out.append(X)
    return out


def tilted_starts(model: ObjectModel, points_W: np.ndarray, cfg: ObjectPoseConfig) -> list:
    """X_WO starts of a leaning object: the model turned about its own z in cfg.tilt_yaws
    steps, then tilted by each of cfg.tilt_starts_deg about a horizontal axis at each of
    cfg.tilt_azimuths azimuths; the centre of its bounds over the region's centre, its top at
    the region's top."""
    c_W = np.median(points_W, axis=0)
    z_top = np.percentile(points_W[:, 2], 98)
    out = []
    for tilt in np.radians(np.asarray(cfg.tilt_starts_deg, float)):
        for az in 2 * np.pi * np.arange(cfg.tilt_azimuths) / cfg.tilt_azimuths:
            axis = np.array([np.cos(az), np.sin(az), 0.0])
            R_tilt = RotationMatrix(AngleAxis(float(tilt), axis)).matrix()
            for k in range(cfg.tilt_yaws):
                R = R_tilt @ _rz(2 * np.pi * k / cfg.tilt_yaws)
                M = model.points @ R.T
                X = np.eye(4)
                X[:3, :3] = R
                X[:2, 3] = c_W[:2] - 0.5 * (M[:, :2].min(axis=0) + M[:, :2].max(axis=0))
                X[2, 3] = z_top - M[:, 2].max()
                out.append(X)
    return out


def global_start(model: ObjectModel, points_W: np.ndarray, cfg: ObjectPoseConfig):
    """X_WO from FPFH features + RANSAC of the model onto the region (Open3D), or None."""
    pre = cfg.registration.preprocess
    src = rr.downsample(rr.point_cloud(model.points, model.normals), pre)
    tgt = rr.downsample(rr.point_cloud(points_W), pre)
    if len(tgt.points) < 10:
        return None
    f_tgt = rr.features(tgt, pre)
    r = rr.ransac(src, tgt, rr.features(src, pre), f_tgt, cfg.registration.ransac, cfg.seed)
    return np.asarray(r.transformation).copy() if r.fitness > 0 else None


def refine(model_pcd, points_W: np.ndarray, X_WO: np.ndarray, cfg: ObjectPoseConfig) -> np.ndarray:
    """ICP of the region onto the model posed at X_WO (coarse, then fine); returns the refined
    X_WO."""
    X_OW = np.linalg.inv(X_WO)  # the region in O, against the model where it is
    T, _ = rr.icp(rr.point_cloud(points_W), model_pcd, X_OW, cfg.registration.refine)
    return np.linalg.inv(T)


def free_space_violations(
    models_W: np.ndarray,
    depth: np.ndarray,
    X_WC: np.ndarray,
    fx,
    fy,
    cx,
    cy,
    margin: float,
    normals_W=None,
    min_facing: float = 0.35,
) -> np.ndarray:
    """(K,) free_space_violation of K posed copies of a model at once: models_W (K, N, 3) and
    normals_W (K, N, 3) or None; one z-buffer per copy, all from one sort."""
    K, N = models_W.shape[:2]
    p_C = world_to_camera(models_W.reshape(-1, 3), X_WC)
    ok = p_C[:, 2] > 1e-3
    if normals_W is not None:
        n_C = normals_W.reshape(-1, 3) @ np.linalg.inv(X_WC)[:3, :3].T.astype(normals_W.dtype)
        facing = -(n_C * p_C).sum(axis=1) / np.maximum(np.sqrt((p_C * p_C).sum(axis=1)), 1e-9)
        ok &= facing > min_facing
    copy = np.repeat(np.arange(K), N)[ok]
    z = p_C[ok, 2]
    u, v = np.round(pixel_coordinates(p_C[ok], fx, fy, cx, cy)).astype(np.int64).T
    H, W = depth.shape
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    if not inside.any():
        return np.zeros(K)
    u, v, z, copy = u[inside], v[inside], z[inside], copy[inside]
    # one z-buffer per copy over the window the copies project into (nearest point per pixel)
    u0, v0 = u.min(), v.min()
    w, h = u.max() - u0 + 1, v.max() - v0 + 1
    nearest = np.full((K, h * w), np.inf)
    np.minimum.at(nearest, (copy, (v - v0) * w + (u - u0)), z)
    seen = depth[v0 : v0 + h, u0 : u0 + w].reshape(1, -1)
    front = np.isfinite(nearest)
    farther = front & np.isfinite(seen) & (seen > nearest + margin)
    return farther.sum(axis=1) / np.maximum(front.sum(axis=1), 1)


def free_space_violation(
    model_W: np.ndarray,
    depth: np.ndarray,
    X_WC: np.ndarray,
    fx,
    fy,
    cx,
    cy,
    margin: float,
    normals_W=None,
    min_facing: float = 0.35,
) -> float:
    """Fraction of the model's camera-facing points (the nearest model point per pixel, and
    with normals only surfaces facing the camera by more than min_facing: a wall seen edge-on
    is missed by rays beside it) behind which the measured depth lies farther than `margin`:
    the camera sees past them."""
    return float(
        free_space_violations(
            np.asarray(model_W, float)[None],
            depth,
            X_WC,
            fx,
            fy,
            cx,
            cy,
            margin,
            None if normals_W is None else np.asarray(normals_W, float)[None],
            min_facing,
        )[0]
    )


def same_pose(X: np.ndarray, Y: np.ndarray, distance: float, angle_deg: float) -> bool:
    """Whether two poses lie within `distance` (m) and `angle_deg` of each other."""
    c = np.clip((np.trace(X[:3, :3].T @ Y[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return bool(
        np.linalg.norm(X[:3, 3] - Y[:3, 3]) <= distance and np.degrees(np.arccos(c)) <= angle_deg
    )


def local_moves(X: np.ndarray, cfg: ObjectPoseConfig) -> list:
    """X_WO moved by the grid of ObjectPoseConfig.local_* about its own vertical axis."""
    out = []
    k = np.arange(-1, 2)
    for dyaw in np.radians(cfg.local_yaw_deg) * np.arange(-2, 3):
        R = _rz(dyaw)
        for dx in cfg.local_step * k:
            for dy in cfg.local_step * k:
                if dyaw == 0 and dx == 0 and dy == 0:
                    continue
                Y = X.copy()  # turned about O's own vertical axis, then moved
                Y[:3, :3] = R @ X[:3, :3]
                Y[:2, 3] = X[:2, 3] + [dx, dy]
                out.append(Y)
    return out


def estimate_object_pose(
    model: ObjectModel,
    points_W: np.ndarray,
    depth: np.ndarray,
    X_WC,
    camera: tuple[float, float, float, float],
    cfg: ObjectPoseConfig = ObjectPoseConfig(),
) -> TargetEstimate:
    """T_e of an object target (module docstring). camera: (fx, fy, cx, cy)."""
    t0 = time.perf_counter()
    P = np.asarray(points_W, float)
    if len(P) < cfg.min_points:
        return TargetEstimate(method="none", message=f"{len(P)} target points (< {cfg.min_points})")
    fit, viol, X, M, n_starts = fit_object_pose(model, P, depth, X_WC, camera, cfg)
    return TargetEstimate(
        points=M,
        method="model_icp",
        X_WO=X,
        fitness=fit,
        message=f"fitness {fit:.2f}, free-space violation {viol:.2f}, {n_starts} starts",
        elapsed_ms=1e3 * (time.perf_counter() - t0),
    )


def fit_object_pose(
    model: ObjectModel,
    points_W: np.ndarray,
    depth: np.ndarray,
    X_WC,
    camera: tuple[float, float, float, float],
    cfg: ObjectPoseConfig,
) -> tuple:
    """(fitness, free-space violation, X_WO, posed model points in W, number of starts): the
    best pose of the model on points_W (steps 1-3 of the module docstring)."""
    P = np.asarray(rr.downsample(rr.point_cloud(points_W), cfg.registration.preprocess).points)
    X_WC = as_matrix(X_WC)
    d = np.asarray(depth, float).reshape(depth.shape[0], depth.shape[1])
    starts = yaw_starts(model, P, cfg.yaw_starts)
    if cfg.global_start:
        g = global_start(model, P, cfg)
        if g is not None:
            starts.append(g)
    score = pose_scorer(model, P, d, X_WC, camera, cfg)
    best = best_scored_pose(score, model, P, starts, cfg)
    n = len(starts)
    tilt = np.degrees(np.arccos(np.clip(best[3][2, 2], -1.0, 1.0)))
    if len(cfg.tilt_starts_deg) and (best[1] < cfg.tilt_below_fitness or tilt > cfg.tilt_above_deg):
        leaning = tilted_starts(model, P, cfg)
        best = max(best, best_scored_pose(score, model, P, leaning, cfg), key=lambda e: e[0])
        n += len(leaning)
    _, fit, viol, X, M = best
    return fit, viol, X, M, n


def pose_scorer(
    model: ObjectModel,
    P: np.ndarray,
    d: np.ndarray,
    X_WC: np.ndarray,
    camera: tuple[float, float, float, float],
    cfg: ObjectPoseConfig,
):
    """score(Xs): [(score, fit, violation, X, model points W)] of poses Xs of the model, each
    lifted out of the table: the fraction of the region's points P near the model, less
    cfg.free_space_weight times the free-space violation of the model's dense copy against the
    depth image d."""
    from scipy.spatial import cKDTree

    dense = model.dense if model.dense is not None else model.points
    dense_n = model.dense_normals if model.dense is not None else model.normals
    model_tree = cKDTree(model.points)
    dense32 = np.asarray(dense, np.float32)
    dense_n32 = None if dense_n is None else np.asarray(dense_n, np.float32)

    def score(Xs):
        """[(score, fit, violation, X, model points W)] of poses Xs, each lifted out of the
        table."""
        Xs = np.array(Xs, float).reshape(-1, 4, 4)
        Rt = np.transpose(Xs[:, :3, :3], (0, 2, 1))
        M = model.points @ Rt + Xs[:, None, :3, 3]
        lift = np.maximum(-M[:, :, 2].min(axis=1), 0.0)  # nothing rests inside the table
        Xs[:, 2, 3] += lift
        M[:, :, 2] += lift[:, None]
        # the region's points in O against the model's (the same distances as in W)
        P_O = (P[None] - Xs[:, None, :3, 3]) @ Xs[:, :3, :3]
        dist = model_tree.query(P_O.reshape(-1, 3), distance_upper_bound=2 * cfg.inlier_distance)[0]
        fit = np.mean(dist.reshape(len(Xs), -1) <= cfg.inlier_distance, axis=1)
        # the dense copies in float32: the z-buffer's pixels are a millimetre wide
        Rt32 = Rt.astype(np.float32)
        D = dense32 @ Rt32 + Xs[:, None, :3, 3].astype(np.float32)
        Dn = None if dense_n32 is None else dense_n32 @ Rt32
        viol = free_space_violations(D, d, X_WC, *camera, cfg.free_space_margin, Dn)
        return [
            (float(f - cfg.free_space_weight * v), float(f), float(v), X, m)
            for f, v, X, m in zip(fit, viol, Xs, M)
        ]

    return score


def best_scored_pose(
    score, model: ObjectModel, P: np.ndarray, starts: list, cfg: ObjectPoseConfig
) -> tuple:
    """The best (score, fit, violation, X, model points W) of the starts and their ICP
    refinements, then of the local grid around the cfg.local_search best distinct ones."""
    model_pcd = rr.point_cloud(model.points, model.normals)
    poses = []
    for X0 in starts:
        poses += [X0, refine(model_pcd, P, X0, cfg)]  # ICP may slide a pose off its start
    scored = sorted(score(poses), key=lambda e: -e[0])
    best = scored[0]
    searched: list[np.ndarray] = []
    for e in scored[: cfg.local_search]:  # the free-space term has no gradient ICP follows
        if any(same_pose(e[3], X, 0.1 * cfg.local_step, 0.1 * cfg.local_yaw_deg) for X in searched):
            continue  # starts often converge to one pose: its grid is searched once
        searched.append(e[3])
        best = max([best] + score(local_moves(e[3], cfg)), key=lambda e: e[0])
    return best


class ObjectPoseEstimator(LeafSystem):
    """Inputs "segmentation" (abstract Segmentation), "depth_image" (ImageDepth32F), "X_WC"
    (abstract RigidTransform); output "target_estimate" (abstract TargetEstimate with X_WO),
    computed on demand. The same output as the bags' TargetShapeEstimator, so the planners
    read either."""

    def __init__(
        self,
        model: ObjectModel,
        width: int,
        height: int,
        fov_y_deg: float,
        config: ObjectPoseConfig = ObjectPoseConfig(),
    ):
        super().__init__()
        self.set_name("target_estimator")
        check_object_pose_config(config)
        self._model, self._config = model, config
        self._camera = intrinsics(width, height, fov_y_deg)
        self._seg = self.DeclareAbstractInputPort(
            name="segmentation", model_value=AbstractValue.Make(Segmentation())
        )
        self._depth = self.DeclareAbstractInputPort(
            name="depth_image", model_value=AbstractValue.Make(ImageDepth32F(width, height))
        )
        self._X_WC = self.DeclareAbstractInputPort(
            name="X_WC", model_value=AbstractValue.Make(RigidTransform())
        )
        self.DeclareAbstractOutputPort(
            name="target_estimate",
            alloc=lambda: AbstractValue.Make(TargetEstimate()),
            calc=weak(self._calc),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    def _calc(self, context, output):
        seg = cast(Segmentation, self._seg.Eval(context))
        if seg.target_index is None:
            output.set_value(TargetEstimate(method="none", message="target not seen"))
            return
        depth = np.asarray(cast(ImageDepth32F, self._depth.Eval(context)).data, float)[:, :, 0]
        points = seg.regions[seg.target_index].points
        output.set_value(
            estimate_object_pose(
                self._model, points, depth, self._X_WC.Eval(context), self._camera, self._config
            )
        )
