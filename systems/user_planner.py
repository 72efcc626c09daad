"""The base of a planner of one's own: UserPlanner does a planner system's port plumbing, so
that a new planner is one method, plan(observation) -> PlanDecision, of plain Python on numpy
arrays. A scenario names it by import path or entry point (diagrams/plugins.py); the episode
wires it as it wires NBO (the same inputs, its decision read by the supervisor and the
recorder), so it gets episode.json's records, step figures and sweeps as NBO does.

What a planner may read, its Observation: the segmentation of the camera's image, the
target's estimated whole shape, the supervisor's exclusions, the Scene built from them (each
region's VALIDGRASP / VALIDGRASPOBST grasp: scene.graspable(i); its occupancy and heights on
the table grid), the gripper's geometry and the planner config. Never the simulator's truth:
the robot's own sensors only. What it must return: a PlanDecision with its grasp (a pick,
Observation.pick), a push, or neither, with the reason it gives up (Observation.give_up). A
planner holds no state: the supervisor asks for a decision whenever the arm is free, and
whatever must differ between decisions is derived from the observation.

Frames: W world (z up, table top z = 0); G gripper (models/robot.py).
"""

import functools
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems.baseline import pick_top
from pile_retrieval.systems.grasping import Grasp
from pile_retrieval.systems.plan_types import Exclusions, PlanDecision, PlannerConfig
from pile_retrieval.systems.planner import PlannerSystem
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.scene import Scene, region_decision, top_regions
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid


@dataclass
class Observation:
    """What a planner sees at one decision (valid during that plan() call)."""

    # The camera image's regions (Region: points in W, m; mask; color), the target's index
    # (None: not seen) and the on-top graph (on_top[i]: the regions lying on region i).
    segmentation: Segmentation
    # Grasps, objects and pushes the supervisor says not to try again (already left out of
    # the scene's grasps).
    exclusions: Exclusions
    # The segmentation on the table grid with its grasps: scene.graspable(i) is region i's
    # best grasp passing VALIDGRASPOBST, or None; scene.on_top, scene.top_height(i), ...
    scene: Scene
    # The parallel-jaw gripper (opening, finger sizes, m).
    gripper: GripperGeometry
    # The planner config of the scenario (planner.config), its seed resolved.
    config: PlannerConfig
    # What the decisions call the planner (PlanDecision.planner).
    planner: str = "user"
    # Evaluates the target estimate; read through target_estimate, on demand (it registers
    # the target's template: tens of milliseconds).
    estimate: Callable[[], TargetEstimate | None] = field(default=lambda: None, repr=False)

    @property
    def target(self) -> int | None:
        """The target's region index, or None when the camera does not see it."""
        return self.segmentation.target_index

    @functools.cached_property
    def target_estimate(self) -> TargetEstimate | None:
        """T_e, the target's estimated whole shape (points and outline in W, m; its method
        "none" without an estimate), or None when the planner has no estimator."""
        return self.estimate()

    def centroid(self, i: int) -> np.ndarray:
        """(3,) the centroid in W of region i's points, m."""
        return np.asarray(self.segmentation.regions[i].points, float).mean(axis=0)

    def free_graspable(self) -> dict[int, Grasp]:
        """{region index: its grasp} of the regions with nothing on top whose grasp passes
        VALIDGRASPOBST (scene.graspable), the target among them, in index order. Regions to
        leave alone (excluded, cut by the image's edge or out of the pile area unless the
        target) have no grasp."""
        out = {}
        for i in top_regions(self.scene):
            g = self.scene.graspable(i)
            if g is not None:
                out[i] = g
        return out

    def pick(self, i: int, grasp: Grasp, reason: str) -> PlanDecision:
        """The decision to pick region i with `grasp` (one of the scene's: it sets where the
        object's centre and ends are, which the supervisor needs to place it)."""
        return region_decision(self.planner, self.scene, i, grasp, reason, self.target)

    def give_up(self, reason: str) -> PlanDecision:
        """The decision to do nothing: the episode ends with `reason`."""
        return PlanDecision(planner=self.planner, reason=reason)

    def fallback(self, reason: str) -> PlanDecision:
        """What the baseline does when no free region is graspable: the largest other graspable
        region, else systems/stuck.py (a yielding grasp, a push, the least obstructed grasp),
        else it gives up; `reason` says why it came to that."""
        return pick_top(self.planner, self.scene, self.target, reason, self.config)


def _snake(name: str) -> str:
    """GreedyPlanner -> greedy_planner."""
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()


class UserPlanner(PlannerSystem):
    """A planner on the robot's perception that implements plan(observation) -> PlanDecision.
    Built as the built-ins are, Class(config, gripper); its ports are theirs ("segmentation",
    "target_estimate", "exclusions" -> "decision"). The decision's planner is `label` where
    the planner leaves it empty, its elapsed_ms the time of the scene and of plan(); the
    system is named after the label ("random" -> random_planner) or the class. `extra`: inputs
    of the planner's own after the shared ones (PlannerPorts' specs), read with optional()."""

    # What decisions and episode.json call the planner; "": the class's name.
    label: ClassVar[str] = ""

    def __init__(
        self,
        config: PlannerConfig,
        gripper: GripperGeometry,
        grid: TableGrid = TableGrid(),
        extra=(),
    ):
        self._gripper = gripper
        name = _snake(self.label or type(self).__name__)
        name = name if name.endswith("planner") else f"{name}_planner"
        super().__init__(name, config, gripper, grid, extra)

    @property
    def gripper(self) -> GripperGeometry:
        return self._gripper

    def plan(self, observation: Observation) -> PlanDecision:
        """The decision for `observation`; subclasses implement it."""
        raise NotImplementedError(f"{type(self).__name__} does not implement plan(observation)")

    def observe(self, context) -> Observation:
        """The Observation of the inputs' values in `context`."""
        seg, scene = self._scene(context)
        return Observation(
            segmentation=seg,
            exclusions=scene.exclusions,
            scene=scene,
            gripper=self._gripper,
            config=self.config,
            planner=self.label or type(self).__name__,
            estimate=lambda: self.optional(context, "target_estimate"),
        )

    def _decide(self, context) -> PlanDecision:
        t0 = time.perf_counter()
        d = self.plan(self.observe(context))
        if not isinstance(d, PlanDecision):
            raise TypeError(
                f"{type(self).__name__}.plan returned {type(d).__name__}, not a PlanDecision"
            )
        d.planner = d.planner or self.label or type(self).__name__
        d.elapsed_ms = 1e3 * (time.perf_counter() - t0)
        return d
