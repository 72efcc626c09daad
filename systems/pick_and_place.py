"""Physical pick and place with the iiwa14 and the parallel-jaw gripper.

A pick request names a grasp pose X_WG, the jaw opening before closing and a place position.
`PickAndPlace` plans the whole motion when the request arrives (inverse kinematics per waypoint,
seeded from the previous solution, on an internal controller plant of the iiwa and the gripper
without bags), then runs it as a state machine

    IDLE -> APPROACH -> DESCEND -> CLOSE -> LIFT -> CARRY -> RELEASE -> RETREAT -> IDLE

and reports the outcome from the robot's own sensors (no ground truth): "missed" when the jaws
close on nothing, "slipped" when the opening collapses while the object is carried,
"unreachable" when a waypoint has no IK solution (the arm then does not move), else "done".
Grasping is physical: the object is held only by the friction of the squeezing fingers.

Frames:
  W  world (origin at the iiwa base, x forward, z up, table top z = 0);
  G  gripper frame: origin between the finger pads at the pad centre, +z the approach direction
     (palm -> fingertips), +y the closing direction;
  O  the object's reference point (its centre), used for placing: p_GO in a request.
"""

import copy
import enum
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from pydrake.all import (
    AbstractValue,
    InverseKinematics,
    LeafSystem,
    MultibodyPlant,
    PiecewisePolynomial,
    RigidTransform,
    RotationMatrix,
    SolverOptions,
    SnoptSolver,
)

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems import checks
from pile_retrieval.systems.lifetime import weak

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


class Mode(enum.IntEnum):
    IDLE = 0
    APPROACH = 1
    DESCEND = 2
    CLOSE = 3
    LIFT = 4
    CARRY = 5
    RELEASE = 6
    RETREAT = 7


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
    # up to the force limit: 0 squeezed a 1.2 cm mug handle with 12 N per finger (too little
    # to stop it swinging about the pads); -0.05 reaches the force limit on anything the jaws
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
    checks.at_least(p, ("period", "speed_fraction", "carry_speed_fraction",
                        "fine_speed_fraction", "close_max_s",
                        "ik_pos_tol", "ik_rot_tol"), 0.0, strict=True)
    checks.at_least(p, ("approach_height", "lift_height", "close_min_s", "close_speed",
                        "empty_width", "slip_fraction", "release_s",
                        "idle_width", "lay_min_offset", "lay_press"), 0.0)
    for name in ("speed_fraction", "carry_speed_fraction", "fine_speed_fraction"):
        checks.in_range(p, name, 0.0, 1.0)
    checks.require(p.line_points >= 0, "line_points", p.line_points, "an integer >= 0")
    checks.require(p.lay_points >= 0, "lay_points", p.lay_points, "an integer >= 0")


# iiwa14 joint velocity limits (KUKA data sheet), rad/s.
IIWA14_VELOCITY_LIMITS = np.radians([85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0])


# --------------------------------------------------------------------------------------------
# Pure geometry.


def flipped(X_WG: RigidTransform) -> RigidTransform:
    """The same parallel-jaw grasp with the jaws swapped: G rotated by pi about z_G."""
    return X_WG.multiply(RigidTransform(RotationMatrix.MakeZRotation(math.pi)))


def translated(X_WG: RigidTransform, dp_W) -> RigidTransform:
    return RigidTransform(X_WG.rotation(), X_WG.translation() + np.asarray(dp_W, float))


def yaw_about_base(p_from_W, p_to_W) -> float:
    """Rotation about the base's z axis that carries the azimuth of p_from to that of p_to."""
    return math.atan2(p_to_W[1], p_to_W[0]) - math.atan2(p_from_W[1], p_from_W[0])


def place_pose(X_WG_grasp: RigidTransform, place_W, p_GO, release_height: float = 0.0
               ) -> RigidTransform:
    """Pose of G at release: the grasp orientation turned about z_W by the base azimuth change
    (so the wrist hardly turns while carrying), positioned so that O lands at place_W."""
    dyaw = yaw_about_base(X_WG_grasp.translation(), place_W)
    R_WG = RotationMatrix.MakeZRotation(dyaw).multiply(X_WG_grasp.rotation())
    p_WG = np.asarray(place_W, float) - R_WG.multiply(np.asarray(p_GO, float))
    p_WG = p_WG + [0.0, 0.0, release_height]
    return RigidTransform(R_WG, p_WG)


