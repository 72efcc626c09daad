"""Task-oriented grasp metric from demonstrations (thesis 001, Chapter 3).

Pipeline for one grasp (a scene cloud in camera frame C, the gripper pose X_CG, contact p_C):
  1. isolate_object: sphere of radius r around the contact point, RANSAC plane removal (Open3D
     segment_plane), DBSCAN (Open3D cluster_dbscan) keeping the contact point's cluster, and the
     camera-noise plane of Algorithm 2 (vectorised: the same 1 mm plane steps, no point loop).
  2. to_gripper_frame (systems/grasp_frames.py): p_G = X_CG^-1 p_C (Eq. 3.5), then minus the
     contact point (Eq. 3.6-3.7).
  3. prepare_cloud: 5 mm voxel grid, normals, FPFH features (computed once per cloud).
For a candidate c and a demonstration d (both prepared):
  4. register: RANSAC on FPFH -> ICP -> CPD rigid with scale (systems/cpd.py), Eq. 3.11;
     the RANSAC stage stops early and the identity (the clouds start roughly aligned in the
     gripper frame) competes with its result as ICP start.
  5. d_reg (Eq. 3.8-3.10), d_rot = ||I - R_total||_F (3.11-3.12), d_cp (3.13); past the thesis
     (its Sec. 5.2) d_rot_sym = min(d_rot, ||I - R_total F||), F the 180-deg turn about the
     approach axis z_G (a parallel-jaw gripper is symmetric under it).
  6. normalisation parameters per demonstration set from its n(n-1)/2 pairs (min-max, z-score,
     Eq. 3.14-3.15); d_sim* = d_rot* + d_cp* (3.16); m_suit = mean over the demonstrations, or
     over the best k by d_reg (3.17, Sec. 4.1.2). Lower m_suit = more suitable. The
     normalisation and m_suit are systems/suitability.py.
Candidates are proposed by systems/antipodal.py, ranked with registrations they share by
systems/grasp_ranking.py, and scored in a diagram by systems/task_grasp_metric_system.py.

Frames (systems/grasp_frames.py): C camera, G the robot's gripper (every X_CG this module takes
or returns is in G), H the thesis's hand frame. The clouds of PreparedCloud and the transforms
of PairMetrics are expressed in the normalised gripper frame (H translated so the contact point
is at the origin). d_reg, d_rot and d_cp do not depend on this choice (a fixed rotation of both
grasps' frames leaves them unchanged); the voxel grid and the ICP starts are laid in H.
"""

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from pile_retrieval.systems import rigid_registration as rr
from pile_retrieval.systems.checks import ConfigError, at_least, require
from pile_retrieval.systems.cpd import cpd_rigid
from pile_retrieval.systems.grasp_frames import FLIP, normalised_from_camera, to_gripper_frame
from pile_retrieval.systems.rigid_registration import (
    RigidRegistrationParams,
    check_rigid_registration_params,
)
from pile_retrieval.systems.suitability import NormParams, m_suit, rot_key

REGISTRATION_STARTS = ("global", "object_pose")
PIPELINE_VERSION = 4  # bump when register()/isolation change results (keys the evaluation cache)
# The raw metrics of a (candidate, demonstration) pair.
METRIC_KEYS = ("d_reg", "d_rot", "d_rot_sym", "d_cp")


