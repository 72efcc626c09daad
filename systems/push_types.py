"""What push planning is configured by and answers (PushConfig, PushDecision), apart from the
planning itself (systems/push_planning.py), so that the planners' types (systems/plan_types.py)
can hold them.

Frames: W world (z up, table top z = 0). A direction is a unit vector in W's xy.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from pile_retrieval.systems import checks

PUSH_POLICIES = ("free_space", "target_branch")


@dataclass
class PushConfig:
    # How the push is chosen: "target_branch" (most graspable regions on the target's branch,
    # the target first) or "free_space" (most free space around the pushed region).
    policy: str = "target_branch"
    # Whether the planners push at all when no region has a valid grasp (false: they never do).
    enabled: bool = True
    # The distances a region may be pushed by, m.
    distances: list[float] = field(default_factory=lambda: [0.03, 0.05, 0.08])
    # How many regions in front a push may move along with the pushed one (a row pushed
    # together), each with what lies on it; a further one stops it.
    max_chain: int = 2
    # A push that another region stops before this distance is blocked; later, shortened, m.
    min_distance: float = 0.02
    # Gap between the closed fingers and the region's edge at the start point, m.
    standoff: float = 0.01
    # Margin around the closed gripper's footprint that must be free at the start point, m.
    clearance: float = 0.005
    # New overlap (m^2) of the pushed footprint with another region that still counts as
    # touching it, not running into it (3 pixels of 4 mm).
    contact_overlap: float = 4.8e-5
    # Width of the ring around the pushed footprint whose free part "free_space" maximises, m.
    free_space_radius: float = 0.03
    # Push directions of one region closer than this are one, degrees.
    merge_angle_deg: float = 15.0
    # End pushes: from the middle of each end of the region's long axis, along the axis turned
    # by this angle either way (a bag flush along a wall or a neighbour slides off it
    # diagonally, where no gripper fits behind its long side); 0: none, degrees.
    skew_deg: float = 25.0
    # Seed of the draw that breaks ties between equally good pushes.
    seed: int = 0


def check_push_config(cfg: PushConfig) -> None:
    """Raises systems.checks.ConfigError naming the first bad PushConfig field."""
    checks.choice(cfg, "policy", PUSH_POLICIES)
    checks.require(
        len(cfg.distances) > 0 and all(math.isfinite(d) and d > 0 for d in cfg.distances),
        "distances",
        cfg.distances,
        "one or more distances > 0, m",
    )
    checks.at_least(cfg, ("min_distance", "standoff", "clearance", "contact_overlap"), 0.0)
    checks.at_least(cfg, ("free_space_radius",), 0.0, strict=True)
    checks.in_range(cfg, "merge_angle_deg", 0.0, 90.0)
    checks.in_range(cfg, "skew_deg", 0.0, 60.0)
    checks.require(
        isinstance(cfg.max_chain, int) and cfg.max_chain >= 0,
        "max_chain",
        cfg.max_chain,
        "an integer >= 0",
    )
    checks.require(isinstance(cfg.seed, int), "seed", cfg.seed, "an integer")


@dataclass
class PushDecision:
    """The chosen push (what the supervisor turns into a PushRequest, and its episode.json
    record), or none (ok is False) when no candidate is left."""

    # The policy that chose it (PushConfig.policy).
    policy: str = ""
    # Why this push, or why none.
    reason: str = "no push"
    # The pushed region's index in the Scene and its bag name, when known.
    region_index: int | None = None
    bag_name: str | None = None
    # Start point in W (m, (3,)), unit direction in W's xy ((2,)) and distance (m) of the push.
    p_W_start: np.ndarray | None = None
    direction: np.ndarray | None = None
    distance: float = 0.0
    # Gap between the closed fingers and the region's edge at the start (PushConfig.standoff):
    # the gripper travels distance + standoff, m.
    standoff: float = 0.0
    # Centroid of the pushed region's footprint in W's xy before the push, m (2,): where the
    # next image is searched for it (push_planning.measured_displacement).
    centroid_W: np.ndarray | None = None
    # The predicted displacement of the pushed footprint in W's xy, m, (2,), and whether the
    # push is predicted to stop short of its distance.
    displacement: np.ndarray | None = None
    shortened: bool = False
    # The regions predicted to move with it.
    moved: list = field(default_factory=list)
    # The regions of interest graspable before the push and predicted graspable after it.
    graspable_before: list = field(default_factory=list)
    graspable: list = field(default_factory=list)
    # Predicted free fraction of the ring around the pushed footprint.
    free_space: float = 0.0
    # How many candidate pushes were predicted (blocked ones included).
    considered: int = 0

    @property
    def ok(self) -> bool:
        return self.region_index is not None