def hanging_end(request: PickRequest, params: PickAndPlaceParams) -> Optional[np.ndarray]:
    """The far end in G (x, y) of a request to be laid down (PickAndPlaceParams.lay_min_offset),
    else None."""
    ends = np.asarray(request.ends_G, float)[:, :2]
    far, near = np.linalg.norm(ends, axis=1)
    if far <= 0.0 or 0.5 * (far - near) < params.lay_min_offset:
        return None
    return ends[0]


def lay_path(X_place: RigidTransform, p_GF_xy: np.ndarray, h: float, n: int, press: float
             ) -> list:
    """Poses of G laying a bag down from its hanging end (p_GF_xy: that end in G, x y; h: how
    far G is above the bag's mid-plane where the pads hold it, m). Held by one side of its
    middle a bag hangs with that end d + h below G (d = |p_GF_xy|): first that end is lowered
    onto the table (W: table top z = 0), `press` into it, where it is to lie (F: its place when
    G is at X_place), then G follows n poses of the quarter ellipse about F to X_place, which
    ends the path, the bag unrolling from F along its length. Orientation: X_place's."""
    R = X_place.rotation()
    g = X_place.translation()
    f_xy = g[:2] + R.multiply(np.r_[p_GF_xy, 0.0])[:2]
    d = float(np.linalg.norm(g[:2] - f_xy))
    u = (g[:2] - f_xy) / d
    up = max(d + h - press - g[2], 0.0)
    out = []
    for k in range(n + 2):
        a = 0.5 * math.pi * (1.0 - k / (n + 1))
        out.append(RigidTransform(R, [*(f_xy + d * math.cos(a) * u), g[2] + up * math.sin(a)]))
    return out


def waypoints(request: PickRequest, params: PickAndPlaceParams) -> dict:
    """All gripper poses of one pick and place, by name, in motion order: pre (above the
    grasp), grasp, lift, above_place, lower (the poses from above_place down to place: a
    straight line, or lay_path for a bag hanging by one end), place, leave (above place,
    where the retreat starts). Straight-line moves between pre->grasp, grasp->lift and
    above_place->place (or its first pose on lay_path) are refined by `line`."""
    X_grasp = request.X_WG
    # "Up" for the approach is -z_G: a top-down grasp approaches vertically.
    z_G_W = X_grasp.rotation().matrix()[:, 2]
    X_pre = translated(X_grasp, -params.approach_height * z_G_W)
    X_lift = translated(X_grasp, [0, 0, params.lift_height])
    X_place = place_pose(X_grasp, request.place, request.p_GO, request.release_height)
    end = hanging_end(request, params)
    lay = []
    if end is not None:  # G's height above O, the bag's mid-plane, where the pads hold it
        h = -float(X_grasp.rotation().multiply(np.asarray(request.p_GO, float))[2])
        lay = lay_path(X_place, end, h, params.lay_points, params.lay_press)
    top = lay[0].translation() if lay else X_place.translation()
    transit_z = max(X_lift.translation()[2], top[2] + 0.08)
    X_lift = RigidTransform(X_lift.rotation(), [*X_lift.translation()[:2], transit_z])
    X_above = RigidTransform(X_place.rotation(), [*top[:2], transit_z])
    lower = line(X_above, lay[0], params.line_points) + lay[1:] if lay else \
        line(X_above, X_place, params.line_points)
    X_leave = RigidTransform(X_place.rotation(), [*X_place.translation()[:2], transit_z])
    return {"pre": X_pre, "grasp": X_grasp, "lift": X_lift, "above_place": X_above,
            "lower": lower, "place": X_place, "leave": X_leave}


def line(X_a: RigidTransform, X_b: RigidTransform, n: int) -> list:
    """n intermediate poses (orientation of X_b) on the segment from X_a to X_b, then X_b."""
    pa, pb = X_a.translation(), X_b.translation()
    return [RigidTransform(X_b.rotation(), pa + (pb - pa) * (k / (n + 1))) for k in range(1, n + 2)]


# --------------------------------------------------------------------------------------------
# Kinematics on the controller plant.


