"""The gripper as boxes: the swept approach and which columns of a 2.5-D view meet it; the
clouds of the target the sampler and the metric see."""

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.task_grasping import (
    boxes_contain,
    boxes_meet_columns,
    gripper_boxes,
    swept_boxes,
)


def _discrete_sweep(X, opening, sweep, step):
    out = []
    for s in np.arange(0.0, sweep + 1e-9, step):
        Y = X.copy()
        Y[:3, 3] = X[:3, 3] - s * X[:3, 2]
        out += gripper_boxes(Y, opening, GRIPPER)
    return out


def test_the_swept_boxes_hold_the_points_of_every_step_along_the_approach():
    rng = np.random.default_rng(3)
    pts = rng.uniform([0.35, -0.25, -0.1], [0.85, 0.25, 0.3], (20000, 3))
    for i in range(10):
        X = np.eye(4)
        X[:3, :3] = Rotation.random(random_state=i).as_matrix()
        X[:3, 3] = [0.6, 0.0, 0.1]
        merged = swept_boxes(X, 0.08, GRIPPER, 0.12, 0.02)
        assert len(merged) == 3  # fingers and palm, each as long as its sweep
        steps = _discrete_sweep(X, 0.08, 0.12, 0.02)
        assert np.array_equal(boxes_contain(pts, merged, 0.004), boxes_contain(pts, steps, 0.004))
        assert np.array_equal(
            boxes_meet_columns(pts, merged, 0.004), boxes_meet_columns(pts, steps, 0.004)
        )
    # steps longer than a box leave gaps: then the copies stay apart
    assert len(swept_boxes(np.eye(4), 0.08, GRIPPER, 0.6, 0.3)) == 3 * 3


def test_a_column_meets_a_box_only_if_it_reaches_up_into_its_footprint():
    box = [(np.array([0.5, 0.0, 0.10]), np.eye(3), np.array([0.02, 0.02, 0.02]))]
    pts = np.array(
        [
            [0.5, 0.0, 0.09],  # inside the box
            [0.5, 0.0, 0.15],  # above it: its column passes through
            [0.5, 0.0, 0.07],  # below it: the column ends short of it
            [0.55, 0.0, 0.15],  # beside it
            [0.515, 0.015, 0.085],
        ]
    )  # a corner, within the footprint
    assert boxes_meet_columns(pts, box).tolist() == [True, True, False, False, True]
    assert boxes_meet_columns(pts, box, margin=0.002)[2] is np.False_
    assert boxes_meet_columns(pts[2:3], box, margin=0.011).tolist() == [True]
    # a tilted box: the column test follows its faces, not its bounds
    R = Rotation.from_euler("y", 45, degrees=True).as_matrix()
    tilted = [(np.array([0.5, 0.0, 0.10]), R, np.array([0.01, 0.05, 0.01]))]
    assert boxes_meet_columns(
        np.array([[0.5, 0.0, 0.095], [0.514, 0.0, 0.087]]), tilted
    ).tolist() == [True, False]
    assert not boxes_meet_columns(np.zeros((0, 3)), box).any()


def test_the_object_cloud_drops_region_points_the_posed_mesh_does_not_explain():
    """A white mug's region run onto a pale bag beside it: with the mug's pose estimated, the
    bag's points leave the cloud (they would lie between the pads and make the mug too wide to
    grasp), the mug's own stay, and so do the posed mesh's; without a pose, all stay."""
    from pile_retrieval.systems.segmentation_types import Region, Segmentation
    from pile_retrieval.systems.target_estimate import TargetEstimate
    from pile_retrieval.systems.task_grasping import object_cloud

    rng = np.random.default_rng(1)
    a = rng.uniform(0, 2 * np.pi, 400)
    mesh = np.column_stack([0.6 + 0.04 * np.cos(a), 0.04 * np.sin(a), rng.uniform(0, 0.1, 400)])
    near_half = mesh[mesh[:, 0] < 0.6]
    seen = near_half + rng.normal(0, 0.001, near_half.shape)  # noisy
    bag = np.column_stack(
        [rng.uniform(0.45, 0.53, 80), rng.uniform(-0.04, 0.04, 80), np.full(80, 0.04)]
    )
    region = Region(
        id=0,
        mask=np.zeros((2, 2), bool),
        points=np.vstack([seen, bag]),
        boundary=np.zeros((0, 3)),
        mean_rgb=np.ones(3),
    )
    seg = Segmentation(regions=[region], target_index=0)
    posed = TargetEstimate(points=mesh, X_WO=np.eye(4))
    cloud = object_cloud(seg, posed, model_distance=0.015)
    assert len(cloud) == len(seen) + len(mesh)
    assert cloud[:, 0].min() > 0.555  # no bag point: the mug's wall is at x >= 0.56
    assert len(object_cloud(seg, posed)) == len(seen) + len(bag) + len(mesh)  # 0: keep all
    unposed = TargetEstimate(points=mesh)
    n_all = len(seen) + len(bag) + len(mesh)
    assert len(object_cloud(seg, unposed, model_distance=0.015)) == n_all


def test_the_metric_sees_the_posed_mesh_and_the_table_not_the_noisy_region():
    """With the mug's mesh posed, the metric's object cloud is the mesh's points alone (the
    demonstrations' clouds are the mesh's surface), and the table around it comes from the
    depth image; with metric_from_model off, or without a pose, the region's noisy points are
    in it too."""
    from pile_retrieval.systems.segmentation_types import Region, Segmentation
    from pile_retrieval.systems.target_estimate import TargetEstimate
    from pile_retrieval.systems.task_grasping import TaskGraspConfig, task_cloud

    rng = np.random.default_rng(2)
    a = rng.uniform(0, 2 * np.pi, 300)
    mesh = np.column_stack([0.6 + 0.04 * np.cos(a), 0.04 * np.sin(a), rng.uniform(0, 0.1, 300)])
    seen = mesh[mesh[:, 0] < 0.6] + rng.normal(0, 0.004, (int((mesh[:, 0] < 0.6).sum()), 3))
    region = Region(
        id=0,
        mask=np.zeros((2, 2), bool),
        points=seen,
        boundary=np.zeros((0, 3)),
        mean_rgb=np.ones(3),
    )
    seg = Segmentation(regions=[region], target_index=0)
    # a camera 0.95 m above (0.6, 0) looking down at a flat table: depth 0.95 everywhere
    X_WC = np.array([[1.0, 0, 0, 0.6], [0, -1.0, 0, 0.0], [0, 0, -1.0, 0.95], [0, 0, 0, 1.0]])
    depth = np.full((60, 80), 0.95)
    camera = (60.0, 60.0, 40.0, 30.0)
    cfg = TaskGraspConfig()
    obj, table = task_cloud(
        seg, TargetEstimate(points=mesh, X_WO=np.eye(4)), depth, X_WC, camera, cfg
    )
    np.testing.assert_array_equal(obj, mesh)
    assert len(table) and np.all(np.abs(table[:, 2]) < 1e-6)
    observed = replace(cfg, metric_from_model=False)
    obj, _ = task_cloud(
        seg, TargetEstimate(points=mesh, X_WO=np.eye(4)), depth, X_WC, camera, observed
    )
    assert len(obj) == len(seen) + len(mesh)
    obj, _ = task_cloud(seg, TargetEstimate(points=mesh), depth, X_WC, camera, cfg)  # no pose
    assert len(obj) == len(seen) + len(mesh)
