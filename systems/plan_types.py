"""What the planners exchange: their config (PlannerConfig), the supervisor's exclusions
(Exclusions: grasps and objects not to try again) and their answer (PlanDecision: a core every
planner fills, plus the details only one kind of planner has: NboDetails, TaskDetails,
TruthDetails).

Frames: W world (z up, table top z = 0); G gripper (models/robot.py).
"""

from dataclasses import dataclass, field

import numpy as np

from pile_retrieval.systems.grasp_filters import GraspConfig
from pile_retrieval.systems.grasping import Grasp
from pile_retrieval.systems.push_types import PushConfig, PushDecision


@dataclass
class PlannerConfig:
    grasp: GraspConfig = field(default_factory=GraspConfig)
    # Cap on NBO tree nodes (a region may appear on several branches, never twice on one).
    max_tree_nodes: int = 5000
    # Cap on removal sets the oracle explores.
    max_oracle_states: int = 20000
    # Overlaps (m^2) at or below this count as none.
    min_overlap: float = 1e-6
    # What Eq. 2 minimises over the poses valid on T_e: "area" (the paper: the weighted area of
    # the other regions in the gripper box) or "removals" (the number of regions to take away
    # to clear the box: those overlapping it by more than bbox_region_overlap weighted pixels
    # and all regions on top of them, transitively; ties by area). bbox_region_overlap < 0:
    # (1 - GRASPOBSTTH) x one finger footprint, the most one region may overlap without failing
    # VALIDGRASPOBST by itself.
    bbox_cost: str = "area"
    bbox_region_overlap: float = -1.0
    # Which free top region goes first while the target is not seen (both planners): "area",
    # the largest (REGIONWITHMAXAREA, the paper's Alg. 1 lines 1-3 and Alg. 6), or "height",
    # the one standing highest (median height of its top; ties by area). A target out of sight
    # lies under something, and the higher a bag stands the more lies beneath it: a bag resting
    # on the table hides nothing whole.
    unseen_target_order: str = "height"
    # Pushes, when no region has a valid grasp (systems/push_planning.py).
    push: PushConfig = field(default_factory=PushConfig)
    # Seed of what a planner draws at random (the random planner), an integer >= 0. None: the
    # scenario's seed, which trial k of a sweep offsets by k (Scenario.planner_config), so that
    # each episode draws its own and the same episode draws the same again.
    seed: int | None = None


BBOX_COSTS = ("area", "removals")


# How close a pose must be to an excluded grasp to be excluded with it: m, rad.
EXCLUSION_RADIUS = 0.02
EXCLUSION_ANGLE = float(np.radians(20.0))


