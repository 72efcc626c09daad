"""Known-answer tests of the grasp-metric pipeline (systems/grasp_metric.py, systems/cpd.py), its
frames (systems/grasp_frames.py), the antipodal sampler (systems/antipodal.py), the object specs
(models/household.py) and the TaskGraspMetric system (systems/task_grasp_metric_system.py)."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree
from scipy.stats import spearmanr

from pile_retrieval.models.household import OBJECTS_DIR, SpecError, load_object_spec
from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems import grasp_frames as gf
from pile_retrieval.systems import grasp_metric as gm
from pile_retrieval.systems import grasp_ranking as gr
from pile_retrieval.systems import suitability
from pile_retrieval.systems.antipodal import sample_antipodal_grasps
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.cpd import cpd_rigid
from pile_retrieval.systems.rigid_registration import (
    PreprocessParams,
    RansacParams,
    RigidRegistrationParams,
)
from pile_retrieval.systems.task_grasp_metric_system import CandidateGrasp, TaskGraspMetric

OBJECTS = OBJECTS_DIR


def rot(axis, ang):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


def sphere_surface(center, radius, n, rng):
    v = rng.normal(size=(n, 3))
    return np.asarray(center) + radius * v / np.linalg.norm(v, axis=1, keepdims=True)


def plane_and_two_blobs(rng):
    """Camera-frame scene: a table plane (normal tilted towards the camera) and two blobs on it."""
    u, v = np.meshgrid(np.linspace(-0.25, 0.25, 120), np.linspace(-0.25, 0.25, 120))
    n = np.array([0.0, -0.8, -0.6])  # plane normal, facing the camera at the origin
    e1 = np.array([1.0, 0.0, 0.0])
    e2 = np.cross(n, e1)
    c0 = np.array([0.0, 0.1, 0.8])
    table = (
        c0
        + u.reshape(-1, 1) * e1
        + v.reshape(-1, 1) * e2
        + rng.normal(scale=0.001, size=(u.size, 1)) * n
    )
    a_c = c0 + 0.03 * n - 0.06 * e1
    b_c = c0 + 0.03 * n + 0.06 * e1
    blob_a = sphere_surface(a_c, 0.03, 1500, rng)
    blob_b = sphere_surface(b_c, 0.03, 1500, rng)
    return np.vstack([table, blob_a, blob_b]), a_c, b_c


def test_isolation_keeps_the_touched_blob_only():
    rng = np.random.default_rng(0)
    cloud, a_c, b_c = plane_and_two_blobs(rng)
    p_cp = a_c + 0.03 * (np.array([0.0, 0.0, 0.0]) - a_c) / np.linalg.norm(a_c)  # front of blob A
    p_cp = cloud[np.argmin(np.linalg.norm(cloud - p_cp, axis=1))]
    obj = gm.isolate_object(cloud, p_cp, gm.MetricParams())
    d_a = np.linalg.norm(obj - a_c, axis=1)
    d_b = np.linalg.norm(obj - b_c, axis=1)
    assert len(obj) > 100
    assert np.all(d_a < 0.034), "points that are not on blob A survived"
    assert np.all(d_b > 0.05)


def test_camera_noise_plane_removes_the_rear_points():
    # points on the viewing ray of the contact point at 0..19 mm behind it, and one in front
    p_cp = np.array([0.0, 0.0, 1.0])
    pts = np.array([[0.0, 0.0, 1.0 + 0.001 * k + 0.0005] for k in range(20)] + [[0.0, 0.0, 0.99]])
    kept = gm.camera_noise_plane(pts, p_cp, t=3, step=0.001)
    assert len(kept) == len(pts) - 3
    assert kept[:, 2].max() < 1.0 + 0.001 * 17 + 0.0006
    assert len(gm.camera_noise_plane(pts, p_cp, t=100)) == len(pts)


def test_rotation_distance_known_answers():
    assert gm.rotation_distance(np.eye(3)) == pytest.approx(0.0)
    assert gm.rotation_distance(rot([1, 0, 0], np.pi / 2)) == pytest.approx(2.0)
    assert gm.rotation_distance(rot([0, 1, 0], np.pi)) == pytest.approx(2 * math.sqrt(2))
    theta = 0.3
    assert gm.rotation_distance(rot([0, 0, 1], theta)) == pytest.approx(
        2 * math.sqrt(2) * math.sin(theta / 2)
    )
    # gripper symmetry: a 180-deg turn about the approach axis z_G is no difference ...
    assert gm.symmetric_rotation_distance(rot([0, 0, 1], np.pi)) == pytest.approx(0.0, abs=1e-9)
    assert gm.symmetric_rotation_distance(rot([0, 0, 1], np.pi - 0.2)) == pytest.approx(
        gm.rotation_distance(rot([0, 0, 1], 0.2))
    )
    # ... but one about another axis is
    assert gm.symmetric_rotation_distance(rot([1, 0, 0], np.pi / 2)) == pytest.approx(2.0)


def test_gripper_frame_normalisation_puts_the_contact_at_the_origin():
    rng = np.random.default_rng(1)
    X = np.eye(4)
    X[:3, :3] = rot([1, 2, 3], 0.7)
    X[:3, 3] = [0.1, -0.2, 0.9]
    pts = rng.normal(size=(50, 3))
    out = gf.to_gripper_frame(np.vstack([pts, pts[7]]), X, pts[7])
    assert np.allclose(out[-1], 0.0)
    # distances are preserved (rigid)
    assert np.allclose(np.linalg.norm(out[0] - out[1]), np.linalg.norm(pts[0] - pts[1]))


def _pose(R, p):
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = p
    return X


def test_thesis_frame_closes_along_the_grippers_y():
    # a grasp approaching along C's z and closing along C's x: the robot's G has y_G = x_C,
    # x_G = y_G x z_G = -y_C; the thesis frame H closes along x_H, so x_H = x_C
    X_CG = _pose(np.column_stack([[0, -1, 0], [1, 0, 0], [0, 0, 1]]), [0.1, 0.2, 0.7])
    X_CH = gf.thesis_from_gripper(X_CG)
    assert np.allclose(X_CH[:3, 0], [1, 0, 0]) and np.allclose(X_CH[:3, 2], [0, 0, 1])
    assert np.allclose(X_CH[:3, :3].T @ X_CH[:3, :3], np.eye(3)) and np.linalg.det(
        X_CH[:3, :3]
    ) == pytest.approx(1)
    assert np.allclose(X_CH[:3, 3], X_CG[:3, 3])
    # the inverse undoes it
    X = _pose(rot([1, 2, 3], 0.7), [0.1, -0.2, 0.9])
    assert np.allclose(gf.gripper_from_thesis(gf.thesis_from_gripper(X)), X, atol=1e-15)
    assert np.allclose(gf.thesis_from_gripper(gf.gripper_from_thesis(X)), X, atol=1e-15)


def test_a_grasp_given_in_G_gives_the_thesis_frame_cloud():
    # a thesis-frame pose converted to G and back into to_gripper_frame yields the cloud of
    # Eq. 3.5-3.7 in H, whatever the origin of X_CG (the contact is subtracted)
    rng = np.random.default_rng(11)
    X_CH = _pose(rot([0, 1, 1], 0.4), [0.0, 0.05, 0.6])
    pts, p = rng.normal(size=(30, 3)), rng.normal(size=3)
    expected = (pts - p) @ X_CH[:3, :3]
    X_CG = gf.gripper_from_thesis(X_CH)
    assert np.allclose(gf.to_gripper_frame(pts, X_CG, p), expected)
    X_CG[:3, 3] += [0.3, -0.1, 0.2]
    assert np.allclose(gf.to_gripper_frame(pts, X_CG, p), expected)


def test_pair_metrics_do_not_depend_on_the_frame_they_are_computed_in():
    # d_reg, d_rot, d_cp of two grasps come out the same when both clouds are expressed in H or
    # in G (a fixed 90-deg turn about the approach), up to the pipeline's own repeatability:
    # the voxel grid is laid along the frame's axes, so the thinned points differ
    rng = np.random.default_rng(12)
    P = _blob_cloud_G(rng)
    R = rot([0, 0, 1], np.deg2rad(30)) @ rot([1, 0, 0], np.deg2rad(10))
    R_GH = gf.thesis_from_gripper(np.eye(4))[:3, :3]
    in_H = gm.register(gm.prepare_cloud(P @ R.T), gm.prepare_cloud(P))
    in_G = gm.register(gm.prepare_cloud(P @ R.T @ R_GH.T), gm.prepare_cloud(P @ R_GH.T))
    for pm in (in_H, in_G):
        assert pm.d_rot == pytest.approx(gm.rotation_distance(R), abs=0.08)
        assert pm.d_cp < 0.005
    assert in_G.d_rot == pytest.approx(in_H.d_rot, abs=0.05)
    assert in_G.d_reg == pytest.approx(in_H.d_reg, rel=0.05)


def test_metric_params_are_checked():
    gm.check_metric_params(gm.MetricParams())
    with pytest.raises(ConfigError, match="field 'registration.preprocess.voxel' is -0.1"):
        gm.check_metric_params(
            gm.MetricParams(
                registration=RigidRegistrationParams(preprocess=PreprocessParams(voxel=-0.1))
            )
        )
    with pytest.raises(ConfigError, match="field 'registration.preprocess.voxel' is 0.0"):
        gm.check_metric_params(
            gm.MetricParams(
                registration=RigidRegistrationParams(preprocess=PreprocessParams(voxel=0.0))
            )
        )
    with pytest.raises(ConfigError, match="field 'registration.ransac.confidence'"):
        gm.check_metric_params(
            gm.MetricParams(
                registration=RigidRegistrationParams(ransac=RansacParams(confidence=2.0))
            )
        )


def _blob_cloud_G(rng):
    # an L-shaped object in the gripper frame, contact at the origin
    a = rng.uniform([-0.04, -0.01, 0.0], [0.04, 0.01, 0.02], (800, 3))
    b = rng.uniform([0.02, -0.01, 0.0], [0.04, 0.01, 0.10], (800, 3))
    return np.vstack([a, b])


def test_identical_grasps_have_zero_distances():
    rng = np.random.default_rng(2)
    prep = gm.prepare_cloud(_blob_cloud_G(rng))
    pm = gm.register(prep, prep)
    assert pm.d_cp == pytest.approx(0.0, abs=2e-3)
    assert pm.d_rot == pytest.approx(0.0, abs=0.05)
    assert pm.d_reg < 0.01


def test_registration_recovers_a_known_rotation():
    rng = np.random.default_rng(3)
    P = _blob_cloud_G(rng)
    R = rot([0, 0, 1], np.deg2rad(40))
    src = gm.prepare_cloud(P @ R.T)  # the same object seen from a grasp turned by 40 deg
    tgt = gm.prepare_cloud(P)
    pm = gm.register(src, tgt)
    # the registration undoes R: R_total ~ R^T, so d_rot ~ ||I - R||
    assert pm.d_rot == pytest.approx(gm.rotation_distance(R), abs=0.08)
    assert pm.d_cp < 0.01


def test_normalisation_parameters_from_a_hand_computed_set():
    p = suitability.norm_params_from_pairs([1.0, 2.0, 3.0, 4.0])
    assert (p.min, p.max, p.mean) == (1.0, 4.0, 2.5)
    assert p.std == pytest.approx(math.sqrt(1.25))
    assert p.apply(2.5, "minmax") == pytest.approx(0.5)
    assert p.apply(4.0, "zscore") == pytest.approx(1.5 / math.sqrt(1.25))
    with pytest.raises(ValueError, match="allowed: minmax, zscore"):
        p.apply(1.0, "l2")


def test_m_suit_is_the_mean_of_normalised_sums_and_best_k_uses_d_reg():
    rp = suitability.NormParams(0.0, 2.0, 1.0, 1.0)
    cp = suitability.NormParams(0.0, 0.1, 0.05, 0.05)
    d_rot = np.array([0.0, 1.0, 2.0])
    d_cp = np.array([0.0, 0.05, 0.1])
    d_reg = np.array([0.3, 0.1, 0.2])
    m, r, c, idx = suitability.m_suit(d_rot, d_cp, d_reg, rp, cp, "minmax")
    assert m == pytest.approx((0 + 0 + 0.5 + 0.5 + 1 + 1) / 3)
    m2, _, _, idx2 = suitability.m_suit(d_rot, d_cp, d_reg, rp, cp, "minmax", k=2)
    assert list(idx2) == [1, 2]
    assert m2 == pytest.approx((1.0 + 2.0) / 2)


def test_demo_m_suit_takes_d_rot_sym_and_its_parameters_only_with_symmetry():
    rp = suitability.NormParams(0.0, 2.0, 1.0, 1.0)
    rp_sym = suitability.NormParams(0.0, 1.0, 0.5, 0.5)
    cp = suitability.NormParams(0.0, 0.1, 0.05, 0.05)
    demo = gm.DemoSet("t", [None, None], rp, rp_sym, cp)
    per = {"d_reg": [0.3, 0.1], "d_rot": [2.0, 1.0], "d_rot_sym": [0.5, 0.25], "d_cp": [0.1, 0.0]}
    assert suitability.rot_key(False) == "d_rot" and suitability.rot_key(True) == "d_rot_sym"
    assert demo.rot_params(False) is rp and demo.rot_params(True) is rp_sym
    assert gm.demo_m_suit(per, demo)[0] == pytest.approx((1.0 + 1.0 + 0.5 + 0.0) / 2)
    assert gm.demo_m_suit(per, demo, symmetric=True)[0] == pytest.approx(
        (0.5 + 1.0 + 0.25 + 0.0) / 2
    )
    assert gm.demo_m_suit(per, demo, "minmax", 1, True)[0] == pytest.approx(0.25)


def test_cpd_recovers_a_similarity_transform():
    rng = np.random.default_rng(4)
    Y = rng.uniform(-0.05, 0.05, (300, 3)) * [1.0, 0.6, 0.3]
    R = rot([1, 1, 0], np.deg2rad(20))
    X = 1.1 * Y @ R.T + [0.01, -0.02, 0.005]
    res = cpd_rigid(X, Y, max_iterations=100)
    err = np.degrees(np.arccos(np.clip((np.trace(res.R @ R.T) - 1) / 2, -1, 1)))
    assert err < 1.0
    assert res.s == pytest.approx(1.1, abs=0.01)
    assert np.allclose(res.apply(Y), X, atol=2e-3)


def test_cpd_matches_pycpd():
    pycpd = pytest.importorskip("pycpd")
    rng = np.random.default_rng(5)
    Y = rng.uniform(-0.05, 0.05, (200, 3)) * [1.0, 0.6, 0.3]
    X = 0.95 * Y @ rot([0, 1, 1], 0.3).T + 0.01 + rng.normal(scale=5e-4, size=Y.shape)
    ours = cpd_rigid(X, Y, max_iterations=100, tolerance=1e-3)
    _, (s, R, t) = pycpd.RigidRegistration(X=X, Y=Y, max_iterations=100, tolerance=1e-3).register()
    err = np.degrees(np.arccos(np.clip((np.trace(ours.R @ np.asarray(R)) - 1) / 2, -1, 1)))
    assert err < 0.2
    assert ours.s == pytest.approx(float(s), abs=1e-3)


# ---------------------------------------------------------------------------------------------
# Specs.


def _write_spec(tmp_path, **over):
    spec = yaml.safe_load((OBJECTS / "mug_a.yaml").read_text())
    spec["mesh"] = str(OBJECTS / "mug_a.obj")
    for k, v in over.items():
        spec[k] = v
    p = tmp_path / "obj.yaml"
    p.write_text(yaml.safe_dump(spec))
    return p, spec


def test_shipped_specs_load():
    assert len(list(OBJECTS.glob("*.yaml"))) >= 7
    for p in sorted(OBJECTS.glob("*.yaml")):
        s = load_object_spec(p)
        assert Path(s.mesh).is_file() and len(s.tasks) == 2


def test_bad_specs_give_one_line_errors(tmp_path):
    p, spec = _write_spec(tmp_path, mesh="nope.obj")
    with pytest.raises(SpecError, match=r"obj\.yaml: field 'mesh': file 'nope.obj' not found"):
        load_object_spec(p)
    tasks = spec["tasks"]
    tasks["pour"]["part"]["size"] = [0.03, 0.0, 0.06]
    p, _ = _write_spec(tmp_path, tasks=tasks)
    with pytest.raises(SpecError, match=r"tasks\.pour\.part\.size must be > 0.*empty part box"):
        load_object_spec(p)
    p, _ = _write_spec(tmp_path, colour=[1, 0, 0])
    with pytest.raises(SpecError, match="unknown field 'colour'"):
        load_object_spec(p)
    s = load_object_spec(OBJECTS / "mug_a.yaml")
    with pytest.raises(SpecError, match=r"unknown task 'drink' \(allowed: handover, pour\)"):
        s.task("drink")


# ---------------------------------------------------------------------------------------------
# Unscorable candidates and the system.


def test_unscorable_candidates_are_reported():
    rng = np.random.default_rng(6)
    cloud, a_c, _ = plane_and_two_blobs(rng)
    with pytest.raises(gm.Unscorable, match="contact point is .* from the cloud"):
        gm.isolate_object(cloud, np.array([0.5, 0.5, 0.3]))
    # a contact point on a tiny speck floating in front of the table: too few points
    speck = a_c + np.array([0.0, -0.15, -0.1]) + rng.normal(scale=0.002, size=(10, 3))
    with pytest.raises(gm.Unscorable, match="points left"):
        gm.isolate_object(np.vstack([cloud, speck]), speck[0])


def _demo_records(rng):
    """Synthetic demonstrations: the L object on a table, grasped on its foot (task 'low') or
    on the top of its post (task 'high'), from slightly different poses."""
    out = {"low": [], "high": []}
    u, v = np.meshgrid(np.linspace(-0.25, 0.25, 100), np.linspace(-0.25, 0.25, 100))
    for k in range(4):
        # object frame O: z up, on the table z = 0; camera C looks along +z_C from 0.8 m
        yaw = 0.3 * k
        R_CO = rot([1, 0, 0], -np.deg2rad(120)) @ rot([0, 0, 1], yaw)
        p_CO = np.array([0.0, 0.05, 0.8])
        table = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)])
        obj = _blob_cloud_G(rng) + [0.0, 0.0, 0.002]
        pts_C = np.vstack([table, obj]) @ R_CO.T + p_CO
        for task, cp_O, a_O in (
            ("low", [-0.03, 0.0, 0.02], [0, 0, -1.0]),
            ("high", [0.03, 0.0, 0.10], [0, 0, -1.0]),
        ):
            cp_C = R_CO @ np.array(cp_O) + p_CO
            cp_C = pts_C[np.argmin(np.linalg.norm(pts_C - cp_C, axis=1))]
            # robot G: approach z_G, jaws closing along the object's x (y_G), pad centre on the
            # approach line with the fingertips 3 cm past the contact
            z = R_CO @ np.array(a_O)
            y = R_CO @ np.array([1.0, 0.0, 0.0])
            X = _pose(
                np.column_stack([np.cross(y, z), y, z]), cp_C + (0.03 - GRIPPER.tip_offset) * z
            )
            out[task].append(gm.GraspRecord(pts_C.astype(np.float32), X, cp_C))
    return out


@pytest.mark.parametrize("shared", [True, False])
def test_task_grasp_metric_system_scores_candidates(shared):
    # shared=True ranks with registrations shared by the candidates (systems/grasp_ranking.py)
    from pydrake.systems.framework import Context  # noqa: F401  (pydrake import check)

    rng = np.random.default_rng(7)
    recs = _demo_records(rng)
    demos = {t: r[:3] for t, r in recs.items()}
    system = TaskGraspMetric(demos, normalization="minmax", symmetry=True, workers=1, shared=shared)
    assert system.tasks == ["high", "low"] and system.get_name() == "task_grasp_metric"
    ctx = system.CreateDefaultContext()
    held_low, held_high = recs["low"][3], recs["high"][3]
    cands = [
        CandidateGrasp(held_low.X_CG, held_low.p_C),
        CandidateGrasp(held_high.X_CG, held_high.p_C),
        CandidateGrasp(np.eye(4), np.array([3.0, 3.0, 3.0])),
    ]
    system.GetInputPort("point_cloud").FixValue(ctx, held_low.cloud_C)
    system.GetInputPort("candidate_grasps").FixValue(ctx, cands)
    system.GetInputPort("task").FixValue(ctx, "low")
    low = system.GetOutputPort("scores").Eval(ctx)
    system.GetInputPort("task").FixValue(ctx, "high")
    high = system.GetOutputPort("scores").Eval(ctx)
    assert len(low) == 3 and low[0].scorable and low[1].scorable
    assert not low[2].scorable and "contact point" in low[2].reason and math.isinf(low[2].m_suit)
    assert (
        set(low[0].per_demo) == {"d_reg", "d_rot", "d_rot_sym", "d_cp"}
        and len(low[0].per_demo["d_cp"]) == 3
    )
    # the foot grasp suits 'low' better than the post-top grasp does, and vice versa
    assert low[0].m_suit < low[1].m_suit
    assert high[1].m_suit < high[0].m_suit
    # the same candidates given as thesis-frame poses converted to G score the same
    conv = [
        CandidateGrasp(gf.gripper_from_thesis(gf.thesis_from_gripper(c.X_CG)), c.p_C) for c in cands
    ]
    system.GetInputPort("candidate_grasps").FixValue(ctx, conv)
    again = system.GetOutputPort("scores").Eval(ctx)
    assert [g.m_suit for g in again[:2]] == pytest.approx([g.m_suit for g in high[:2]], abs=1e-9)
    system.GetInputPort("task").FixValue(ctx, "pour")
    with pytest.raises(ValueError, match="unknown task 'pour'"):
        system.GetOutputPort("scores").Eval(ctx)


def test_antipodal_sampler_gives_proper_grasps_on_the_cloud():
    rng = np.random.default_rng(8)
    # a 3 cm thick slab seen from the camera: front face and a side face
    front = np.column_stack(
        [rng.uniform(-0.05, 0.05, 1500), rng.uniform(-0.05, 0.05, 1500), np.full(1500, 0.7)]
    )
    side = np.column_stack(
        [np.full(500, 0.05), rng.uniform(-0.05, 0.05, 500), rng.uniform(0.7, 0.73, 500)]
    )
    P = np.vstack([front, side])
    cands = sample_antipodal_grasps(P, 10, rng, GRIPPER, grasp_depth=0.03)
    assert len(cands) >= 5
    for X, p in cands:
        R = X[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
        assert np.min(np.linalg.norm(P - p, axis=1)) < 1e-9
        # G is the pad centre: the contact lies between the pads, on their mid-plane across the
        # pads (x_G), with the fingertips 3 cm past it along the approach z_G
        r = p - X[:3, 3]
        assert r @ R[:, 0] == pytest.approx(0.0, abs=1e-9)
        assert r @ R[:, 2] == pytest.approx(GRIPPER.tip_offset - 0.03)
        assert abs(r @ R[:, 1]) <= 0.5 * GRIPPER.max_opening
    with pytest.raises(ValueError, match="grasp_depth"):
        sample_antipodal_grasps(P, 1, rng, GRIPPER, grasp_depth=GRIPPER.pad_height + 0.01)


# ---------------------------------------------------------------------------------------------
# Shared registrations (systems/grasp_ranking.py).


def _random_pose(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return _pose(R, rng.normal(scale=0.1, size=3))


def test_relative_motions_take_the_reference_frame_cloud_to_each_candidates():
    rng = np.random.default_rng(20)
    P = rng.normal(scale=0.05, size=(40, 3)) + [0.0, 0.0, 0.7]
    X = np.array([_random_pose(rng) for _ in range(4)])
    p = P[[3, 10, 17, 25]]
    R = gf.thesis_rotations(X)
    A = gr.relative_motions(R, p, ref=1)
    in_ref = gf.to_gripper_frame(P, X[1], p[1])
    for c in range(4):
        expected = gf.to_gripper_frame(P, X[c], p[c])
        assert np.allclose(in_ref @ A[c, :3, :3].T + A[c, :3, 3], expected, atol=1e-12)
        q = (p[c] - p[1]) @ R[1]  # c's contact in the reference frame ...
        assert np.allclose(A[c, :3, :3] @ q + A[c, :3, 3], 0.0, atol=1e-12)  # ... is c's origin


def test_composed_metrics_are_those_of_the_composed_transform():
    rng = np.random.default_rng(21)
    S = _random_pose(rng)
    S[:3, :3] *= 1.07  # CPD's scale
    R_S = S[:3, :3] / 1.07
    pm = gm.PairMetrics(0.0, 0.0, 0.0, 0.0, S, R_S)
    A = np.array([_random_pose(rng) for _ in range(5)])
    A[2, :3, :3] = rot([0, 0, 1], np.pi) @ R_S  # a candidate whose T_c is the flip
    q = np.array([np.linalg.inv(a)[:3, 3] for a in A])
    d_rot, d_sym, d_cp = gr.composed_metrics(pm, A[:, :3, :3], q)
    for c in range(5):
        T_c = S @ np.linalg.inv(A[c])
        R_c = R_S @ A[c, :3, :3].T
        assert d_rot[c] == pytest.approx(gm.rotation_distance(R_c), abs=1e-12)
        assert d_sym[c] == pytest.approx(gm.symmetric_rotation_distance(R_c), abs=1e-12)
        assert d_cp[c] == pytest.approx(gm.contact_distance(T_c), abs=1e-12)
    assert d_sym[2] == pytest.approx(0.0, abs=1e-9) and d_rot[2] == pytest.approx(2 * math.sqrt(2))


def test_rms_displacement_and_farthest_first():
    rng = np.random.default_rng(22)
    P = rng.normal(scale=0.05, size=(200, 3))
    A = np.array([_random_pose(rng) for _ in range(3)])
    B = np.array([_random_pose(rng) for _ in range(2)])
    D = gr.rms_displacement(A, B, P)
    for i in range(3):
        for j in range(2):
            a, b = P @ A[i, :3, :3].T + A[i, :3, 3], P @ B[j, :3, :3].T + B[j, :3, 3]
            assert D[i, j] == pytest.approx(
                np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))), rel=1e-9
            )
    x = np.array([0.0, 0.1, 1.0, 1.05, 5.0])
    assert list(gr.farthest_first(np.abs(x[:, None] - x[None]), 3)) == [0, 4, 3]


def test_candidates_on_one_object_share_its_isolation():
    rng = np.random.default_rng(23)
    cloud, a_c, b_c = plane_and_two_blobs(rng)
    on_a = [
        cloud[np.argmin(np.linalg.norm(cloud - (a_c + 0.03 * v), axis=1))]
        for v in np.array([[0, -0.8, -0.6], [-1, 0, 0], [0.3, -0.9, -0.3]])
    ]
    on_b = cloud[
        np.argmin(np.linalg.norm(cloud - (b_c + 0.03 * np.array([0, -0.8, -0.6])), axis=1))
    ]
    contacts = np.array(on_a + [on_b, [0.5, 0.5, 0.3]])
    groups, reasons = gr.group_by_object(cloud, contacts, gm.MetricParams())
    assert [g.members for g in groups] == [[0, 1, 2], [3]] and list(reasons) == [4]
    with pytest.raises(gm.Unscorable) as e:
        gm.isolate_object(cloud, contacts[4])
    assert reasons[4] == str(e.value)
    # the shared cloud is the blob per-candidate isolation keeps, for every member, up to the
    # camera-noise plane (2% of the points, along each contact's own viewing ray) and the grid
    shared = groups[0].points_C
    for c in (1, 2):
        own = gm.isolate_object(cloud, contacts[c])
        assert np.mean(cKDTree(shared).query(own)[0] < 0.003) >= 0.97
        assert np.mean(cKDTree(own).query(shared)[0] < 0.003) >= 0.97
    # a sphere that cuts the blob is not shared: each contact keeps its own cut
    groups, _ = gr.group_by_object(
        cloud, contacts[:3], gm.MetricParams(sphere_radius=0.04, min_points=20)
    )
    assert [g.members for g in groups] == [[0], [1], [2]]


def test_rank_candidates_reports_unscorable_and_bad_input():
    rng = np.random.default_rng(24)
    recs = _demo_records(rng)
    ds = gm.build_demo_set("low", recs["low"][:3])
    held = recs["low"][3]
    out = gr.rank_candidates(
        ds,
        held.cloud_C,
        [CandidateGrasp(held.X_CG, held.p_C), (np.eye(4), np.array([3.0, 3.0, 3.0]))],
    )
    assert out[0].scorable and math.isfinite(out[0].m_suit) and not out[1].scorable
    assert "contact point is" in out[1].reason and gr.rank_candidates(ds, held.cloud_C, []) == []
    with pytest.raises(ValueError, match="candidate poses must be 4x4"):
        gr.rank_candidates(ds, held.cloud_C, [(np.eye(3), held.p_C)])
    with pytest.raises(ValueError, match="unknown normalization 'l2'"):
        gr.rank_candidates(ds, held.cloud_C, [(held.X_CG, held.p_C)], normalization="l2")
    with pytest.raises(ConfigError, match="field 'ransac_runs' is 0"):
        gr.check_rank_params(gr.RankParams(ransac_runs=0))
    with pytest.raises(ConfigError, match="field 'reach'"):
        TaskGraspMetric({"low": recs["low"][:3]}, rank=gr.RankParams(reach=-1.0))


@pytest.fixture(scope="module")
def pour_shots(tmp_path_factory):
    """mug_a 'pour' by the scripted demonstrator (diagrams/demo_scene.py, rendered), 11 grasps."""
    from pile_retrieval.diagrams.demo_scene import DemoConfig, cached_demonstrations

    spec = load_object_spec(OBJECTS / "mug_a.yaml")
    return spec, cached_demonstrations(
        spec, "pour", DemoConfig(grasps=11), tmp_path_factory.mktemp("demos")
    )


@pytest.fixture(scope="module")
def recorded_pour(pour_shots):
    """The first 10 grasps of pour_shots as demonstrations, and 20 antipodal candidates on the
    isolated mug of grasp 10's shot."""
    _, d = pour_shots
    params = gm.MetricParams()
    records = [gm.GraspRecord(c, X, p) for c, X, p in zip(d.clouds[:10], d.X_CG[:10], d.p_C[:10])]
    demo = gm.build_demo_set("pour", records, params)
    obj = gm.isolate_object(d.clouds[10], d.p_C[10], params)
    cands = sample_antipodal_grasps(obj, 20, np.random.default_rng(0), GRIPPER)
    return demo, d.clouds[10], cands, params