@dataclass
class MetricParams:
    # --- isolation (Sec. 3.4.1) ---
    # Radius r of the sphere around the contact point, metres.
    sphere_radius: float = 0.20
    # The support plane is fitted on the points within this radius (>= r: a top grasp's sphere
    # holds little of the table, and a large flat face of the object could win the RANSAC).
    plane_radius: float = 0.30
    # Plane RANSAC: inlier distance (m), points per sample, iterations.
    plane_distance: float = 0.006
    plane_ransac_n: int = 3
    plane_iterations: int = 300
    # Voxel (m) the sphere is thinned to before plane/DBSCAN (speed; finer than `voxel`).
    isolation_voxel: float = 0.0025
    # DBSCAN neighbourhood (m) and minimum points.
    dbscan_eps: float = 0.02
    dbscan_min_points: int = 6
    # Contact point must lie within this distance of the cloud, metres.
    contact_tolerance: float = 0.012
    # Algorithm 2: fraction of the object's points allowed behind the plane, and its step (m).
    noise_fraction: float = 0.02
    noise_step: float = 0.001
    # Fewer points than this after isolation -> unscorable.
    min_points: int = 40
    # --- features and registration (Sec. 3.5.1) ---
    # Open3D's FPFH, RANSAC and coarse-to-fine point-to-plane ICP (contact points on a part
    # may differ by a few cm between grasps: the coarse pass), systems/rigid_registration.py.
    registration: RigidRegistrationParams = field(default_factory=RigidRegistrationParams)
    # ICP starts from the RANSAC pose only if its fitness beats the local starts by this much.
    global_margin: float = 0.10
    # Where registration starts: "global" (the thesis: the identity, its flip and RANSAC on
    # FPFH) or "object_pose" (where both clouds' object poses are known or estimated, the
    # alignment they imply; ICP and CPD refine it as after RANSAC). See register_from_poses.
    registration_start: str = "global"
    cpd_iterations: int = 20
    cpd_points: int = 200
    cpd_w: float = 0.1
    # --- metrics (Sec. 3.5.2) ---
    # k nearest neighbours of Eq. 3.8.
    dreg_k: int = 3
    seed: int = 0


def check_metric_params(p: MetricParams) -> None:
    """Raises ConfigError naming the first field of `p` the pipeline cannot use."""
    at_least(
        p,
        (
            "sphere_radius",
            "plane_radius",
            "plane_distance",
            "dbscan_eps",
            "contact_tolerance",
            "noise_step",
        ),
        0.0,
        strict=True,
    )
    at_least(p, ("isolation_voxel", "noise_fraction", "global_margin", "cpd_w", "seed"), 0.0)
    at_least(p, ("plane_ransac_n",), 3)
    at_least(
        p,
        (
            "plane_iterations",
            "dbscan_min_points",
            "min_points",
            "cpd_iterations",
            "cpd_points",
            "dreg_k",
        ),
        1,
    )
    require(p.noise_fraction < 1.0, "noise_fraction", p.noise_fraction, "0 <= value < 1")
    require(p.cpd_w < 1.0, "cpd_w", p.cpd_w, "0 <= value < 1")
    require(
        p.registration_start in REGISTRATION_STARTS,
        "registration_start",
        p.registration_start,
        " or ".join(repr(v) for v in REGISTRATION_STARTS),
    )
    try:
        check_rigid_registration_params(p.registration)
    except ConfigError as e:
        raise e.within("registration") from None
    require(
        p.registration.preprocess.voxel > 0,
        "registration.preprocess.voxel",
        p.registration.preprocess.voxel,
        "a number > 0.0",
    )


class Unscorable(ValueError):
    """A grasp the pipeline cannot score (contact point off the cloud, too few points...)."""


# ---------------------------------------------------------------------------------------------
# Pre-processing (Sec. 3.4).


def camera_noise_plane(points, p_cp, t, step=0.001):
    """Thesis Algorithm 2 without the point loop: the plane through p_cp with normal along the
    viewing ray n = p_cp / |p_cp| (camera at the origin) is shifted back in `step` increments
    until at most t points lie behind it; those points are removed. Returns the kept points."""
    points = np.asarray(points, float)
    n = p_cp / np.linalg.norm(p_cp)
    s = (points - p_cp) @ n  # signed distance behind the start plane
    if len(s) <= t:
        return points
    # (t+1)-th largest distance: the plane must be at or beyond it to leave <= t points behind.
    thr = np.partition(s, len(s) - t - 1)[len(s) - t - 1]
    k = max(0, int(np.ceil(thr / step - 1e-9)))
    behind = s > k * step
    return points[~behind]


