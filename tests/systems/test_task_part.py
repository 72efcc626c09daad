"""Candidates placed on the task's part: the pads' predicted contact on a known box, and on a
grid of generated mugs (radius 3-5 cm, height 8-12 cm, two handle sizes) every candidate of a
handover holds the rim band with its fingertips at most part_tip_overreach below the band's
bottom, and every candidate of
a pour holds the handle with its fingertips short of the body (the pads' predicted contact in
the part box in both)."""

import itertools
from dataclasses import replace

import numpy as np
import pytest

from pile_retrieval.models.household import Approach, PartBox, TaskSpec, box_mesh, mug, write_obj
from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.object_pose import object_model
from pile_retrieval.systems.task_grasping import (
    TaskGraspConfig,
    TaskPart,
    fingertip_points,
    fit_to_part,
    pad_contacts,
    sample_candidates,
)


def _task(d) -> TaskSpec:
    return TaskSpec(part=PartBox(**d["part"]), approach=Approach(**d["approach"]))


def _rz(yaw, p):
    c, s = np.cos(yaw), np.sin(yaw)
    X = np.eye(4)
    X[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    X[:3, 3] = p
    return X


def _top_down(p_W, yaw=0.0):
    """X_WG approaching straight down at p_W, closing along W's x turned by yaw."""
    X = _rz(yaw, p_W)
    X[:3, :3] = X[:3, :3] @ np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    return X


X_WC = np.eye(4)
X_WC[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
X_WC[:3, 3] = [0.6, 0.0, 0.95]


def test_pad_contacts_of_a_box_lie_midway_between_its_top_and_the_fingertips(tmp_path):
    write_obj(tmp_path / "box.obj", *box_mesh([-0.02, -0.03, 0.0], [0.02, 0.03, 0.10]))
    surface = object_model(tmp_path / "box.obj", 500).dense
    # pads closing along x on the 4 cm faces, fingertips 3 cm below the top (z = 0.07)
    X_OG = _top_down([0.0, 0.0, 0.07 + GRIPPER.tip_offset])
    p, overlap = pad_contacts(X_OG, surface, GRIPPER)
    assert p == pytest.approx([0.0, 0.0, 0.085], abs=0.002)
    assert overlap == pytest.approx(0.03, abs=0.003)
    assert fingertip_points(X_OG, 0.04, GRIPPER)[:, 2] == pytest.approx(0.07)
    # a part box on the top 1.5 cm: without overreach the grasp is slid up until its tips stop
    # 2 mm above the part's bottom; with it, they reach on as deep as the contact stays 2 mm
    # inside the part (tips 1 cm past its bottom: the contact at 8.75 cm); a part box 1 cm
    # from the top leaves the pads too little to hold
    cfg = TaskGraspConfig(
        part_tip_margin=0.002, part_margin=0.002, min_pad_overlap=0.01, part_tip_overreach=0.0
    )
    top = {"center": [0.0, 0.0, 0.0925], "size": [0.05, 0.07, 0.015]}
    part = TaskPart.of(_task({"part": top, "approach": {"axis": [0, 0, -1]}}), surface)
    X = fit_to_part(X_OG, np.eye(4), part, GRIPPER, cfg)
    assert X is not None
    assert fingertip_points(X, 0.04, GRIPPER)[:, 2] == pytest.approx(0.087, abs=1e-9)
    assert pad_contacts(X, surface, GRIPPER)[0][2] == pytest.approx(0.0935, abs=0.002)
    deep = replace(cfg, part_tip_overreach=0.01)
    X = fit_to_part(X_OG, np.eye(4), part, GRIPPER, deep)
    assert fingertip_points(X, 0.04, GRIPPER)[:, 2] == pytest.approx(0.075, abs=1e-9)
    assert pad_contacts(X, surface, GRIPPER)[0][2] == pytest.approx(0.0875, abs=0.002)
    # a deeper overreach stops where the contact would leave the part
    X = fit_to_part(X_OG, np.eye(4), part, GRIPPER, replace(cfg, part_tip_overreach=0.02))
    assert 0.087 - 0.002 <= pad_contacts(X, surface, GRIPPER)[0][2] < 0.0935
    thin = {"center": [0.0, 0.0, 0.095], "size": [0.05, 0.07, 0.01]}
    part = TaskPart.of(_task({"part": thin, "approach": {"axis": [0, 0, -1]}}), surface)
    assert fit_to_part(X_OG, np.eye(4), part, GRIPPER, cfg) is None


MUGS = [
    (r, h, major, minor)
    for r, h, (major, minor) in itertools.product(
        (0.03, 0.04, 0.05), (0.08, 0.10, 0.12), ((0.02, 0.005), (0.035, 0.007))
    )
]


@pytest.mark.parametrize("radius,height,major,minor", MUGS)
def test_every_task_candidate_of_a_generated_mug_holds_its_part(
    tmp_path, radius, height, major, minor
):
    V, F, tasks = mug(radius, height, major, handle_minor=minor)
    write_obj(tmp_path / "mug.obj", V, F)
    model = object_model(tmp_path / "mug.obj", 3000)
    X_WO = _rz(0.4, [0.6, 0.0, 0.0])
    object_W = model.points @ X_WO[:3, :3].T + X_WO[:3, 3]
    cfg = TaskGraspConfig(candidates=12)
    for name in ("handover", "pour"):
        task = _task(tasks[name])
        part = TaskPart.of(task, model.dense, model.dense_normals)
        lo, hi = part.center - 0.5 * part.size, part.center + 0.5 * part.size
        # seeds where a demonstrator grasps: surface points in the part, its approach
        in_part = np.all(np.abs(model.points - part.center) <= 0.5 * part.size, axis=1)
        seeds_O = model.points[in_part]
        seeds = (
            seeds_O @ X_WO[:3, :3].T + X_WO[:3, 3],
            np.tile(X_WO[:3, :3] @ part.axis, (len(seeds_O), 1)),
        )
        cands = sample_candidates(
            object_W,
            X_WC,
            GRIPPER,
            cfg,
            np.random.default_rng(1),
            seeds,
            lambda X, part=part: fit_to_part(X, X_WO, part, GRIPPER, cfg),
        )
        assert len(cands) >= 3, name
        for X_WG, _ in cands:
            X_OG = np.linalg.inv(X_WO) @ X_WG
            p, overlap = pad_contacts(X_OG, model.dense, GRIPPER)
            assert p is not None and np.all((lo <= p) & (p <= hi)), (name, p, lo, hi)
            assert overlap >= cfg.min_pad_overlap
            if X_OG[:3, 2] @ part.axis < np.cos(np.radians(cfg.part_max_angle_deg)):
                continue  # from the side: its contact alone is placed
            tips = fingertip_points(X_OG, 0.0, GRIPPER)
            if name == "handover":  # the tips pass the rim band's bottom by the overreach at most
                assert tips[:, 2].min() >= lo[2] - cfg.part_tip_overreach - 1e-9
            else:  # the tips stop short of the body
                assert tips[:, 0].min() >= lo[0] - 1e-9


def test_jaws_closing_along_a_mugs_wall_at_its_edge_meet_no_face_and_are_refused(tmp_path):
    V, F, tasks = mug(0.039, 0.12, 0.033)
    write_obj(tmp_path / "mug.obj", V, F)
    model = object_model(tmp_path / "mug.obj", 3000)
    part = TaskPart.of(_task(tasks["handover"]), model.dense, model.dense_normals)
    cfg = TaskGraspConfig()
    z = 0.12 - 0.025 + GRIPPER.tip_offset  # the tips 2.5 cm below the rim
    across = _top_down([0.0, 0.0, z], yaw=np.pi / 2)  # closing along O's y, over the axis
    assert fit_to_part(across, np.eye(4), part, GRIPPER, cfg) is not None
    # over the wall at -y (away from the handle), closing along x: the pads meet its curve
    edge = _top_down([0.0, -0.045, z])
    assert fit_to_part(edge, np.eye(4), part, GRIPPER, cfg) is None
    no_normals = TaskPart.of(_task(tasks["handover"]), model.dense)
    assert fit_to_part(edge, np.eye(4), no_normals, GRIPPER, cfg) is not None
