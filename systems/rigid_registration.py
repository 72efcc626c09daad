"""Rigid registration of two point clouds with Open3D, in Open3D's own pipeline order:
  1. preprocess: voxel downsampling, normals, FPFH features;
  2. global: RANSAC on the FPFH feature matches (seeded);
  3. refine: ICP, a coarse then a fine pass (point-to-plane or point-to-point).
RigidRegistrationParams holds the parameters of the three stages; the estimators that register
clouds (the grasp metric, the object pose, the rigid stage of the bags' registration) each hold
one. Transforms are 4x4 and map the source cloud onto the target.
"""

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import open3d as o3d

from pile_retrieval.systems import checks

_reg = o3d.pipelines.registration
ICP_METHODS = ("point_to_plane", "point_to_point")


@dataclass
class PreprocessParams:
    # Voxel size of the downsampling, m (0: no downsampling).
    voxel: float = 0.005
    # Radius (m) and neighbour cap of the normal estimation.
    normal_radius: float = 0.012
    normal_max_nn: int = 30
    # Radius (m) and neighbour cap of the FPFH features.
    fpfh_radius: float = 0.025
    fpfh_max_nn: int = 60


@dataclass
class RansacParams:
    # Inlier distance of RANSAC and of its distance check, m.
    distance: float = 0.010
    # Iteration cap and confidence of the RANSAC convergence criteria.
    max_iterations: int = 1000
    confidence: float = 0.99
    # Keep only mutually nearest feature matches.
    mutual_filter: bool = False


@dataclass
class RefineParams:
    # "point_to_plane" (the target needs normals) or "point_to_point".
    method: str = "point_to_plane"
    # Coarse pass: correspondence distance (m) and iteration cap.
    coarse_distance: float = 0.03
    coarse_iterations: int = 10
    # Fine pass: correspondence distance (m) and iteration cap.
    distance: float = 0.010
    iterations: int = 20
    # A pass ending with fewer correspondences than this keeps the transform it started from.
    min_correspondences: int = 0


@dataclass
class RigidRegistrationParams:
    # Stage 1: downsampling, normals, FPFH.
    preprocess: PreprocessParams = field(default_factory=PreprocessParams)
    # Stage 2: RANSAC on FPFH matches.
    ransac: RansacParams = field(default_factory=RansacParams)
    # Stage 3: coarse-to-fine ICP.
    refine: RefineParams = field(default_factory=RefineParams)


def check_rigid_registration_params(p: RigidRegistrationParams) -> None:
    """Raises systems.checks.ConfigError naming the first bad field (e.g. 'ransac.distance')."""
    sub: Any  # each stage's params, checked by that stage's own check
    for name, sub, check in (
        ("preprocess", p.preprocess, _check_preprocess),
        ("ransac", p.ransac, _check_ransac),
        ("refine", p.refine, _check_refine),
    ):
        try:
            check(sub)
        except checks.ConfigError as e:
            raise e.within(name) from None


def _check_preprocess(p: PreprocessParams) -> None:
    checks.at_least(p, ("voxel",), 0.0)
    checks.at_least(p, ("normal_radius", "fpfh_radius"), 0.0, strict=True)
    checks.at_least(p, ("normal_max_nn", "fpfh_max_nn"), 1)


def _check_ransac(p: RansacParams) -> None:
    checks.at_least(p, ("distance",), 0.0, strict=True)
    checks.at_least(p, ("max_iterations",), 1)
    checks.in_range(p, "confidence", 0.0, 1.0)


def _check_refine(p: RefineParams) -> None:
    checks.choice(p, "method", ICP_METHODS)
    checks.at_least(p, ("coarse_distance", "distance"), 0.0, strict=True)
    checks.at_least(p, ("coarse_iterations", "iterations"), 1)
    checks.at_least(p, ("min_correspondences",), 0)


# ---------------------------------------------------------------------------------------------
# 1. Preprocess


def point_cloud(points, normals=None) -> o3d.geometry.PointCloud:
    """An Open3D cloud of (N, 3) points, with the given normals if any."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, float))
    return pcd


def downsample(pcd: o3d.geometry.PointCloud, p: PreprocessParams) -> o3d.geometry.PointCloud:
    """The cloud on a voxel grid of p.voxel (itself with voxel 0)."""
    return pcd.voxel_down_sample(p.voxel) if p.voxel > 0 else pcd


def estimate_normals(
    pcd: o3d.geometry.PointCloud, p: PreprocessParams, orient_towards: np.ndarray | None = None
) -> None:
    """Normals of the cloud (in place), oriented towards the point `orient_towards` when given."""
    pcd.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(radius=p.normal_radius, max_nn=p.normal_max_nn)
    )
    if orient_towards is not None:
        pcd.orient_normals_towards_camera_location(np.asarray(orient_towards, float))


def fpfh(pcd: o3d.geometry.PointCloud, p: PreprocessParams):
    """FPFH features of a cloud with normals."""
    return _reg.compute_fpfh_feature(  # type: ignore[call-arg]
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=p.fpfh_radius, max_nn=p.fpfh_max_nn)
    )


def features(
    pcd: o3d.geometry.PointCloud, p: PreprocessParams, orient_towards: np.ndarray | None = None
):
    """FPFH features of the cloud, after estimating its normals where it has none."""
    if not pcd.has_normals():
        estimate_normals(pcd, p, orient_towards)
    return fpfh(pcd, p)


def preprocess(
    pcd: o3d.geometry.PointCloud, p: PreprocessParams, orient_towards: np.ndarray | None = None
) -> tuple:
    """(downsampled cloud with normals, its FPFH features)."""
    pcd = downsample(pcd, p)
    return pcd, features(pcd, p, orient_towards)


# ---------------------------------------------------------------------------------------------
# 2. Global registration


def ransac(src, tgt, f_src, f_tgt, p: RansacParams, seed: int = 0):
    """Open3D's RANSAC on FPFH matches of src onto tgt (point-to-point estimation, 3 points
    a sample, edge-length 0.9 and distance checks), seeded; its RegistrationResult. Open3D's
    "too few correspondences" fallback is not logged."""
    o3d.utility.random.seed(int(seed))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        return _reg.registration_ransac_based_on_feature_matching(
            src,
            tgt,
            f_src,
            f_tgt,
            p.mutual_filter,
            p.distance,
            _reg.TransformationEstimationPointToPoint(False),
            3,
            [
                _reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                _reg.CorrespondenceCheckerBasedOnDistance(p.distance),
            ],
            _reg.RANSACConvergenceCriteria(p.max_iterations, p.confidence),
        )


# ---------------------------------------------------------------------------------------------
# 3. Refinement


def icp(src, tgt, T0, p: RefineParams) -> tuple:
    """Coarse-to-fine ICP of src onto tgt from T0 (4x4): (4x4 transform, the fine pass's
    RegistrationResult)."""
    est = (
        _reg.TransformationEstimationPointToPlane()
        if p.method == "point_to_plane"
        else _reg.TransformationEstimationPointToPoint(False)
    )
    T = T0
    r = None
    for dist, iters in ((p.coarse_distance, p.coarse_iterations), (p.distance, p.iterations)):
        r = _reg.registration_icp(
            src, tgt, dist, T, est, _reg.ICPConvergenceCriteria(max_iteration=iters)
        )
        if len(r.correspondence_set) >= p.min_correspondences:
            T = r.transformation
    return np.asarray(T).copy(), r