class ControllerKinematics:
    """IK and FK of the iiwa with the gripper attached (a plant without bags or table).

    `plant` must be finalized; `iiwa` its iiwa model instance; `frame_G` the gripper frame G.
    Positions of any other joints (e.g. finger sliders) are held at their defaults."""

    def __init__(self, plant: MultibodyPlant, iiwa, frame_G, velocity_limits=None):
        self.plant = plant
        self.iiwa = iiwa
        self.frame_G = frame_G
        self.context = plant.CreateDefaultContext()
        self.nq = plant.num_positions()
        # Map the iiwa's 7 positions into the plant's q.
        idx = np.arange(self.nq, dtype=float)
        self.iiwa_q_index = plant.GetPositionsFromArray(iiwa, idx).astype(int)
        self.q_default = plant.GetPositions(self.context).copy()
        self.q_lower = plant.GetPositionLowerLimits()[self.iiwa_q_index]
        self.q_upper = plant.GetPositionUpperLimits()[self.iiwa_q_index]
        vl = plant.GetVelocityUpperLimits()
        v_index = plant.GetVelocitiesFromArray(iiwa, np.arange(plant.num_velocities(),
                                                                dtype=float)).astype(int)
        v_plant = vl[v_index]
        self.velocity_limits = (np.asarray(velocity_limits, float) if velocity_limits is not None
                                else np.where(np.isfinite(v_plant), v_plant,
                                              IIWA14_VELOCITY_LIMITS))
        self._solver = SnoptSolver()
        self._options = SolverOptions()

    def full_q(self, q7) -> np.ndarray:
        q = self.q_default.copy()
        q[self.iiwa_q_index] = q7
        return q

    def fk(self, q7) -> RigidTransform:
        """X_WG at the iiwa joint positions q7."""
        self.plant.SetPositions(self.context, self.full_q(q7))
        return self.frame_G.CalcPoseInWorld(self.context)

    def fk_frame(self, q7, frame) -> RigidTransform:
        self.plant.SetPositions(self.context, self.full_q(q7))
        return frame.CalcPoseInWorld(self.context)

    def ik(self, X_WG: RigidTransform, q7_seed, pos_tol: float = 5e-4,
           rot_tol: float = math.radians(0.5)) -> Optional[np.ndarray]:
        """iiwa joint positions putting G at X_WG, near q7_seed; None when infeasible."""
        ik = InverseKinematics(self.plant, with_joint_limits=True)
        q = ik.q()
        p = X_WG.translation()
        ik.AddPositionConstraint(self.frame_G, np.zeros(3), self.plant.world_frame(),
                                 p - pos_tol, p + pos_tol)
        ik.AddOrientationConstraint(self.plant.world_frame(), X_WG.rotation(), self.frame_G,
                                    RotationMatrix(), rot_tol)
        prog = ik.get_mutable_prog()
        q_seed = self.full_q(q7_seed)
        others = np.setdiff1d(np.arange(self.nq), self.iiwa_q_index)
        if len(others):
            prog.AddBoundingBoxConstraint(self.q_default[others], self.q_default[others],
                                          q[others])
        prog.AddQuadraticErrorCost(np.eye(self.nq), q_seed, q)
        prog.SetInitialGuess(q, q_seed)
        result = self._solver.Solve(prog, q_seed, self._options)
        if not result.is_success():
            return None
        q7 = result.GetSolution(q)[self.iiwa_q_index]
        # Check independently of the solver's own tolerances.
        X = self.fk(q7)
        if (np.linalg.norm(X.translation() - p) > 2 * pos_tol
                or X.rotation().InvertAndCompose(X_WG.rotation()).ToAngleAxis().angle()
                > 2 * rot_tol):
            return None
        return q7

    def ik_path(self, poses: list, q7_seed) -> Optional[list]:
        """IK for each pose in turn, each seeded from the previous solution; None if any fails."""
        out, q = [], np.asarray(q7_seed, float)
        for X in poses:
            q = self.ik(X, q)
            if q is None:
                return None
            out.append(q)
        return out


def timed_path(qs: list, velocity_limits: np.ndarray, speed_fraction: float,
               min_segment_s: float = 0.15) -> PiecewisePolynomial:
    """A C2 cubic spline through the joint vectors qs (at rest at both ends) whose joint speeds
    stay within speed_fraction of the velocity limits (checked by sampling, rescaled if not)."""
    Q = np.asarray(qs, float)
    if len(Q) == 1:
        Q = np.vstack([Q, Q])
    v = speed_fraction * np.asarray(velocity_limits, float)
    dts = [max(min_segment_s, float(np.max(np.abs(Q[i + 1] - Q[i]) / v)))
           for i in range(len(Q) - 1)]
    # Knots at rest-to-rest ends need more time than the average speed suggests.
    dts[0] *= 1.5
    dts[-1] *= 1.5 if len(dts) > 1 else 1.0
    zero = np.zeros((Q.shape[1], 1))
    for _ in range(4):
        breaks = np.concatenate([[0.0], np.cumsum(dts)])
        traj = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            breaks, Q.T, zero, zero)
        ts = np.linspace(0.0, breaks[-1], 20 * len(dts) + 1)
        qd = traj.derivative(1)
        peak = max(float(np.max(np.abs(qd.value(t).ravel()) / v)) for t in ts)
        if peak <= 1.0 + 1e-6:
            return traj
        dts = [dt * peak * 1.02 for dt in dts]
    return traj


