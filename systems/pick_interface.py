"""What PickAndPlace's users hand it and read from it: the PickRequest on its "request" port,
the PickStatus on its "status" port (both exchanged with the supervisor), and its parameters
(PickAndPlaceParams).

Frames:
  W  world (origin at the iiwa base, x forward, z up, table top z = 0);
  G  gripper frame: origin between the finger pads at the pad centre, +z the approach direction
     (palm -> fingertips), +y the closing direction;
  O  the object's reference point (its centre), used for placing: p_GO in a request.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.all import RigidTransform

from pile_retrieval.systems import checks

# --------------------------------------------------------------------------------------------
# Data exchanged with the supervisor.


@dataclass
class PickRequest:
    """What to pick and where to put it. A new `id` means a new request; id < 0: no request
    (the "request" port always holds a PickRequest: Drake abstract values cannot be None)."""

    # Request number; PickAndPlace starts a new action when it sees an id it has not served.
    id: int = -1
    # Pose of the gripper frame G at the grasp, in W.
    X_WG: RigidTransform = field(default_factory=RigidTransform)
    # Jaw opening (distance between the finger pads) before closing, m.
    width: float = 0.0
    # Where the object's reference point O should end up, in W (p_WO at release), m.
    place: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # Position of O in G at the grasp (so that O, not G, goes to `place`); zero: O at G.
    p_GO: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # Extra height above `place` at which the jaws open (e.g. above a bin's walls), m.
    release_height: float = 0.0
    # The object's two ends on its long axis through G, in G at the grasp, (2, 3): the farther
    # from G first (z unused); zeros: none given. A bag held well off its middle hangs from
    # the pads with its far end lowest, and is laid down from it (PickAndPlaceParams.lay_*).
    ends_G: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    # The object's upright axis (its model's z, O's z) in G at the grasp; at the place G is
    # tilted so that this axis stands vertical (an object picked leaning is set down upright,
    # not on its rim, from which it falls over). Zeros: set down as held.
    up_G: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # Free text for logs: what is picked (bag or region name).
    what: str = ""


@dataclass
class PickStatus:
    """What PickAndPlace reports on its "status" port."""

    # Id of the request being served or last served (-1: none yet).
    request_id: int = -1
    # Current mode name (Mode.name).
    mode: str = "IDLE"
    # "idle" (nothing served yet), "busy", "done", "missed", "slipped" or "unreachable".
    outcome: str = "idle"
    # Simulated time at which the request was accepted and at which it finished, s.
    t_start: float = float("nan")
    t_end: float = float("nan")
    # Seconds spent in each mode of this action, by mode name.
    phases: dict = field(default_factory=dict)
    # Jaw opening measured at the end of CLOSE, m (nan before).
    closed_width: float = float("nan")
    # Human-readable detail (which waypoint was unreachable, ...).
    detail: str = ""

    @property
    def finished(self) -> bool:
        return self.outcome in ("done", "missed", "slipped", "unreachable")


@dataclass
class PickAndPlaceParams:
    # Period of the state machine's update, s.
    period: float = 0.01
    # Height of the pre-grasp above the grasp (along -z_G for a top-down grasp), m.
    approach_height: float = 0.14
    # Lift of the grasped object above the grasp, m.
    lift_height: float = 0.20
    # Fraction of the iiwa velocity limits used by the free moves with empty jaws (to the
    # pre-grasp, back home): most of an episode's simulated time is spent in free moves.
    speed_fraction: float = 1.0
    # The same for the free move carrying the object to above the place or the bin: a bag held
    # off its middle swings about the pads, more the faster it is carried.
    carry_speed_fraction: float = 0.85
    # Slower fraction for the Cartesian-like descent, lift and placing moves (a held bag
    # swings less).
    fine_speed_fraction: float = 0.35
    # Number of intermediate IK points of straight-line moves (descend, lift, lower).
    line_points: int = 3
    # Closing: at least / at most this long, done when the jaws' speed drops below close_speed.
    close_min_s: float = 0.35
    close_max_s: float = 1.5
    close_speed: float = 0.004
    # Commanded opening while squeezing, m. The fingers' PD pushes with kp x (opening - this) / 2
    # up to the force limit: with 0 a 1.2 cm mug handle gets 12 N per finger (too little to
    # stop it swinging about the pads); -0.05 reaches the force limit on anything the jaws
    # hold.
    squeeze_width: float = -0.05
    # Measured opening below which the jaws hold nothing (missed / slipped), m.
    empty_width: float = 0.006
    # Slipped also when the opening falls below this fraction of the opening at the end of CLOSE.
    slip_fraction: float = 0.5
    # Time with the jaws open at the place before retreating, s.
    release_s: float = 0.45
    # A bag held at least this far from its middle (half the difference of its ends' distances
    # from G, PickRequest.ends_G, m) hangs from the pads with its far end lowest. Lowered
    # straight down it folds under the pads and falls over to one side, 5-9 cm from its place;
    # instead it is laid down from that end: the end is lowered to where it is to lie, then
    # the pads swing down about it to the place, the bag unrolling along its length
    # (`lay_path`). 0 lays every such request.
    lay_min_offset: float = 0.02
    # Intermediate poses of that swing, and how far the hanging end is pressed onto the table
    # before it (m): friction then holds the end where it touched while the bag unrolls.
    lay_points: int = 6
    lay_press: float = 0.02
    # Opening commanded when idle at home, m (at release the jaws open fully).
    idle_width: float = 0.02
    # IK tolerances: position (m) and orientation (rad).
    ik_pos_tol: float = 2e-4
    ik_rot_tol: float = math.radians(0.2)


def check_pick_and_place_params(p: PickAndPlaceParams) -> None:
    """Raises systems.checks.ConfigError naming the first bad field."""
    checks.at_least(
        p,
        (
            "period",
            "speed_fraction",
            "carry_speed_fraction",
            "fine_speed_fraction",
            "close_max_s",
            "ik_pos_tol",
            "ik_rot_tol",
        ),
        0.0,
        strict=True,
    )
    checks.at_least(
        p,
        (
            "approach_height",
            "lift_height",
            "close_min_s",
            "close_speed",
            "empty_width",
            "slip_fraction",
            "release_s",
            "idle_width",
            "lay_min_offset",
            "lay_press",
        ),
        0.0,
    )
    for name in ("speed_fraction", "carry_speed_fraction", "fine_speed_fraction"):
        checks.in_range(p, name, 0.0, 1.0)
    checks.require(p.line_points >= 0, "line_points", p.line_points, "an integer >= 0")
    checks.require(p.lay_points >= 0, "lay_points", p.lay_points, "an integer >= 0")
