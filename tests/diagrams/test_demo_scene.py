"""The demonstration scene (diagrams/demo_scene.py): diagram ports, noise model, demonstrator."""

import numpy as np
import pytest

from pile_retrieval.diagrams import demo_scene as ds
from pile_retrieval.models.household import OBJECTS_DIR, load_object_spec
from pile_retrieval.models.robot import GRIPPER

OBJECTS = OBJECTS_DIR


def test_kinect_noise_matches_the_axial_model_on_a_flat_wall():
    depth = np.full((120, 160), 1.0, np.float32)
    noise = ds.KinectV1Noise()
    z = ds.kinect_v1_depth_noise(depth, 290.0, noise, np.random.default_rng(0))
    sigma = noise.axial_a + noise.axial_b * (1.0 - noise.axial_z0) ** 2
    step = 1.0 / (noise.focal_px * noise.baseline * noise.subpixel)  # quantisation at 1 m
    assert np.nanstd(z) == pytest.approx(np.sqrt(sigma**2 + step**2 / 12), rel=0.2)
    # depth is quantised to 1/8-pixel disparity steps
    disp = noise.focal_px * noise.baseline / z[np.isfinite(z)] * noise.subpixel
    assert np.allclose(disp, np.round(disp), atol=1e-2)
    # same seed, same image
    z2 = ds.kinect_v1_depth_noise(depth, 290.0, noise, np.random.default_rng(0))
    assert np.array_equal(z, z2, equal_nan=True)


def test_back_projection_inverts_the_pinhole_model():
    depth = np.full((4, 6), 2.0, np.float32)
    depth[0, 0] = np.nan
    pts, idx = ds.back_project(depth, fx=100.0, fy=100.0, cx=3.0, cy=2.0)
    assert len(pts) == 23 and idx[0] == 1
    # pixel (u=5, v=3) -> x = (5 - 3) * 2 / 100, y = (3 - 2) * 2 / 100
    assert np.allclose(pts[-1], [0.04, 0.02, 2.0])


def test_demonstrator_records_grasps_on_the_part_within_the_cone():
    spec = load_object_spec(OBJECTS / "mug_a.yaml")
    cfg = ds.DemoConfig(grasps=4, grasps_per_pose=2)
    scene = ds.build_demo_scene(spec, cfg)
    assert scene.noise.get_name() == "kinect_v1_noise"
    for name in ("seed",):
        assert scene.diagram.HasInputPort(name)
    for name in ("point_cloud", "depth_image"):
        assert scene.diagram.HasOutputPort(name)
    d = ds.record_demonstrations(spec, "pour", cfg, scene)
    assert len(d.clouds) == 4 and d.X_CG.shape == (4, 4, 4) and d.p_C.shape == (4, 3)
    t = spec.task("pour")
    for cloud, X, p, Xco in zip(d.clouds, d.X_CG, d.p_C, d.X_CO):
        R = X[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.min(np.linalg.norm(cloud - p, axis=1)) < 1e-6  # the contact is a cloud point
        X_OC = np.linalg.inv(Xco)
        p_O = X_OC[:3, :3] @ p + X_OC[:3, 3]
        assert np.all(np.abs(p_O - t.part.center) <= 0.5 * np.asarray(t.part.size) + 0.008)
        a_O = X_OC[:3, :3] @ R[:, 2]
        assert (
            np.degrees(np.arccos(np.clip(a_O @ t.approach.axis, -1, 1)))
            <= t.approach.cone_deg + 1e-6
        )
        # robot G: right-handed, its origin (the pad centre) on the approach line through the
        # demonstrated surface point, the fingertips grasp_depth past it; the recorded contact
        # is the noisy cloud point nearest that surface point
        assert np.allclose(np.cross(R[:, 1], R[:, 2]), R[:, 0])
        r = p - X[:3, 3]
        assert r @ R[:, 2] == pytest.approx(GRIPPER.tip_offset - cfg.grasp_depth, abs=0.01)
        assert np.linalg.norm(r - (r @ R[:, 2]) * R[:, 2]) < 0.01
    # the object moved between the two pose groups, not within one
    assert np.allclose(d.X_CO[0], d.X_CO[1]) and not np.allclose(d.X_CO[1], d.X_CO[2])
    # deterministic from the seed
    d2 = ds.record_demonstrations(spec, "pour", cfg, scene)
    assert np.allclose(d.X_CG, d2.X_CG) and np.array_equal(d.clouds[3], d2.clouds[3])


def test_gripper_pose_closes_along_y_G():
    X = ds.gripper_pose(
        np.array([0.1, 0.0, 0.05]),
        np.array([0.0, 0.0, -1.0]),
        np.array([1.0, 0.0, 0.3]),
        GRIPPER,
        0.03,
    )
    R = X[:3, :3]
    assert (
        np.allclose(R[:, 2], [0, 0, -1])
        and np.allclose(R[:, 1], [1, 0, 0])
        and np.allclose(R[:, 0], [0, 1, 0])
    )
    assert np.linalg.det(R) == pytest.approx(1.0)
    # the fingertips (tip_offset beyond G along z_G) reach 3 cm past the contact
    assert np.allclose(X[:3, 3] + GRIPPER.tip_offset * R[:, 2], [0.1, 0.0, 0.02])
    with pytest.raises(ValueError, match="grasp_depth"):
        ds.gripper_pose(
            np.zeros(3), np.array([0.0, 0.0, -1.0]), np.array([1.0, 0, 0]), GRIPPER, 0.5
        )


def test_cache_key_follows_the_config_and_the_gripper():
    spec = load_object_spec(OBJECTS / "mug_a.yaml")
    k = ds.demo_cache_key(spec, "pour", ds.DemoConfig())
    assert k == ds.demo_cache_key(spec, "pour", ds.DemoConfig())
    assert k != ds.demo_cache_key(spec, "handover", ds.DemoConfig())
    assert k != ds.demo_cache_key(spec, "pour", ds.DemoConfig(grasp_depth=0.02))
    wide = ds.DemoConfig()
    wide.gripper.max_opening = 0.2
    assert k != ds.demo_cache_key(spec, "pour", wide) and GRIPPER.max_opening != 0.2
