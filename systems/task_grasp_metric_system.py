"""The task-grasp-metric LeafSystem: candidate grasps of one view scored for a task against
stored demonstrations (the metric: systems/grasp_metric.py; the candidates' shared
registrations: systems/grasp_ranking.py).

Frames (systems/grasp_frames.py): C the camera; G the robot's gripper.
"""

import os
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from pile_retrieval.systems.grasp_metric import (
    DemoSet,
    MetricParams,
    build_demo_set,
    score_candidates,
)
from pile_retrieval.systems.grasp_ranking import RankParams, check_rank_params, rank_candidates
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.suitability import NORMALIZATIONS


@dataclass
class CandidateGrasp:
    """Input element of "candidate_grasps": X_CG (4x4, robot G) and the contact point p_C (3,),
    frame C."""

    X_CG: np.ndarray
    p_C: np.ndarray


class TaskGraspMetric(LeafSystem):
    """Scores candidate grasps for a task against stored demonstrations.

    Inputs:
      "point_cloud"      abstract (N, 3) ndarray, or a pydrake PointCloud, in the camera frame C
      "candidate_grasps" abstract list of CandidateGrasp (or (X_CG, p_C) tuples), frame C,
                         X_CG in the robot's gripper frame G
      "task"             abstract str, one of the demonstrated tasks
    Output:
      "scores"           abstract list of GraspScore (m_suit per candidate, lower = better, and
                         the per-demonstration d_reg / d_rot / d_cp); unscorable candidates come
                         back with scorable=False and the reason.
    Demonstrations (task -> list of GraspRecord) are isolated, transformed, featurised and
    their normalisation parameters computed once, in the constructor.
    shared=True (default) ranks all candidates with registrations they share
    (systems/grasp_ranking.py, `rank`: its RankParams); shared=False registers every candidate on
    its own (score_candidate, `workers` threads)."""

    def __init__(
        self,
        demonstrations: dict,
        params: MetricParams = MetricParams(),
        normalization="minmax",
        subset_k=None,
        symmetry=True,
        workers=None,
        shared=True,
        rank=None,
    ):
        super().__init__()
        if normalization not in NORMALIZATIONS:
            raise ValueError(
                f"unknown normalization '{normalization}' (allowed: {', '.join(NORMALIZATIONS)})"
            )
        self._rank = rank if rank is not None else RankParams()
        check_rank_params(self._rank)
        self._shared = shared
        self._params = params
        self._norm = normalization
        self._k = subset_k
        self._sym = symmetry
        self._workers = workers or min(2, os.cpu_count() or 1)
        self._demos = {
            t: build_demo_set(t, recs, params, self._workers) for t, recs in demonstrations.items()
        }
        self.set_name("task_grasp_metric")
        self._cloud = self.DeclareAbstractInputPort(
            name="point_cloud", model_value=AbstractValue.Make(np.zeros((0, 3)))
        )
        self._cands = self.DeclareAbstractInputPort(
            name="candidate_grasps", model_value=AbstractValue.Make([])
        )
        self._task = self.DeclareAbstractInputPort(name="task", model_value=AbstractValue.Make(""))
        # The object's estimated pose in C (4x4), or an empty array where there is none; left
        # unconnected, none (registration_start "object_pose" then falls back to "global").
        self._X_CO = self.DeclareAbstractInputPort(
            name="object_pose", model_value=AbstractValue.Make(np.zeros((0, 4)))
        )
        self.DeclareAbstractOutputPort(
            name="scores",
            alloc=lambda: AbstractValue.Make([]),
            calc=weak(self._calc),
            prerequisites_of_calc={
                self._cloud.ticket(),
                self._cands.ticket(),
                self._task.ticket(),
                self._X_CO.ticket(),
            },
        )

    @property
    def tasks(self):
        return sorted(self._demos)

    def demo_set(self, task) -> DemoSet:
        return self._demos[task]

    def _calc(self, context, out):
        cloud = self._cloud.Eval(context)
        if hasattr(cloud, "xyzs"):  # pydrake PointCloud (3, N)
            cloud = np.asarray(cloud.xyzs()).T
        cloud = np.asarray(cloud, float)
        task = self._task.Eval(context)
        if task not in self._demos:
            raise ValueError(
                f"TaskGraspMetric: unknown task '{task}' (allowed: {', '.join(self.tasks)})"
            )
        X_CO = np.asarray(self._X_CO.Eval(context), float) if self._X_CO.HasValue(context) else None
        X_CO = X_CO if X_CO is not None and X_CO.shape == (4, 4) else None
        # the arguments rank_candidates and score_candidates share, in their order
        common = (
            self._demos[task],
            cloud,
            self._cands.Eval(context),
            self._params,
            self._norm,
            self._k,
            self._sym,
        )
        if self._shared:
            out.set_value(rank_candidates(*common, self._rank, X_CO))
        else:
            out.set_value(score_candidates(*common, self._workers, X_CO))
