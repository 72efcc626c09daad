"""The planner systems: which bag to take next, as LeafSystems. `PlannerPorts` declares the ports
every planner shares, `PlannerSystem` adds what the planners on the robot's own perception
share (the config check, the grasp filter bank, the Scene, the timing), and `NextBestOption`
(systems/nbo.py) and `BaselinePlanner` (systems/baseline.py) are those planners. The truth
planners (truth/oracle.py, truth/scripted.py) subclass PlannerPorts with their truth inputs.

    inputs  "segmentation"     (abstract systems.segmentation_types.Segmentation)
            "target_estimate"  (abstract systems.registration.TargetEstimate)
            "exclusions"       (abstract systems.plan_types.Exclusions: grasps and objects not
                                to try again, from the supervisor; optional)
    output  "decision"         (abstract systems.plan_types.PlanDecision: the region to pick
                                and its grasp, or none)
and compute on demand (output calc only, no periodic work; the filter bank is built once).
Planners hold no state: the supervisor (systems/supervisor.py) is the state machine that asks
them, and it decides where the picked object goes.

Frames: W world (z up, table top z = 0); G gripper (models/robot.py).
"""

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems import checks
from pile_retrieval.systems.baseline import baseline_plan
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.grasp_filters import GraspFilterBank, check_grasp_config
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.nbo import nbo_plan, needs_estimate
from pile_retrieval.systems.plan_types import BBOX_COSTS, Exclusions, PlanDecision, PlannerConfig
from pile_retrieval.systems.push_types import check_push_config
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.scene import UNSEEN_TARGET_ORDERS, Scene
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid


def check_planner_config(config: PlannerConfig, gripper: GripperGeometry) -> None:
    """Raises systems.checks.ConfigError naming the first bad field (relative to
    PlannerConfig); the grasp filters are checked against the gripper they are drawn from."""
    checks.choice(config, "bbox_cost", BBOX_COSTS)
    checks.choice(config, "unseen_target_order", tuple(UNSEEN_TARGET_ORDERS))
    for name in ("max_tree_nodes", "max_oracle_states"):
        checks.require(getattr(config, name) >= 1, name, getattr(config, name), "an integer >= 1")
    seed = config.seed
    ok = seed is None or (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0)
    checks.require(ok, "seed", seed, "an integer >= 0, or null (the scenario's seed)")
    try:
        check_grasp_config(config.grasp, gripper)
    except ConfigError as e:
        raise e.within("grasp") from None
    try:
        check_push_config(config.push)
    except ConfigError as e:
        raise e.within("push") from None


def planner_bank(
    config: PlannerConfig, gripper: GripperGeometry, grid: TableGrid
) -> GraspFilterBank:
    """The grasp filter bank of a planner's config, checked first (check_planner_config)."""
    check_planner_config(config, gripper)
    return GraspFilterBank(grid, config.grasp, gripper)


def target_centroid(seg: Segmentation) -> np.ndarray | None:
    """Centroid in W of the segmentation's target region, or None when the target is not seen."""
    t = seg.target_index
    if t is None or not 0 <= t < len(seg.regions) or not len(seg.regions[t].points):
        return None
    return np.asarray(seg.regions[t].points, float).mean(axis=0)


# The inputs of the planners on perception, in port order.
PLANNER_INPUTS = ("segmentation", "target_estimate", "exclusions")
# Model values of the shared inputs.
SHARED_INPUT_MODELS = {
    "segmentation": Segmentation,
    "target_estimate": TargetEstimate,
    "exclusions": Exclusions,
}