def hold(q, duration: float) -> PiecewisePolynomial:
    q = np.asarray(q, float).reshape(-1, 1)
    return PiecewisePolynomial.ZeroOrderHold([0.0, max(duration, 1e-3)], np.hstack([q, q]))


# --------------------------------------------------------------------------------------------
# The plan of one action.


@dataclass
class Plan:
    """Joint trajectories of one pick and place (each starts at its phase's t = 0)."""
    approach: PiecewisePolynomial
    descend: PiecewisePolynomial
    lift: PiecewisePolynomial
    carry: PiecewisePolynomial
    retreat: PiecewisePolynomial
    # Escape from the grasp when the jaws closed on nothing: back up to pre, then home.
    escape: PiecewisePolynomial
    q_place: np.ndarray
    width: float


def _joint_path(kin: ControllerKinematics, req: PickRequest, q7_start,
                params: PickAndPlaceParams) -> tuple:
    """IK of one variant's waypoints: ((q_pre, q_down, q_up, q_above, q_lower, q_leave),
    its joint path length, "") or (None, inf, "<which waypoint is unreachable>")."""
    wp = waypoints(req, params)
    q_pre = kin.ik(wp["pre"], q7_start, params.ik_pos_tol, params.ik_rot_tol)
    if q_pre is None:
        return None, math.inf, "pre-grasp pose unreachable"
    q_down = kin.ik_path(line(wp["pre"], wp["grasp"], params.line_points), q_pre)
    if q_down is None:
        return None, math.inf, "grasp pose unreachable"
    q_up = kin.ik_path(line(wp["grasp"], wp["lift"], params.line_points), q_down[-1])
    if q_up is None:
        return None, math.inf, "lift pose unreachable"
    q_above = kin.ik(wp["above_place"], q_up[-1], params.ik_pos_tol, params.ik_rot_tol)
    if q_above is None:
        return None, math.inf, "pose above the place unreachable"
    q_lower = kin.ik_path(wp["lower"], q_above)
    if q_lower is None:
        return None, math.inf, "place pose unreachable"
    q_leave = q_above
    if not np.allclose(wp["leave"].translation(), wp["above_place"].translation()):
        q_leave = kin.ik(wp["leave"], q_lower[-1], params.ik_pos_tol, params.ik_rot_tol)
        if q_leave is None:
            return None, math.inf, "pose above the place unreachable"
    path = [q_pre, *q_down, *q_up, q_above, *q_lower]
    cost = sum(float(np.sum(np.abs(b - a))) for a, b in zip([q7_start] + path[:-1], path))
    return (q_pre, q_down, q_up, q_above, q_lower, q_leave), cost, ""


def plan_pick(kin: ControllerKinematics, request: PickRequest, q7_start, q7_home,
              params: PickAndPlaceParams):
    """Plans the whole action; returns (Plan, "") or (None, "<which waypoint is unreachable>").

    Both jaw assignments of the grasp (G and G turned by pi about z_G) are tried; the one whose
    joint path is shorter wins. A bag to be laid down (hanging_end) that the arm cannot lay
    down at the place with either is lowered straight down instead."""
    variants = []
    for flip in (False, True):
        req = copy.copy(request)
        if flip:
            req.X_WG = flipped(request.X_WG)
            turn = RotationMatrix.MakeZRotation(math.pi).inverse()
            req.p_GO = turn.multiply(np.asarray(request.p_GO, float))
            req.ends_G = turn.multiply(np.asarray(request.ends_G, float).T).T
        variants.append(req)
    tries = [variants]
    if hanging_end(request, params) is not None:
        straight = [copy.copy(r) for r in variants]
        for r in straight:
            r.ends_G = np.zeros((2, 3))
        tries.append(straight)
    best, why = None, ""
    for reqs in tries:
        best_cost = math.inf
        for req in reqs:
            path, cost, fail = _joint_path(kin, req, q7_start, params)
            if path is None:
                why = fail
            elif cost < best_cost:
                best, best_cost = path, cost
        if best is not None:
            break
    if best is None:
        return None, why
    q_pre, q_down, q_up, q_above, q_lower, q_leave = best
    vl, f, ff = kin.velocity_limits, params.speed_fraction, params.fine_speed_fraction
    plan = Plan(
        approach=timed_path([q7_start, q_pre], vl, f),
        descend=timed_path([q_pre, *q_down], vl, ff),
        lift=timed_path([q_down[-1], *q_up], vl, ff),
        carry=_concat(timed_path([q_up[-1], q_above], vl, params.carry_speed_fraction),
                      timed_path([q_above, *q_lower], vl, ff)),
        retreat=_concat(timed_path([q_lower[-1], q_leave], vl, ff),
                        timed_path([q_leave, q7_home], vl, f)),
        escape=_concat(timed_path([q_down[-1], q_pre], vl, ff),
                       timed_path([q_pre, q7_home], vl, f)),
        q_place=q_lower[-1],
        width=float(request.width),
    )
    return plan, ""