def isolate_object(points_C, p_cp_C, params: MetricParams = MetricParams()) -> np.ndarray:
    """Object cloud (M, 3) in C around the contact point; raises Unscorable."""
    P = np.asarray(points_C, float)
    p_cp = np.asarray(p_cp_C, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise Unscorable("empty or malformed point cloud")
    P = P[np.isfinite(P).all(1)]
    d = np.linalg.norm(P - p_cp, axis=1)
    if len(d) == 0 or d.min() > params.contact_tolerance:
        raise Unscorable(
            f"contact point is {d.min() if len(d) else np.inf:.3f} m from the cloud "
            f"(> {params.contact_tolerance} m)"
        )
    wide = o3d.geometry.PointCloud(
        o3d.utility.Vector3dVector(P[d <= max(params.plane_radius, params.sphere_radius)])
    )
    if params.isolation_voxel > 0:
        wide = wide.voxel_down_sample(params.isolation_voxel)
    W = np.asarray(wide.points)
    inside = np.linalg.norm(W - p_cp, axis=1) <= params.sphere_radius  # (1) sphere
    keep = inside.copy()
    if len(W) >= 3 * params.plane_ransac_n:  # (2) plane
        o3d.utility.random.seed(params.seed)
        model, inl = wide.segment_plane(
            params.plane_distance, params.plane_ransac_n, params.plane_iterations
        )
        keep[np.asarray(inl, int)] = False
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(W[keep]))
    P = np.asarray(pcd.points)
    if len(P) < params.min_points:
        raise Unscorable(f"only {len(P)} points left after plane removal (< {params.min_points})")
    labels = np.asarray(pcd.cluster_dbscan(params.dbscan_eps, params.dbscan_min_points))  # (3)
    dd = np.linalg.norm(P - p_cp, axis=1)
    near = np.argsort(dd)[:20]
    near = near[(labels[near] >= 0) & (dd[near] <= params.contact_tolerance)]
    if len(near) == 0:
        raise Unscorable(
            "no object cluster at the contact point (it lies on the removed plane or on noise)"
        )
    P = P[labels == labels[near[0]]]
    t = int(np.floor(params.noise_fraction * len(P)))
    P = camera_noise_plane(P, p_cp, t, params.noise_step)  # (4)
    if len(P) < params.min_points:
        raise Unscorable(f"only {len(P)} points left after isolation (< {params.min_points})")
    return P


@dataclass
class PreparedCloud:
    """A cloud in the normalised gripper frame (to_gripper_frame), thinned, with normals and
    FPFH (computed once)."""

    points: np.ndarray
    pcd: object
    fpfh: object
    tree: cKDTree


def prepare_cloud(points_G, params: MetricParams = MetricParams()) -> PreparedCloud:
    # Normals point towards the gripper side (it comes from -z, behind the contact point).
    pcd, fpfh = rr.preprocess(
        rr.point_cloud(points_G),
        params.registration.preprocess,
        orient_towards=np.array([0.0, 0.0, -0.1]),
    )
    pts = np.asarray(pcd.points)
    return PreparedCloud(pts, pcd, fpfh, cKDTree(pts))


def process_grasp(points_C, X_CG, p_cp_C, params: MetricParams = MetricParams()) -> PreparedCloud:
    """Isolation + transformation + features of one grasp; raises Unscorable."""
    P = isolate_object(points_C, p_cp_C, params)
    return prepare_cloud(to_gripper_frame(P, X_CG, p_cp_C), params)


# ---------------------------------------------------------------------------------------------
# Registration and metrics (Sec. 3.5).


def rotation_distance(R):
    """Eq. 3.12 with the Frobenius norm: ||I - R||_F = 2 sqrt(2) |sin(theta / 2)|."""
    return float(np.linalg.norm(np.eye(3) - np.asarray(R)))


def symmetric_rotation_distance(R):
    """min over the grasp and its 180-deg flip about the approach axis (thesis 5.2)."""
    R = np.asarray(R)
    return min(rotation_distance(R), rotation_distance(R @ FLIP))


