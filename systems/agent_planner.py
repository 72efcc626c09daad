"""The agent planner: the planner an outside agent (a Gymnasium policy, pile_retrieval.gym)
drives. It lists the grasps VALIDGRASP / VALIDGRASPOBST propose, one slot per region of the
segmentation (slot i: region i's grasp, Scene.graspable(i); slots of regions without one, and
past the last region, are empty), and its decision picks the slot its "action" input names.

The scene is prepared as NBO prepares its own (systems/nbo.py): where NBO reads the target's
estimate (needs_estimate), the target's grasp is centred on its estimated whole shape
(centre_on_estimate), so a slot holds the very grasp NBO would take of that region.

An action that names an empty slot, or no slot (< 0, >= slots), gives up: the decision has
neither grasp nor push, and the supervisor ends the episode with the reason.

Ports (besides the shared inputs "segmentation", "target_estimate", "exclusions" and the
output "decision", systems/planner.py):
    input   "action"       vector (1,): the slot to pick (rounded to the nearest integer)
    outputs "candidates"   abstract AgentCandidates: each slot's pick decision, or None
            "action_mask"  vector (slots,): 1.0 where the slot holds a grasp, else 0.0

Frames: W world (z up, table top z = 0); G gripper (models/robot.py).
"""

import copy
import time
from dataclasses import dataclass, field
from typing import ClassVar, cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems.grasping import Grasp
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.nbo import centre_on_estimate, needs_estimate
from pile_retrieval.systems.plan_types import PlanDecision, PlannerConfig
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.user_planner import UserPlanner

# Slots of the agent planner's list (regions past the last slot cannot be picked).
SLOTS = 32


def slot_grasps(
    scene: Scene, target: int | None, te: TargetEstimate | None, slots: int
) -> list[Grasp | None]:
    """Each slot's grasp: slot i holds region i's VALIDGRASPOBST grasp (scene.graspable), None
    where it has none or there is no region i. With `te` (read where needs_estimate says NBO
    reads it) the target's grasps are first centred on it, as NBO centres them (changes
    `scene`)."""
    if target is not None and te is not None:
        centre_on_estimate(scene, target, te)
    return [scene.graspable(i) if i < len(scene) else None for i in range(slots)]


def grasp_rows(grasps: list) -> np.ndarray:
    """(slots, 4) x, y (W, m), theta (rad from W's x, [0, pi)) and jaw opening (m) of each
    slot's grasp; zeros for empty slots."""
    out = np.zeros((len(grasps), 4))
    for i, g in enumerate(grasps):
        if g is not None:
            out[i] = (g.x, g.y, g.theta, g.width)
    return out


@dataclass
class AgentCandidates:
    """The agent planner's list: each slot's pick decision (None: the slot is empty)."""

    decisions: list = field(default_factory=list)

    @property
    def mask(self) -> np.ndarray:
        """(slots,) bool: which slots hold a grasp."""
        return np.array([d is not None for d in self.decisions], bool)

    @property
    def grasps(self) -> list:
        return [None if d is None else d.grasp for d in self.decisions]


def agent_decision(candidates: AgentCandidates, action: float, planner: str) -> PlanDecision:
    """The decision of `action` (a slot index, rounded) on `candidates`: that slot's pick, or
    giving up when the slot is empty or there is none of that index."""
    k = int(np.rint(action)) if np.isfinite(action) else -1
    n = len(candidates.decisions)
    if 0 <= k < n and candidates.decisions[k] is not None:
        d = copy.copy(candidates.decisions[k])
        d.reason = f"agent: slot {k}"
        return d
    valid = [int(i) for i in np.flatnonzero(candidates.mask)]
    return PlanDecision(
        planner=planner, reason=f"agent: action {k} names no grasp (slots with one: {valid})"
    )


class AgentPlanner(UserPlanner):
    """The decision is the slot the "action" input names (the module docstring)."""

    label = "agent"
    # How many slots the list has.
    slots: ClassVar[int] = SLOTS

    def __init__(
        self, config: PlannerConfig, gripper: GripperGeometry, grid: TableGrid = TableGrid()
    ):
        super().__init__(config, gripper, grid, extra=(("action", 1),))
        shared = {self.port(p).ticket() for p in ("segmentation", "target_estimate", "exclusions")}
        self._candidates = self.DeclareAbstractOutputPort(
            name="candidates",
            alloc=lambda: AbstractValue.Make(AgentCandidates()),
            calc=weak(self._calc_candidates),
            prerequisites_of_calc=shared,
        )
        self.DeclareVectorOutputPort(
            name="action_mask",
            size=self.slots,
            calc=weak(self._calc_mask),
            prerequisites_of_calc=shared,
        )

    def _calc_candidates(self, context, output):
        obs = self.observe(context)
        te = obs.target_estimate if needs_estimate(obs.scene, obs.target) else None
        grasps = slot_grasps(obs.scene, obs.target, te, self.slots)
        output.set_value(
            AgentCandidates(
                [
                    None if g is None else obs.pick(i, g, f"agent: slot {i}")
                    for i, g in enumerate(grasps)
                ]
            )
        )

    def candidates(self, context) -> AgentCandidates:
        """The "candidates" output's value in `context`."""
        return cast(AgentCandidates, self._candidates.Eval(context))

    def _calc_mask(self, context, output: BasicVector):
        output.SetFromVector(self.candidates(context).mask.astype(float))

    def _decide(self, context) -> PlanDecision:
        t0 = time.perf_counter()
        action = self.optional(context, "action")
        k = float(action[0]) if action is not None else -1.0
        d = agent_decision(self.candidates(context), k, self.label)
        d.planner = self.label
        d.elapsed_ms = 1e3 * (time.perf_counter() - t0)
        return d
