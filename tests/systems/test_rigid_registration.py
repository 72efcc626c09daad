"""systems/rigid_registration.py: preprocess, RANSAC on FPFH and ICP recover a known transform
of a synthetic cloud; the nested parameters are checked with their dotted field names."""

import numpy as np
import pytest

from pile_retrieval.systems import rigid_registration as rr
from pile_retrieval.systems.checks import ConfigError


def _cloud(rng):
    # an L-shaped block: asymmetric, so its pose is unique
    a = rng.uniform([-0.04, -0.01, 0.0], [0.04, 0.01, 0.02], (1500, 3))
    b = rng.uniform([0.02, -0.01, 0.0], [0.04, 0.01, 0.10], (1500, 3))
    return np.vstack([a, b])


def _pose(yaw, t):
    c, s = np.cos(yaw), np.sin(yaw)
    X = np.eye(4)
    X[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    X[:3, 3] = t
    return X


def test_ransac_then_icp_recover_a_known_transform():
    rng = np.random.default_rng(0)
    P = _cloud(rng)
    X_true = _pose(0.6, [0.01, -0.02, 0.005])
    Q = P @ X_true[:3, :3].T + X_true[:3, 3]
    p = rr.RigidRegistrationParams()
    src, f_src = rr.preprocess(rr.point_cloud(P), p.preprocess, orient_towards=[0, 0, 1.0])
    tgt, f_tgt = rr.preprocess(rr.point_cloud(Q), p.preprocess, orient_towards=[0, 0, 1.0])
    assert src.has_normals() and f_src.num() == len(src.points)
    glob = rr.ransac(
        src,
        tgt,
        f_src,
        f_tgt,
        rr.RansacParams(distance=0.01, max_iterations=20000, confidence=0.999),
        seed=0,
    )
    T, res = rr.icp(src, tgt, glob.transformation, p.refine)
    assert res.fitness > 0.9
    assert np.allclose(T[:3, :3], X_true[:3, :3], atol=0.02)
    assert np.allclose(T[:3, 3], X_true[:3, 3], atol=0.003)
    T2, _ = rr.icp(
        src,
        tgt,
        np.asarray(glob.transformation),
        rr.RefineParams(method="point_to_point", iterations=40),
    )
    assert np.allclose(T2[:3, 3], X_true[:3, 3], atol=0.003)


def test_icp_keeps_its_start_below_min_correspondences():
    rng = np.random.default_rng(1)
    P = _cloud(rng)
    far = P + [1.0, 0.0, 0.0]  # out of every correspondence distance
    T0 = _pose(0.1, [0.0, 0.0, 0.0])
    T, res = rr.icp(
        rr.point_cloud(P),
        rr.point_cloud(far),
        T0,
        rr.RefineParams(method="point_to_point", min_correspondences=3),
    )
    assert len(res.correspondence_set) == 0 and np.array_equal(T, T0)


def test_downsample_with_voxel_zero_keeps_the_cloud():
    pcd = rr.point_cloud(np.random.default_rng(2).uniform(0, 0.1, (200, 3)))
    assert rr.downsample(pcd, rr.PreprocessParams(voxel=0.0)) is pcd
    assert len(rr.downsample(pcd, rr.PreprocessParams(voxel=0.05)).points) < 200


@pytest.mark.parametrize(
    "params, field",
    [
        (
            rr.RigidRegistrationParams(preprocess=rr.PreprocessParams(fpfh_radius=0.0)),
            "preprocess.fpfh_radius",
        ),
        (rr.RigidRegistrationParams(ransac=rr.RansacParams(confidence=1.5)), "ransac.confidence"),
        (rr.RigidRegistrationParams(refine=rr.RefineParams(method="plane")), "refine.method"),
        (rr.RigidRegistrationParams(refine=rr.RefineParams(iterations=0)), "refine.iterations"),
    ],
)
def test_bad_parameters_name_their_dotted_field(params, field):
    rr.check_rigid_registration_params(rr.RigidRegistrationParams())
    with pytest.raises(ConfigError) as e:
        rr.check_rigid_registration_params(params)
    assert e.value.field == field