def contact_distance(T, cp_c=np.zeros(3), cp_d=np.zeros(3)):
    """Eq. 3.13: |p_cp(d) - T p_cp(c)| with T a 4x4 (similarity) transform."""
    T = np.asarray(T)
    return float(np.linalg.norm(np.asarray(cp_d) - (T[:3, :3] @ cp_c + T[:3, 3])))


def registration_distance(src_points, tgt_tree: cKDTree, tgt_points, k=3):
    """Eq. 3.8-3.10: mean distance to the k nearest neighbours in the other cloud, both ways."""
    k = max(1, min(k, len(tgt_points), len(src_points)))
    d1, _ = tgt_tree.query(src_points, k=k)
    d2, _ = cKDTree(src_points).query(tgt_points, k=k)
    return float(np.mean(d1) + np.mean(d2))


@dataclass
class PairMetrics:
    d_reg: float
    d_rot: float
    d_rot_sym: float
    d_cp: float
    # 4x4 similarity candidate (source) -> demonstration (target) and its rotation, both in the
    # normalised gripper frame.
    T: np.ndarray
    R_total: np.ndarray


def icp(src: PreparedCloud, tgt: PreparedCloud, T0, params: MetricParams = MetricParams()):
    """Coarse-to-fine ICP of src onto tgt from T0: ((fitness, -inlier rmse), 4x4 transform)."""
    T, r = rr.icp(src.pcd, tgt.pcd, T0, params.registration.refine)
    return (r.fitness, -r.inlier_rmse), T


def ransac(
    src: PreparedCloud, tgt: PreparedCloud, params: MetricParams = MetricParams()
) -> np.ndarray:
    """Seeded FPFH-RANSAC pose of src onto tgt (4x4): the global start of register()."""
    return rr.ransac(
        src.pcd, tgt.pcd, src.fpfh, tgt.fpfh, params.registration.ransac, params.seed
    ).transformation


def refine(
    src: PreparedCloud, tgt: PreparedCloud, T_icp, params: MetricParams = MetricParams()
) -> PairMetrics:
    """The last stage of register(): CPD (rigid, scale) of src moved by T_icp onto tgt, and the
    pair's metrics."""
    T_icp = np.asarray(T_icp, float)
    moved = src.points @ T_icp[:3, :3].T + T_icp[:3, 3]
    # CPD refines with scale on at most cpd_points points of each cloud (seeded subsample).
    rng = np.random.default_rng(params.seed)
    Xs = (
        tgt.points
        if len(tgt.points) <= params.cpd_points
        else tgt.points[rng.choice(len(tgt.points), params.cpd_points, replace=False)]
    )
    Ys = (
        moved
        if len(moved) <= params.cpd_points
        else moved[rng.choice(len(moved), params.cpd_points, replace=False)]
    )
    cpd = cpd_rigid(
        Xs,
        Ys,
        w=params.cpd_w,
        max_iterations=params.cpd_iterations,
        tolerance=1e-3,
        sigma2=params.registration.refine.distance**2,
    )
    T = cpd.matrix() @ T_icp
    R_total = cpd.R @ T_icp[:3, :3]  # Eq. 3.11: R_CPD R_ICP R_RANSAC (ICP's result holds R_RANSAC)
    final = cpd.apply(moved)
    return PairMetrics(
        d_reg=registration_distance(final, tgt.tree, tgt.points, params.dreg_k),
        d_rot=rotation_distance(R_total),
        d_rot_sym=symmetric_rotation_distance(R_total),
        d_cp=contact_distance(T),
        T=T,
        R_total=R_total,
    )


def register(
    src: PreparedCloud, tgt: PreparedCloud, params: MetricParams = MetricParams()
) -> PairMetrics:
    """RANSAC(FPFH) -> ICP -> CPD(rigid, scale) of src onto tgt and the pair's metrics."""
    # ICP starts: the identity and its 180-deg turn about the approach (the clouds of
    # similar grasps start roughly aligned, up to the gripper's symmetry), and the RANSAC pose,
    # which wins only if it overlaps clearly better (a global re-orientation must be earned).
    F = np.eye(4)
    F[:3, :3] = FLIP
    local = max((icp(src, tgt, np.eye(4), params), icp(src, tgt, F, params)), key=lambda r: r[0])
    T_icp = local[1]
    if local[0][0] + params.global_margin < 1.0:  # else RANSAC cannot win: skip it (early stop)
        glob = icp(src, tgt, ransac(src, tgt, params), params)
        if glob[0][0] > local[0][0] + params.global_margin:
            T_icp = glob[1]
    return refine(src, tgt, T_icp, params)