class PlannerPorts(LeafSystem):
    """A planner's ports: the inputs `inputs` names, in that order, each either one of the
    shared ones ("segmentation", "target_estimate", "exclusions") or a (name, model value)
    pair of the planner's own (an int model value: a vector input of that size), and the
    output "decision" (abstract PlanDecision), computed on
    demand from all of them by plan(context), which subclasses implement. The decision's
    target_W is the target's centroid in "segmentation", when that is declared and has a
    value."""

    def __init__(self, name: str, inputs=PLANNER_INPUTS):
        super().__init__()
        self.set_name(name)
        self._inputs = {}
        for spec in inputs:
            port, model = (spec, SHARED_INPUT_MODELS[spec]()) if isinstance(spec, str) else spec
            if isinstance(model, int) and not isinstance(model, bool):  # a vector of that size
                self._inputs[port] = self.DeclareVectorInputPort(name=port, size=model)
            else:
                self._inputs[port] = self.DeclareAbstractInputPort(
                    name=port, model_value=AbstractValue.Make(model)
                )
        self.DeclareAbstractOutputPort(
            name="decision",
            alloc=lambda: AbstractValue.Make(PlanDecision()),
            calc=weak(self._calc),
            prerequisites_of_calc={p.ticket() for p in self._inputs.values()},
        )

    def plan(self, context) -> PlanDecision:
        raise NotImplementedError

    def port(self, name: str):
        """The input port `name`."""
        return self._inputs[name]

    def optional(self, context, name: str):
        """The value of input `name`, or None when it is not declared or has no value."""
        port = self._inputs.get(name)
        return port.Eval(context) if port is not None and port.HasValue(context) else None

    def _decide(self, context) -> PlanDecision:
        return self.plan(context)

    def _calc(self, context, output):
        seg = self.optional(context, "segmentation")  # perception first: it is timed on its own
        d = self._decide(context)
        d.target_W = target_centroid(seg) if seg is not None else None
        output.set_value(d)


class PlannerSystem(PlannerPorts):
    """The planners on the robot's own perception: the inputs PLANNER_INPUTS and then `extra`
    (PlannerPorts' specs), the config checked and its grasp filter bank built once, the Scene
    of the segmentation and the exclusions; PlanDecision.elapsed_ms times plan(context)."""

    def __init__(
        self,
        name: str,
        config: PlannerConfig,
        gripper: GripperGeometry,
        grid: TableGrid = TableGrid(),
        extra=(),
    ):
        self._config = config
        self._bank = planner_bank(config, gripper, grid)
        super().__init__(name, PLANNER_INPUTS + tuple(extra))

    def _decide(self, context) -> PlanDecision:
        t0 = time.perf_counter()
        d = self.plan(context)
        d.elapsed_ms = 1e3 * (time.perf_counter() - t0)
        return d

    @property
    def bank(self) -> GraspFilterBank:
        return self._bank

    @property
    def config(self) -> PlannerConfig:
        return self._config

    def _scene(self, context):
        seg = self.port("segmentation").Eval(context)
        exclusions = self.optional(context, "exclusions")
        return seg, Scene.from_segmentation(seg, self._bank, exclusions)


class NextBestOption(PlannerSystem):
    """NBO (Algorithm 1). Reads "target_estimate" only when the target is seen and either not
    graspable (T_e is then the estimate joined with the visible target), partly covered or
    cut by the image's edge."""

    def __init__(
        self, config: PlannerConfig, gripper: GripperGeometry, grid: TableGrid = TableGrid()
    ):
        super().__init__("nbo_planner", config, gripper, grid)

    def plan(self, context) -> PlanDecision:
        seg, scene = self._scene(context)
        t = seg.target_index
        te = self.port("target_estimate").Eval(context) if needs_estimate(scene, t) else None
        return nbo_plan(scene, t, te, self._config)


class BaselinePlanner(PlannerSystem):
    """Baseline (Algorithm 6); "target_estimate" is declared for port compatibility and unused."""

    def __init__(
        self, config: PlannerConfig, gripper: GripperGeometry, grid: TableGrid = TableGrid()
    ):
        super().__init__("baseline_planner", config, gripper, grid)

    def plan(self, context) -> PlanDecision:
        seg, scene = self._scene(context)
        return baseline_plan(scene, seg.target_index, self._config)