@dataclass
class Exclusion:
    """A grasp not to propose again (it was unreachable or failed): G's position in W, m, and
    its closing angle from W's x, rad (a parallel-jaw grasp and its 180-degree twin are one)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    # Why: "unreachable", "missed" or "slipped".
    reason: str = ""


def _near(x: float, y: float, angle: float, px: float, py: float, pa: float) -> bool:
    """Whether (x, y) lies within EXCLUSION_RADIUS of (px, py) and the direction `angle`
    within EXCLUSION_ANGLE of `pa` (rad from W's x, directions: over the full circle)."""
    d_ang = abs((angle - pa + np.pi) % (2 * np.pi) - np.pi)
    return bool(np.hypot(x - px, y - py) < EXCLUSION_RADIUS and d_ang < EXCLUSION_ANGLE)


@dataclass
class Exclusions:
    """What the supervisor tells the planners not to try again (their "exclusions" input)."""

    # Grasps: no pose within EXCLUSION_RADIUS and EXCLUSION_ANGLE of one is valid.
    grasps: list = field(default_factory=list)
    # Objects, by a point of theirs in W (x, y), m: the region whose footprint holds the point
    # is not picked (it stays an obstacle and a support).
    objects: list = field(default_factory=list)
    # Pushes, by their start point in W (x, y), m, and direction angle from W's x, rad: no push
    # starting within EXCLUSION_RADIUS of one along a direction within EXCLUSION_ANGLE is made.
    pushes: list = field(default_factory=list)
    # Pushes made since the last successful pick, each [x, y, angle, distance]: the pushed
    # region's centroid where the push was to take it (W, m), the direction's angle from W's x
    # (rad) and the distance (m). The next image showed no grasp, or the pick it gave failed:
    # a region whose centroid lies within EXCLUSION_RADIUS of one is not pushed again along a
    # direction within EXCLUSION_ANGLE by as far or less (near_pushed).
    pushed: list = field(default_factory=list)

    def copy(self) -> "Exclusions":
        """A copy with new lists (of the same entries, which are never changed)."""
        return Exclusions(
            list(self.grasps), list(self.objects), list(self.pushes), list(self.pushed)
        )

    def near_pushed(self, x: float, y: float, angle: float, distance: float) -> bool:
        """Whether pushing a region with its centroid at (x, y) along `angle` (rad from W's x)
        by `distance` (m) repeats a push in `pushed`."""
        return any(
            _near(x, y, angle, px, py, pa) and distance <= pd + 1e-9
            for px, py, pa, pd in self.pushed
        )

    def near_push(self, x: float, y: float, angle: float) -> bool:
        """Whether a push from (x, y) along `angle` (rad from W's x) is near an excluded one."""
        return any(_near(x, y, angle, px, py, pa) for px, py, pa in self.pushes)

    def near_grasp(self, x, y, theta) -> np.ndarray:
        """Which of the poses (G's positions x, y in W, m, and closing angles theta from W's x,
        rad; arrays of one shape) lie within EXCLUSION_RADIUS and EXCLUSION_ANGLE of an
        excluded grasp."""
        x, y, theta = (np.asarray(v, float) for v in (x, y, theta))
        out = np.zeros(np.shape(theta), bool)
        for e in self.grasps:
            d_ang = np.abs((theta - e.theta + np.pi / 2) % np.pi - np.pi / 2)
            near = np.hypot(x - e.x, y - e.y) < EXCLUSION_RADIUS
            out |= near & (d_ang < EXCLUSION_ANGLE)
        return out


@dataclass
class NboDetails:
    """What only NBO (and nbo-task) decide with: the tree, *BBox and Eq. 1's overlaps."""

    # The branch of the chosen region, region indices from the target (root) outwards.
    branch: list = field(default_factory=list)
    # Every branch, its first graspable region r_i (None: none) and the overlap with *BBox
    # of its part from the root to r_i, best first: [(indices, r_i, m^2), ...].
    branches: list = field(default_factory=list)
    # Overlap of every other region with *BBox (m^2): {region index: m^2}.
    overlaps: dict = field(default_factory=dict)
    # *BBox (Eq. 2-3) as a Grasp on T_e (pose and footprint corners), or None.
    best_bbox: Grasp | None = None
    # The tree as (region, parent region or None) pairs in BFS order.
    tree: list = field(default_factory=list)
    # The method of the target estimate T_e it used (TargetEstimate.method), or None.
    estimate_method: str | None = None


@dataclass
class TaskDetails:
    """What only nbo-task decides with: the task and its candidate grasps."""

    # The task.
    name: str = ""
    # The threshold of m_suit.
    suit_threshold: float | None = None
    # The candidates ranked (TaskCandidate of systems/task_grasping.py, most suitable first)
    # the choice was made among.
    candidates: list = field(default_factory=list)
    # The target's grasp (chosen, or *BBox when others must go first) as a TaskCandidate,
    # and whether it is task-suitable.
    grasp: object | None = None


@dataclass
class TruthDetails:
    """What only the truth planners (oracle, scripted) decide with: the removals."""

    # Names of the bags to take off before the target, in order: the oracle's shortest
    # removal sequence, the scripted planner's bags still to go (empty: the target now).
    removals: list = field(default_factory=list)
    # Oracle: len(removals), or None when no sequence makes the target graspable.
    min_removals: int | None = None


@dataclass
class PlanDecision:
    """One planning step's answer: a planner's "decision" output, which the supervisor reads: a
    pick (a grasp), a push (no grasp, a push), or neither: the planner gives up."""

    # "nbo", "nbo-task", "baseline", "oracle", "scripted", "random", or a plug-in's label
    # (systems/user_planner.py).
    planner: str = ""
    # Index of the region to pick in the Segmentation it was planned on (None: unmatched/none).
    region_index: int | None = None
    # Bag name when known: the region's matched color name (unique when colors are unique),
    # or the ground-truth bag for the oracle.
    bag_name: str | None = None
    # True when the chosen region is the target (pick it and place it: the episode ends).
    is_target: bool = False
    # The grasp, checked valid (VALIDGRASPOBST) before the decision is returned.
    grasp: Grasp | None = None
    # Why this region: which rule of the algorithm (and which fallback) chose it.
    reason: str = "not planned"

    # Where the camera sees the target: the centroid of its region in W, or None (not seen).
    target_W: np.ndarray | None = None
    # Wall time of planning (scene, grasp search, tree, and the target estimate when NBO
    # needs one), ms; the segmentation is timed on its own (Segmentation.elapsed_ms).
    elapsed_ms: float = 0.0

    # Reference point O of the chosen object in W (grid centroid of its footprint, half-way
    # between its top and its support): the supervisor places it (PickRequest.p_GO).
    p_WO: np.ndarray | None = None
    # The chosen bag's two ends on its long axis (of its footprint) through the grasp, in W,
    # (2, 3): the farther from the grasp first. Held off its middle, a bag hangs by its far end;
    # the supervisor has the target laid down from it (PickRequest.ends_G). None: unknown.
    ends_W: np.ndarray | None = None
    # An object target: how high O lies above the object's lowest point as it is set down
    # (as held, or upright with up_W; the supervisor sets it down there, whatever the place's
    # z), m; None for a bag.
    place_height: float | None = None
    # An object target set down upright: its upright axis (its model's z) in W at the grasp;
    # the supervisor has it stand vertical at the place (PickRequest.up_G). None: as held.
    up_W: np.ndarray | None = None

    # A push instead of a pick (no grasp then): the pushed region, its start, direction and
    # distance, and what it is predicted to do. None: no push.
    push: PushDecision | None = None

    # The details of one kind of planner, None for the others.
    nbo: NboDetails | None = None
    task: TaskDetails | None = None
    truth: TruthDetails | None = None

    @property
    def ok(self) -> bool:
        """The decision picks: it has a grasp."""
        return self.grasp is not None

    @property
    def is_push(self) -> bool:
        """The decision pushes: no grasp, a push."""
        return self.grasp is None and self.push is not None and self.push.ok

    @property
    def acts(self) -> bool:
        """The decision moves the arm: a pick or a push (else the planner gives up)."""
        return self.ok or self.is_push

    @property
    def what(self) -> str:
        """What is picked, for logs: the bag name the planner believes, else the region."""
        return self.bag_name or (
            f"region {self.region_index}" if self.region_index is not None else ""
        )