@pytest.mark.slow
def test_shared_ranking_matches_per_candidate_ranking_on_recorded_demonstrations(recorded_pour):
    # Tolerance (module docstring of systems/grasp_ranking.py): per-candidate ICP ends in a local
    # optimum of its own for many pairs, which no shared hypothesis reproduces, and both paths
    # run Open3D's RANSAC, which is not repeatable from its seed. Measured on this set (14 runs,
    # loaded and idle machine): Spearman 0.47-0.88; the shared top-1 at rank 0-2 of the
    # per-candidate ranking (the per-candidate top-1 itself moves: once to rank 15 of the shared
    # one); median |m_suit difference| 0.05-0.13; 41-49% of the pairs reach the same overlap
    # (d_reg within 0.3 mm) and 77-87% of those agree in d_rot_sym (0.1) and d_cp (5 mm). A wrong
    # composition (T_c = S A_c, or T_c = S) leaves d_reg as it is but fails the pair check
    # (11-17% agree) and the top-1 check (its top-1 at rank 3 and 15). Once, with two test
    # processes on the two cores, the shared top-1 came at rank 3: the top-1 check allows it,
    # and the pair check still tells the wrong compositions apart.
    demo, cloud, cands, params = recorded_pour
    ref = gm.score_candidates(demo, cloud, cands, params, "minmax", None, True)
    shared = gr.rank_candidates(demo, cloud, cands, params, "minmax", None, True)
    assert len(cands) == 20 and all(s.scorable for s in ref + shared)
    m_ref, m_sh = np.array([s.m_suit for s in ref]), np.array([s.m_suit for s in shared])
    rank_ref = np.argsort(np.argsort(m_ref))
    assert spearmanr(m_ref, m_sh)[0] >= 0.3
    assert rank_ref[np.argmin(m_sh)] <= 3
    assert np.median(np.abs(m_ref - m_sh)) <= 0.2
    per = {
        k: (np.array([s.per_demo[k] for s in ref]), np.array([s.per_demo[k] for s in shared]))
        for k in ("d_reg", "d_rot_sym", "d_cp")
    }
    same = np.abs(np.subtract(*per["d_reg"])) <= 3e-4
    agree = (np.abs(np.subtract(*per["d_rot_sym"])) <= 0.1) & (
        np.abs(np.subtract(*per["d_cp"])) <= 0.005
    )
    assert same.mean() >= 0.25
    assert agree[same].mean() >= 0.6