def _concat(a: PiecewisePolynomial, b: PiecewisePolynomial) -> PiecewisePolynomial:
    out = copy.deepcopy(a)
    b = copy.deepcopy(b)
    b.shiftRight(a.end_time() - b.start_time())
    out.ConcatenateInTime(b)
    return out


# --------------------------------------------------------------------------------------------
# The LeafSystem.


@dataclass
class _Machine:
    """The abstract state of PickAndPlace (copied by the simulator: keep it small)."""
    mode: Mode = Mode.IDLE
    # Start time of the current mode.
    t_mode: float = 0.0
    # Trajectory of the current mode (starts at 0) and the jaw opening command.
    traj: Optional[PiecewisePolynomial] = None
    gripper_cmd: float = 0.02
    # Joint positions commanded while IDLE.
    q_hold: Optional[np.ndarray] = None
    plan: Optional[Plan] = None
    status: PickStatus = field(default_factory=PickStatus)

    def __deepcopy__(self, memo):
        """Drake clones abstract state at every update. The trajectories and the plan are
        never changed once made (a new mode gets new ones), so the copy shares them; the
        status, which the updates edit, is copied."""
        out = copy.copy(self)
        out.status = copy.deepcopy(self.status, memo)
        out.q_hold = None if self.q_hold is None else self.q_hold.copy()
        return out