def pose_start(X_HO_src, X_HO_tgt) -> np.ndarray:
    """The alignment of src onto tgt that their object poses imply (each X_HO: the object's
    frame O in that cloud's normalised gripper frame): a point of O seen in src at X_HO_src o
    lies in tgt at X_HO_tgt o."""
    return np.asarray(X_HO_tgt, float) @ np.linalg.inv(np.asarray(X_HO_src, float))


def register_from_poses(
    src: PreparedCloud,
    tgt: PreparedCloud,
    X_HO_src,
    X_HO_tgt,
    params: MetricParams = MetricParams(),
) -> PairMetrics:
    """registration_start "object_pose": ICP -> CPD of src onto tgt from pose_start. Where the
    object's pose is known in both clouds (a demonstrator's record, the robot's estimate of its
    target), that alignment replaces the identity / flip / RANSAC starts of register(): on a
    near-symmetric object (a mug's rim seen from above fits at any turn about its axis) those
    find an optimum that says nothing about which part the grasp holds."""
    return refine(src, tgt, icp(src, tgt, pose_start(X_HO_src, X_HO_tgt), params)[1], params)


# ---------------------------------------------------------------------------------------------
# Demonstration sets and candidate scoring (Sec. 3.5.3).


@dataclass
class GraspRecord:
    """One grasp: scene cloud (N, 3) in C, pose X_CG (4x4, robot G), contact point p_C (3,)."""

    cloud_C: np.ndarray
    X_CG: np.ndarray
    p_C: np.ndarray
    # The object's pose in C where it is known (a demonstrator's record), else None.
    X_CO: np.ndarray | None = None


@dataclass
class DemoSet:
    """Prepared demonstrations of one task with the set's normalisation parameters."""

    task: str
    clouds: list  # PreparedCloud per usable demonstration
    rot: NormParams
    rot_sym: NormParams
    cp: NormParams
    skipped: int = 0  # unscorable demonstrations left out
    # The pairs' metrics: {(i, j): {"d_reg", "d_rot", "d_rot_sym", "d_cp"}}, i < j.
    pairs: dict = field(default_factory=dict)
    # Per usable demonstration, its object frame in its normalised gripper frame (X_HO), when
    # the set was registered from object poses (registration_start "object_pose"), else None.
    X_HO: list | None = None

    def rot_params(self, symmetric: bool) -> NormParams:
        """The normalisation parameters of rot_key(symmetric)."""
        return self.rot_sym if symmetric else self.rot


def demo_m_suit(per, demo: DemoSet, normalization="minmax", k=None, symmetric=False):
    """m_suit (Eq. 3.16-3.17) of one candidate against demo's demonstrations: `per` maps each of
    METRIC_KEYS to one raw value per demonstration; d_rot is rot_key(symmetric). Returns m_suit's
    (m_suit, mean d_rot*, mean d_cp*, indices used)."""
    return m_suit(
        per[rot_key(symmetric)],
        per["d_cp"],
        per["d_reg"],
        demo.rot_params(symmetric),
        demo.cp,
        normalization,
        k,
    )


def _map(fn, items, workers):
    if workers <= 1 or len(items) < 2:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(workers) as ex:
        return list(ex.map(fn, items))