@pytest.mark.slow
def test_registration_from_object_poses_recovers_the_grasps_relative_geometry(pour_shots):
    # Known answer: where both object poses are known, the registration of a candidate's cloud
    # onto a demonstration's starts from the alignment they imply (registration_start
    # "object_pose"), so d_rot_sym and d_cp are those of the two grasps in the object's frame O.
    # Also: the shared ranking equals the per-candidate one (one registration per
    # demonstration, composed with each candidate's frame; only the voxel grid, laid in each
    # candidate's frame, differs), and on this shot the candidates holding the handle rank first.
    spec, d = pour_shots
    params = gm.MetricParams(registration_start="object_pose")
    records = [
        gm.GraspRecord(c, X, p, Xo)
        for c, X, p, Xo in zip(d.clouds[:10], d.X_CG[:10], d.p_C[:10], d.X_CO[:10])
    ]
    demo = gm.build_demo_set("pour", records, params)
    assert demo.X_HO is not None and len(demo.X_HO) == len(demo.clouds) == 10
    X_CO = d.X_CO[10]
    obj = gm.isolate_object(d.clouds[10], d.p_C[10], params)
    from pile_retrieval.systems.task_grasping import demonstrated_grasps

    seeds_O = demonstrated_grasps(records)
    seeds = (seeds_O[0] @ X_CO[:3, :3].T + X_CO[:3, 3], seeds_O[1] @ X_CO[:3, :3].T)
    cands = sample_antipodal_grasps(
        obj, 30, np.random.default_rng(0), GRIPPER, seeds=seeds, seed_fraction=0.5
    )
    shared = gr.rank_candidates(demo, d.clouds[10], cands, params, "minmax", None, True, X_CO=X_CO)
    per = gm.score_candidates(demo, d.clouds[10], cands, params, "minmax", None, True, X_CO=X_CO)
    assert len(cands) == 30 and all(s.scorable for s in shared + per)

    def in_O(X_C, p_C, X_CO):
        X_OC = np.linalg.inv(X_CO)
        return (X_OC @ X_C)[:3, :3] @ gf.R_GH, X_OC[:3, :3] @ p_C + X_OC[:3, 3]

    true_rot, true_cp = [], []
    for X, p in cands:
        R_c, p_c = in_O(X, p, X_CO)
        rr, cc = [], []
        for j in range(10):
            R_d, p_d = in_O(d.X_CG[j], d.p_C[j], d.X_CO[j])
            rr.append(gm.symmetric_rotation_distance(R_d.T @ R_c))
            cc.append(np.linalg.norm(p_c - p_d))
        true_rot.append(rr)
        true_cp.append(cc)
    got_rot = np.array([s.per_demo["d_rot_sym"] for s in shared])
    got_cp = np.array([s.per_demo["d_cp"] for s in shared])
    # measured: median errors 0.060-0.076 (3 deg) and 2.4 mm: ICP and CPD refine the start on
    # the rendered clouds (partial views, camera noise)
    assert np.median(np.abs(got_rot - np.array(true_rot))) <= 0.12
    assert np.median(np.abs(got_cp - np.array(true_cp))) <= 0.005
    m_sh, m_per = np.array([s.m_suit for s in shared]), np.array([s.m_suit for s in per])
    # measured: Spearman 0.98-0.99, |m_suit difference| median 0.03, 90th percentile 0.09-0.12,
    # largest 0.09-0.30 (one candidate whose cloud the voxel grid thins differently)
    dm = np.abs(m_sh - m_per)
    assert (
        spearmanr(m_sh, m_per)[0] >= 0.9 and np.median(dm) <= 0.08 and np.quantile(dm, 0.9) <= 0.2
    )
    part = spec.task("pour").part
    on = np.array(
        [
            np.all(np.abs(in_O(X, p, X_CO)[1] - part.center) <= 0.5 * np.array(part.size) + 0.005)
            for X, p in cands
        ]
    )
    assert 0 < on.sum() < len(on)
    # measured: the candidates on the handle are (all but one of) the best of both rankings
    assert on[np.argsort(m_sh)[: on.sum()]].mean() >= 0.9 and on[np.argsort(m_per)[:3]].all()
