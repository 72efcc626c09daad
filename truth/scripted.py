"""The scripted planner: takes bags off the pile in a given order, or, without one, the bags
that block the target (truth.relations.blocking, found again at each decision), then the
target, grasping each across its width at its centre. It reads the simulator's poses, so it
lives with the oracle, not with the robot's own systems: it is the stand-in for a perfect
perception, for testing the physical pick and place alone.

    inputs   "bags"      abstract dict name -> BagState   (truth.monitor.PileMonitor)
             "on_top"    abstract set of (upper, lower)   (truth.monitor.PileMonitor)
    output   "decision"  abstract systems.plan_types.PlanDecision (systems.planner.PlannerPorts)

Frames: W world; G gripper (models/robot.py: +z_G approach, +y_G closing); B a bag's frame.
"""

import math

import numpy as np

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems.grasp_filters import GraspConfig
from pile_retrieval.systems.grasping import Grasp, X_WG_top_down
from pile_retrieval.systems.plan_types import PlanDecision, TruthDetails
from pile_retrieval.systems.planner import PlannerPorts
from pile_retrieval.truth import relations
from pile_retrieval.truth.bag_state import BagState


def bag_grasp(bag: BagState, gripper: GripperGeometry, config: GraspConfig) -> Grasp:
    """Top-down straddle grasp of a bag across its short side (closing along the bag's y) at
    its centre: the fingertips go down beside the bag to config.tip_clearance above its lowest
    point, the jaws open to its width plus config.clearance on each side (at most the
    gripper's opening)."""
    y_B = bag.X_WB.rotation().matrix()[:, 1]
    theta = math.atan2(y_B[1], y_B[0]) % math.pi
    p = bag.p_WO
    z = bag.bottom_z + config.tip_clearance + gripper.tip_offset
    width = min(float(bag.size[1]) + 2 * config.clearance, gripper.max_opening)
    return Grasp(
        X_WG=X_WG_top_down(float(p[0]), float(p[1]), z, theta),
        width=width,
        x=float(p[0]),
        y=float(p[1]),
        theta=theta,
        object_width=float(bag.size[1]),
        response=1.0,
        obstacle_response=1.0,
        z_top=bag.top_z,
        z_support=0.0,
    )


def scripted_plan(
    bags: dict,
    relation: set,
    target: str,
    remove: list,
    gripper: GripperGeometry,
    config: GraspConfig,
) -> PlanDecision:
    """The next bag of `remove` still in the pile, else (remove empty) the first bag that
    blocks the target, else the target."""
    if remove:
        queue = [n for n in remove if relations.in_pile(bags[n])]
        why = "next in the scripted removal order"
    else:
        queue = relations.blocking(bags, relation, target)
        why = "blocks the target (nothing on top of it; highest first)"
    if not queue:
        why = "removals done" if remove else "the target is uncovered"
    name = queue[0] if queue else target
    bag = bags[name]
    return PlanDecision(
        planner="scripted",
        bag_name=name,
        is_target=not queue,
        grasp=bag_grasp(bag, gripper, config),
        reason=why,
        p_WO=np.asarray(bag.p_WO, float),
        truth=TruthDetails(removals=list(queue)),
    )


class ScriptedPlanner(PlannerPorts):
    """The scripted planner as a system (see the module docstring for its ports)."""

    def __init__(
        self,
        target: str,
        remove: list,
        gripper: GripperGeometry,
        config: GraspConfig = GraspConfig(),
    ):
        self._args = (target, list(remove), gripper, config)
        super().__init__("scripted_planner", (("bags", {}), ("on_top", set())))

    def plan(self, context) -> PlanDecision:
        target, remove, gripper, config = self._args
        on_top = self.port("on_top").Eval(context) if not remove else set()
        return scripted_plan(
            self.port("bags").Eval(context), on_top, target, remove, gripper, config
        )