class PickAndPlace(LeafSystem):
    """State machine for one pick and place at a time (see the module docstring).

    Input ports:  "request" (abstract PickRequest; id < 0: none), "iiwa.position_measured" (7),
                  "gripper.state_measured" (2: opening m, opening rate m/s).
    Output ports: "iiwa.position" (7), "gripper.position" (1), "status" (abstract PickStatus).
    A request is accepted only in IDLE; one arriving while busy waits until the arm is home."""

    def __init__(self, kinematics: ControllerKinematics, q7_home, gripper: GripperGeometry,
                 params: PickAndPlaceParams = PickAndPlaceParams()):
        super().__init__()
        self.set_name("pick_and_place")
        check_pick_and_place_params(params)
        self._kin = kinematics
        self._params = params
        self._q_home = np.asarray(q7_home, float)
        # At release the jaws open fully.
        self._release_width = float(gripper.max_opening)
        self._request = self.DeclareAbstractInputPort(
            name="request", model_value=AbstractValue.Make(PickRequest()))
        self._q_measured = self.DeclareVectorInputPort(name="iiwa.position_measured", size=7)
        self._gripper_measured = self.DeclareVectorInputPort(name="gripper.state_measured",
                                                             size=2)
        m0 = _Machine(q_hold=self._q_home.copy(), gripper_cmd=params.idle_width)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(m0))
        state = {self.abstract_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort(name="iiwa.position", size=7, calc=weak(self._calc_q),
                                     prerequisites_of_calc={self.time_ticket()} | state)
        self.DeclareVectorOutputPort(name="gripper.position", size=1, calc=weak(self._calc_gripper),
                                     prerequisites_of_calc=state)
        self.DeclareAbstractOutputPort(name="status",
                                       alloc=lambda: AbstractValue.Make(PickStatus()),
                                       calc=weak(self._calc_status), prerequisites_of_calc=state)
        self.DeclareInitializationUnrestrictedUpdateEvent(update=self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=params.period, offset_sec=0.0,
                                                    update=self._update)

    def _machine(self, context) -> "_Machine":
        return context.get_abstract_state(self._state_index).get_value()

    # -- outputs: read the state only.
    def _calc_q(self, context, output):
        m = self._machine(context)
        if m.traj is None:
            output.SetFromVector(m.q_hold)
            return
        t = min(max(context.get_time() - m.t_mode, 0.0), m.traj.end_time())
        output.SetFromVector(m.traj.value(t).ravel())

    def _calc_gripper(self, context, output):
        output.SetFromVector([self._machine(context).gripper_cmd])

    def _calc_status(self, context, output):
        output.set_value(copy.deepcopy(self._machine(context).status))

    # -- updates.
    def _initialize(self, context, state):
        m = copy.copy(self._machine(context))
        if self._q_measured.HasValue(context):
            m.q_hold = np.array(self._q_measured.Eval(context), float)
        state.get_mutable_abstract_state(self._state_index).set_value(m)

    def _enter(self, m: _Machine, mode: Mode, t: float, traj=None, gripper=None):
        """Leaves the current mode (booking its time) and enters `mode`."""
        st = m.status
        if m.mode != Mode.IDLE:
            st.phases[m.mode.name] = st.phases.get(m.mode.name, 0.0) + (t - m.t_mode)
        m.mode, m.t_mode, m.traj = mode, t, traj
        if gripper is not None:
            m.gripper_cmd = float(gripper)
        st.mode = mode.name

    def _update(self, context, state):
        t = context.get_time()
        old = self._machine(context)
        m = copy.copy(old)
        m.status = copy.deepcopy(old.status)
        p = self._params
        elapsed = t - m.t_mode
        done_moving = m.traj is not None and elapsed >= m.traj.end_time()

        if m.mode == Mode.IDLE:
            req = self._request.Eval(context) if self._request.HasValue(context) else None
            if req is None or req.id < 0 or req.id == m.status.request_id:
                return
            q_now = np.array(self._q_measured.Eval(context), float)
            m.status = PickStatus(request_id=req.id, mode="IDLE", outcome="busy", t_start=t)
            plan, why = plan_pick(self._kin, req, q_now, self._q_home, p)
            if plan is None:
                m.status.outcome, m.status.t_end, m.status.detail = "unreachable", t, why
                m.q_hold = q_now
            else:
                m.plan = plan
                self._enter(m, Mode.APPROACH, t, plan.approach, gripper=plan.width)
        elif m.mode == Mode.APPROACH and done_moving:
            self._enter(m, Mode.DESCEND, t, m.plan.descend)
        elif m.mode == Mode.DESCEND and done_moving:
            self._enter(m, Mode.CLOSE, t, None, gripper=p.squeeze_width)
            m.q_hold = m.plan.descend.value(m.plan.descend.end_time()).ravel()
        elif m.mode == Mode.CLOSE:
            opening, rate = self._gripper_measured.Eval(context)
            if elapsed >= p.close_max_s or (elapsed >= p.close_min_s and abs(rate) < p.close_speed):
                m.status.closed_width = float(opening)
                if opening < p.empty_width:
                    m.status.outcome = "missed"
                    self._enter(m, Mode.RETREAT, t, m.plan.escape, gripper=m.plan.width)
                else:
                    self._enter(m, Mode.LIFT, t, m.plan.lift)
        elif m.mode in (Mode.LIFT, Mode.CARRY):
            opening = float(self._gripper_measured.Eval(context)[0])
            if opening < max(p.empty_width, p.slip_fraction * m.status.closed_width):
                m.status.outcome = "slipped"
                q_now = m.traj.value(min(elapsed, m.traj.end_time())).ravel()
                escape = timed_path([q_now, self._q_home], self._kin.velocity_limits,
                                    p.speed_fraction)
                self._enter(m, Mode.RETREAT, t, escape,
                            gripper=self._release_width)
            elif done_moving:
                if m.mode == Mode.LIFT:
                    self._enter(m, Mode.CARRY, t, m.plan.carry)
                else:
                    self._enter(m, Mode.RELEASE, t, hold(m.plan.q_place, p.release_s),
                                gripper=self._release_width)
        elif m.mode == Mode.RELEASE and done_moving:
            self._enter(m, Mode.RETREAT, t, m.plan.retreat)
        elif m.mode == Mode.RETREAT and done_moving:
            if m.status.outcome == "busy":
                m.status.outcome = "done"
            m.q_hold = m.traj.value(m.traj.end_time()).ravel()
            self._enter(m, Mode.IDLE, t, None, gripper=p.idle_width)
            m.status.t_end = t
            m.plan = None
        else:
            return
        state.get_mutable_abstract_state(self._state_index).set_value(m)
