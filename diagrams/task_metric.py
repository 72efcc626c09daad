"""The task-oriented grasp metric in the episode: its configuration, demonstrations and systems.

For a scenario whose target is a household object with a task, the episode's nbo-task planner
needs the TaskGraspMetric (systems/task_grasp_metric_system.py) loaded with that object's
demonstrations of that task. They are recorded by the scripted demonstrator
(diagrams/demo_scene.py) for that spec on first use and cached on disk (keyed by the mesh, the
task and the demonstrator's config), or read from a saved set the scenario names
(objects[i].demonstrations).

Like with like: the robot's camera looks down on a pile and sees part of the target, often
not the part a task needs (a handle under a bag); its candidates' cloud is therefore the
target's shape estimate, the mesh posed on its points (systems/task_grasping.task_cloud;
without a posed mesh, the points completed by the estimate), and so is each demonstration's:
the object's surface at the demonstration's recorded pose X_CO, with the table around it (the
metric's isolation removes that plane, as in the thesis's scene clouds).
Grasp, contact point and object pose of each demonstration are the demonstrator's own; only
the cloud the metric registers is the completed one (`completed_records`).
"""

# NOTE: no `from __future__ import annotations`: TaskMetricSpec is loadable with yaml_load_typed.

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pile_retrieval.diagrams.demo_scene import (
    DemoConfig,
    cached_demonstrations,
    load_demonstrations,
)
from pile_retrieval.models.meshes import GENERATED_DIR
from pile_retrieval.systems import checks
from pile_retrieval.systems.grasp_metric import (
    GraspRecord,
    MetricParams,
    check_metric_params,
)
from pile_retrieval.systems.object_pose import (
    ObjectPoseConfig,
    check_object_pose_config,
    object_model,
)
from pile_retrieval.systems.suitability import NORMALIZATIONS
from pile_retrieval.systems.task_grasp_metric_system import TaskGraspMetric
from pile_retrieval.systems.task_grasping import (
    TaskGraspConfig,
    TaskPart,
    check_task_grasp_config,
    demonstrated_grasps,
    suitability_threshold,
)

DEMO_CACHE_DIR = GENERATED_DIR / "demonstrations"


@dataclass
class TaskMetricSpec:
    # The scripted demonstrator that records the task's demonstrations (its gripper is the
    # station's).
    demonstrator: DemoConfig = field(default_factory=lambda: DemoConfig(grasps=18))
    # Radius of the table disc around the object in a demonstration's completed cloud, its
    # spacing, and the number of points spread over the object's surface, m.
    table_radius: float = 0.22
    table_spacing: float = 0.005
    surface_points: int = 3000
    # The metric's pipeline (thesis 001, Ch. 3), its normalisation ("minmax" or "zscore"), the
    # number of best-registered demonstrations m_suit averages over (null: all), and whether
    # d_rot counts the gripper's 180-degree symmetry. Registration starts from the object
    # poses (metric.registration_start "object_pose"): the demonstrator records each
    # demonstration's, and the robot estimates its target's (object_pose below); "global" is
    # the thesis's start, which needs neither.
    metric: MetricParams = field(
        default_factory=lambda: MetricParams(registration_start="object_pose")
    )
    # subset_k 3: a candidate on a rim is compared with the demonstrations that held the rim
    # where it does, not with every grasp around it (the suitability threshold is scored so too).
    normalization: str = "minmax"
    subset_k: int | None = 3
    symmetry: bool = True
    # The candidate grasps, their geometry and the suitability threshold.
    candidates: TaskGraspConfig = field(default_factory=TaskGraspConfig)
    # The object target's pose estimate.
    object_pose: ObjectPoseConfig = field(default_factory=ObjectPoseConfig)
    # Where recorded demonstrations are cached ("": models/generated/demonstrations).
    cache_dir: str = ""


def check_task_metric_spec(s: TaskMetricSpec) -> None:
    checks.choice(s, "normalization", NORMALIZATIONS)
    checks.require(
        s.subset_k is None or s.subset_k >= 1, "subset_k", s.subset_k, "null or an integer >= 1"
    )
    checks.require(
        s.demonstrator.grasps >= 3, "demonstrator.grasps", s.demonstrator.grasps, "an integer >= 3"
    )
    for prefix, check, cfg in (
        ("metric", check_metric_params, s.metric),
        ("candidates", check_task_grasp_config, s.candidates),
        ("object_pose", check_object_pose_config, s.object_pose),
    ):
        try:
            check(cfg)
        except checks.ConfigError as e:
            raise e.within(prefix) from None


def demonstrator_config(scenario) -> DemoConfig:
    """The scenario's demonstrator, with the station's gripper."""
    return dataclasses.replace(
        scenario.grasp_metric.demonstrator, gripper=dataclasses.replace(scenario.station.gripper)
    )


def task_records(scenario, progress=None) -> list:
    """GraspRecords of the scenario's task on its target object: the saved set the scenario
    names, else the cached (or newly recorded) demonstrations."""
    placement = scenario.object(scenario.target)
    spec = scenario.object_spec(scenario.target)
    if placement.demonstrations:
        d = load_demonstrations(placement.demonstrations)
    else:
        cache = Path(scenario.grasp_metric.cache_dir or DEMO_CACHE_DIR)
        d = cached_demonstrations(
            spec, scenario.task, demonstrator_config(scenario), cache, progress
        )
    g = scenario.grasp_metric
    return completed_records(
        d, object_model(spec.mesh, g.surface_points).points, g.table_radius, g.table_spacing
    )


def completed_records(d, surface_O: np.ndarray, table_radius: float, spacing: float) -> list:
    """GraspRecords of recorded demonstrations whose clouds are the object's surface points
    at each recorded pose X_CO with a disc of table (O's z = 0 plane) around it, in C."""
    r = np.arange(-table_radius, table_radius + 1e-9, spacing)
    U, V = np.meshgrid(r, r)
    disc = np.stack([U.ravel(), V.ravel(), np.zeros(U.size)], 1)
    disc = disc[np.hypot(disc[:, 0], disc[:, 1]) <= table_radius]
    local = np.vstack([surface_O, disc])
    return [
        GraspRecord(local @ X[:3, :3].T + X[:3, 3], X_CG, p, X)
        for X, X_CG, p in zip(d.X_CO, d.X_CG, d.p_C)
    ]


def make_task_metric(scenario) -> tuple:
    """(TaskGraspMetric loaded with the task's demonstrations, the suitability threshold, the
    demonstrated grasps in O that seed the candidate sampler)."""
    g = scenario.grasp_metric
    records = task_records(scenario)
    metric = TaskGraspMetric(
        {scenario.task: records}, g.metric, g.normalization, g.subset_k, g.symmetry
    )
    threshold = suitability_threshold(
        metric.demo_set(scenario.task), g.candidates, g.symmetry, g.normalization, g.subset_k
    )
    return metric, threshold, demonstrated_grasps(records)


def task_part(scenario) -> TaskPart:
    """The scenario's task part on its target object (the spec's box and approach, with the
    object's dense surface sample, about 1.5 mm apart, and its normals), on which candidates
    are placed."""
    spec = scenario.object_spec(scenario.target)
    model = object_model(spec.mesh, scenario.grasp_metric.surface_points)
    return TaskPart.of(spec.task(scenario.task), model.dense, model.dense_normals)
