"""The model-based sampler on the task's part (systems/part_sampler.py): its pieces on synthetic
points, and on generated mugs (radius 3-5 cm, height 8-12 cm, a small and a large handle) every
grasp it draws holds the part (the pads' predicted contact in the part box, the fingertips
short of the body for pour, at most part_tip_overreach past the rim band's bottom for
handover), posed anywhere."""

import itertools

import numpy as np
import pytest

from pile_retrieval.models.household import Approach, PartBox, TaskSpec, mug, write_obj
from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.object_pose import object_model
from pile_retrieval.systems.part_sampler import cone_direction, sample_on_part, thinnest_axis
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.task_grasping import (
    TaskGraspConfig,
    TaskPart,
    fingertip_points,
    fit_to_part,
    model_part_candidates,
    pad_contacts,
)


def _pose(yaw, p, tilt=0.0):
    """X_WO turned by yaw about z and then tilted by `tilt` about the world's x, at p."""
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    c, s = np.cos(tilt), np.sin(tilt)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    X = np.eye(4)
    X[:3, :3] = Rx @ Rz
    X[:3, 3] = p
    return X


def test_cone_directions_are_unit_and_within_the_cone_around_any_axis():
    rng = np.random.default_rng(0)
    for axis in ([1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.3, -0.4, 0.5]):
        a = np.asarray(axis) / np.linalg.norm(axis)
        d = np.array([cone_direction(a, 30.0, rng) for _ in range(400)])
        assert np.linalg.norm(d, axis=1) == pytest.approx(1.0)
        angles = np.degrees(np.arccos(np.clip(d @ a, -1.0, 1.0)))
        assert angles.max() <= 30.0 + 1e-6
        assert angles.max() > 25.0  # the whole cone, not only its axis


def test_the_thinnest_axis_of_a_slab_seen_along_the_approach_crosses_it():
    rng = np.random.default_rng(1)
    # a 6 mm thick slab, 3 cm each way in y and z: seen along -z, it is thinnest along x
    pts = rng.uniform([-0.003, -0.015, -0.015], [0.003, 0.015, 0.015], size=(300, 3))
    y = thinnest_axis(pts, np.array([0.0, 0.0, -1.0]))
    assert abs(y[0]) == pytest.approx(1.0, abs=0.02)
    assert y @ [0.0, 0.0, 1.0] == pytest.approx(0.0, abs=1e-9)
    assert thinnest_axis(pts[:4], np.array([0.0, 0.0, -1.0])) is None


def _mug_part(tmp_path, radius, height, major, minor, task):
    V, F, tasks = mug(radius, height, major, handle_minor=minor)
    write_obj(tmp_path / "mug.obj", V, F)
    model = object_model(tmp_path / "mug.obj", 3000)
    d = tasks[task]
    spec = TaskSpec(part=PartBox(**d["part"]), approach=Approach(**d["approach"]))
    return model, TaskPart.of(spec, model.dense, model.dense_normals)


MUGS = list(itertools.product((0.03, 0.05), (0.08, 0.12), ((0.02, 0.005), (0.035, 0.007))))


@pytest.mark.parametrize("radius,height,handle", MUGS)
@pytest.mark.parametrize("task", ["pour", "handover"])
def test_every_grasp_drawn_on_a_generated_mugs_part_holds_the_part(
    tmp_path, radius, height, handle, task
):
    model, part = _mug_part(tmp_path, radius, height, *handle, task)
    cfg = TaskGraspConfig()
    X_WO = _pose(2.5, [0.6, 0.1, 0.0])
    cands = sample_on_part(
        part,
        X_WO,
        GRIPPER,
        8,
        np.random.default_rng(2),
        lambda X: fit_to_part(X, X_WO, part, GRIPPER, cfg),
        jitter_deg=cfg.approach_jitter_deg,
    )
    assert len(cands) == 8
    lo, hi = part.center - 0.5 * part.size, part.center + 0.5 * part.size
    for X_WG, p_W in cands:
        X_OG = np.linalg.inv(X_WO) @ X_WG
        p, overlap = pad_contacts(X_OG, part.surface_O, GRIPPER, normals_O=part.normals_O)
        assert p is not None and np.all((lo <= p) & (p <= hi))
        assert overlap >= cfg.min_pad_overlap
        # the drawn contact is on the part's surface
        p_O = np.linalg.solve(X_WO, np.append(p_W, 1.0))[:3]
        assert np.all(np.abs(p_O - part.center) <= 0.5 * part.size + 1e-9)
        tips = fingertip_points(X_OG, 0.0, GRIPPER)
        if task == "handover":  # past the rim band's bottom by the overreach at most
            assert tips[:, 2].min() >= lo[2] - cfg.part_tip_overreach - 1e-9
        else:
            assert tips[:, 0].min() >= lo[0] - 1e-9


def test_the_scene_check_refuses_and_a_tilted_mug_is_still_held(tmp_path):
    model, part = _mug_part(tmp_path, 0.04, 0.10, 0.026, 0.006, "pour")
    cfg = TaskGraspConfig()
    X_WO = _pose(-1.0, [0.55, -0.1, 0.03], tilt=np.radians(30.0))

    def fit(X):
        return fit_to_part(X, X_WO, part, GRIPPER, cfg)

    rng = np.random.default_rng(3)
    assert sample_on_part(part, X_WO, GRIPPER, 5, rng, fit, accept=lambda X: False) == []
    cands = sample_on_part(part, X_WO, GRIPPER, 5, rng, fit)
    assert len(cands) == 5
    axis_W = X_WO[:3, :3] @ part.axis
    for X_WG, _ in cands:  # approaches within the cone about the tilted part's axis
        assert X_WG[:3, 2] @ axis_W >= np.cos(np.radians(45.0)) - 1e-9


def test_model_part_candidates_need_a_part_a_pose_and_a_count(tmp_path):
    model, part = _mug_part(tmp_path, 0.04, 0.10, 0.026, 0.006, "pour")
    X_WO = _pose(0.3, [0.6, 0.0, 0.0])
    te = TargetEstimate()
    te.X_WO, te.points = X_WO, model.points @ X_WO[:3, :3].T + X_WO[:3, 3]
    cfg = TaskGraspConfig(part_candidates=6)

    def fit(X):
        return fit_to_part(X, X_WO, part, GRIPPER, cfg)

    got = model_part_candidates(part, te, te.points, fit, GRIPPER, cfg)
    assert len(got) == 6
    assert model_part_candidates(None, te, te.points, fit, GRIPPER, cfg) == []
    assert model_part_candidates(part, TargetEstimate(), te.points, fit, GRIPPER, cfg) == []
    none = TaskGraspConfig(part_candidates=0)
    assert model_part_candidates(part, te, te.points, fit, GRIPPER, none) == []
    # seeded: the same view gives the same candidates
    again = model_part_candidates(part, te, te.points, fit, GRIPPER, cfg)
    assert all(np.allclose(a[0], b[0]) for a, b in zip(got, again))