def build_demo_set(task, records, params: MetricParams = MetricParams(), workers=1) -> DemoSet:
    """The demonstrations of one task prepared, and their pairs registered (registration_start:
    "object_pose" needs every record's X_CO)."""
    by_pose = params.registration_start == "object_pose"
    if by_pose and any(r.X_CO is None for r in records):
        raise ValueError(
            f"task '{task}': registration_start 'object_pose' needs the object's pose "
            f"(X_CO) in every demonstration record"
        )
    clouds, X_HO, skipped = [], [], 0
    for r in records:
        try:
            clouds.append(process_grasp(r.cloud_C, r.X_CG, r.p_C, params))
        except Unscorable:
            skipped += 1
            continue
        if by_pose:
            X_HO.append(normalised_from_camera(r.X_CG, r.p_C) @ np.asarray(r.X_CO, float))
    if len(clouds) < 2:
        raise ValueError(f"task '{task}': fewer than 2 usable demonstrations")
    pairs = [(i, j) for i in range(len(clouds)) for j in range(i + 1, len(clouds))]
    if by_pose:
        pm = _map(
            lambda ij: register_from_poses(
                clouds[ij[0]], clouds[ij[1]], X_HO[ij[0]], X_HO[ij[1]], params
            ),
            pairs,
            workers,
        )
    else:
        pm = _map(lambda ij: register(clouds[ij[0]], clouds[ij[1]], params), pairs, workers)
    table = {ij: {k: float(getattr(p, k)) for k in METRIC_KEYS} for ij, p in zip(pairs, pm)}
    return DemoSet(
        task,
        clouds,
        NormParams.of([p.d_rot for p in pm]),
        NormParams.of([p.d_rot_sym for p in pm]),
        NormParams.of([p.d_cp for p in pm]),
        skipped,
        table,
        X_HO if by_pose else None,
    )


@dataclass
class GraspScore:
    """Score of one candidate for one task. scorable=False: m_suit is inf, `reason` says why."""

    scorable: bool
    m_suit: float = float("inf")
    d_rot: float = float("inf")  # mean normalised d_rot* over the demonstrations used
    d_cp: float = float("inf")  # mean normalised d_cp*
    reason: str = ""
    per_demo: dict = field(default_factory=dict)  # raw arrays: d_reg, d_rot, d_rot_sym, d_cp


def score_candidate(
    demo: DemoSet,
    cand: PreparedCloud,
    params: MetricParams = MetricParams(),
    normalization="minmax",
    k=None,
    symmetry=False,
    workers=1,
    X_HO=None,
) -> GraspScore:
    """One candidate against every demonstration; X_HO: the object's frame in the candidate's
    normalised frame, which (with a set registered from poses, demo.X_HO) starts each
    registration from the poses (register_from_poses) instead of register()'s starts."""
    if X_HO is not None and demo.X_HO is not None:
        pm = _map(
            lambda j: register_from_poses(cand, demo.clouds[j], X_HO, demo.X_HO[j], params),
            range(len(demo.clouds)),
            workers,
        )
    else:
        pm = _map(lambda d: register(cand, d, params), demo.clouds, workers)
    per = {key: np.array([getattr(p, key) for p in pm]) for key in METRIC_KEYS}
    m, r, c, _ = demo_m_suit(per, demo, normalization, k, symmetry)
    return GraspScore(True, m, r, c, "", per)


def score_candidates(
    demo: DemoSet,
    cloud_C,
    candidates,
    params: MetricParams = MetricParams(),
    normalization="minmax",
    k=None,
    symmetry=False,
    workers=1,
    X_CO=None,
) -> list:
    """The per-candidate path: each candidate ((X_CG, p_C) or CandidateGrasp) isolated, transformed
    and registered on its own; a GraspScore per candidate, in order. X_CO: the object's
    estimated pose in C (see score_candidate)."""
    scores = []
    for c in candidates:
        X, p = (c.X_CG, c.p_C) if hasattr(c, "X_CG") else c
        try:
            prep = process_grasp(cloud_C, X, p, params)
        except Unscorable as e:
            scores.append(GraspScore(False, reason=str(e)))
            continue
        X_HO = None if X_CO is None else normalised_from_camera(X, p) @ np.asarray(X_CO, float)
        scores.append(
            score_candidate(demo, prep, params, normalization, k, symmetry, workers, X_HO)
        )
    return scores
