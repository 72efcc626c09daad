"""The physical push: the closed gripper goes down beside a bag, moves along a direction in the
table plane at the bag's mid-height, and retreats; the PushAction LeafSystem carries it out.

A push request (PushRequest) names the start point of the fingertips, the unit direction, the
distance the bag is to move and the gap to its edge at the start (the gripper travels both),
and the gripper's yaw (broadside_yaw: the closed fingers' broad side faces the push). PushAction
plans the whole motion when the request arrives (push_waypoints, then inverse kinematics per
waypoint on the controller plant, systems/pick_motion.py), then runs it as a state machine

    IDLE -> APPROACH -> DESCEND -> PUSH -> RETREAT -> IDLE

with the jaws held closed, and reports the outcome from the robot's own sensors (no ground
truth): "unreachable" when a waypoint has no IK solution (the arm then does not move),
"blocked" when, going down or pushing, the gripper measured by the arm's joint sensors falls
behind the commanded one by more than PushParams.lag_tol (or, pushing, the closed jaws are
forced open by more than PushParams.jaw_tol), else "done". The ports, the request's acceptance
and the mode bookkeeping: systems/action_machine.py.

Frames: W world (z up, table top z = 0); G gripper frame (pad centre, +z_G approach, +y_G
closing axis), see systems/pick_motion.py. The closed fingers stack along y_G: their broad
side (the pads' width, x_G) faces a push along +-y_G.
"""

import enum
import math
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from pydrake.all import PiecewisePolynomial, RigidTransform

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems import checks
from pile_retrieval.systems.action_machine import ActionMachine, ActionState
from pile_retrieval.systems.grasping import X_WG_top_down
from pile_retrieval.systems.pick_motion import (
    ControllerKinematics,
    concat,
    flipped,
    line,
    path_length,
    timed_path,
    translated,
)

# --------------------------------------------------------------------------------------------
# Data exchanged with the supervisor, and the parameters.


@dataclass
class PushRequest:
    """One push. A new `id` means a new request; id < 0: no request (the "request" port always
    holds a PushRequest: Drake abstract values cannot be None)."""

    # Request number; PushAction starts a new push when it sees an id it has not served.
    id: int = -1
    # Where the centre of the closed fingertips goes down, in W: beside the bag, at its
    # mid-height, m (3,).
    p_W_start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # Unit direction of the push in W's xy, (2,).
    direction: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0]))
    # How far the bag is to move, m.
    distance: float = 0.0
    # Gap between the closed fingers and the bag's edge at the start, m: the gripper travels
    # distance + standoff.
    standoff: float = 0.0
    # Yaw of G about z_W (G's closing axis y_G at this angle from x_W), rad: broadside_yaw.
    yaw: float = 0.0
    # Free text for logs: what is pushed (bag or region name).
    what: str = ""


@dataclass
class PushStatus:
    """What PushAction reports on its "status" port."""

    # Id of the request being served or last served (-1: none yet).
    request_id: int = -1
    # Current mode name (Mode.name).
    mode: str = "IDLE"
    # "idle" (nothing served yet), "busy", "done", "unreachable" or "blocked".
    outcome: str = "idle"
    # Simulated time at which the request was accepted and at which it finished, s.
    t_start: float = float("nan")
    t_end: float = float("nan")
    # Seconds spent in each mode of this push, by mode name.
    phases: dict = field(default_factory=dict)
    # The measured gripper's travel along the direction from the start, at the end of PUSH or
    # when blocked, m (nan before).
    travel: float = float("nan")
    # Largest distance between the measured and the commanded G going down and pushing, m.
    max_lag: float = 0.0
    # Human-readable detail (which waypoint was unreachable, where it was blocked, ...).
    detail: str = ""

    @property
    def finished(self) -> bool:
        return self.outcome in ("done", "unreachable", "blocked")


@dataclass
class PushParams:
    # Period of the state machine's update, s.
    period: float = 0.01
    # Height of the poses above the push's start and end (where it comes down and leaves)
    # over the push height, m.
    approach_height: float = 0.10
    # Fraction of the iiwa velocity limits used by the free moves (to above the start, home).
    speed_fraction: float = 1.0
    # The same for the straight moves down to the start and up from the end.
    fine_speed_fraction: float = 0.35
    # The gripper's speed along the push at most, m/s (the joint speeds also stay within
    # fine_speed_fraction).
    push_speed: float = 0.05
    # Number of intermediate IK points of the straight moves down and up, and of the push.
    line_points: int = 3
    push_points: int = 5
    # Jaw opening commanded throughout, m (0: closed).
    closed_width: float = 0.0
    # Going down or pushing, the measured G this far from the commanded G: blocked, m.
    lag_tol: float = 0.015
    # ... or, pushing, the measured jaw opening this far above closed_width: blocked, m.
    jaw_tol: float = 0.01
    # IK tolerances: position (m) and orientation (rad).
    ik_pos_tol: float = 2e-4
    ik_rot_tol: float = math.radians(0.2)


def check_push_params(p: PushParams) -> None:
    """Raises systems.checks.ConfigError naming the first bad field."""
    checks.at_least(
        p,
        (
            "period",
            "speed_fraction",
            "fine_speed_fraction",
            "push_speed",
            "lag_tol",
            "jaw_tol",
            "ik_pos_tol",
            "ik_rot_tol",
        ),
        0.0,
        strict=True,
    )
    checks.at_least(p, ("approach_height", "closed_width"), 0.0)
    for name in ("speed_fraction", "fine_speed_fraction"):
        checks.in_range(p, name, 0.0, 1.0)
    for name in ("line_points", "push_points"):
        n = getattr(p, name)
        checks.require(isinstance(n, int) and n >= 0, name, n, "an integer >= 0")


# --------------------------------------------------------------------------------------------
# Pure motion.


def broadside_yaw(direction) -> float:
    """The yaw of G (PushRequest.yaw) whose closing axis y_G lies along `direction` (W's xy):
    the closed fingers then face the push with the pads' width."""
    return math.atan2(float(direction[1]), float(direction[0]))


def push_waypoints(request: PushRequest, tip_offset: float, params: PushParams) -> dict:
    """The gripper poses of one push, by name, in motion order: above_start, start (the
    fingertips' centre at p_W_start; tip_offset: how far the fingertips lie beyond G along
    z_G, GripperGeometry.tip_offset), end (distance + standoff along the direction) and
    above_end, all top-down at the request's yaw."""
    p_WG = np.asarray(request.p_W_start, float) + [0.0, 0.0, tip_offset]
    X_start = X_WG_top_down(float(p_WG[0]), float(p_WG[1]), float(p_WG[2]), request.yaw)
    d = np.asarray(request.direction, float)
    travel = float(request.distance) + float(request.standoff)
    X_end = translated(X_start, [travel * d[0], travel * d[1], 0.0])
    up = [0.0, 0.0, params.approach_height]
    return {
        "above_start": translated(X_start, up),
        "start": X_start,
        "end": X_end,
        "above_end": translated(X_end, up),
    }


@dataclass
class PushPlan:
    """Joint trajectories of one push (each starts at its phase's t = 0)."""

    approach: PiecewisePolynomial
    descend: PiecewisePolynomial
    push: PiecewisePolynomial
    # Up from the end, then home.
    retreat: PiecewisePolynomial
    # G at the start of the push, and the push's unit direction in W (3,).
    X_WG_start: RigidTransform
    direction_W: np.ndarray


def _push_joint_path(kin: ControllerKinematics, wp: dict, q7_start, params: PushParams) -> tuple:
    """IK of the waypoints: ((q_above, q_down, q_push, q_up), joint path length, "") or
    (None, inf, "<which waypoint is unreachable>")."""
    q_above = kin.ik(wp["above_start"], q7_start, params.ik_pos_tol, params.ik_rot_tol)
    if q_above is None:
        return None, math.inf, "pose above the push start unreachable"
    q_down = kin.ik_path(line(wp["above_start"], wp["start"], params.line_points), q_above)
    if q_down is None:
        return None, math.inf, "push start unreachable"
    q_push = kin.ik_path(line(wp["start"], wp["end"], params.push_points), q_down[-1])
    if q_push is None:
        return None, math.inf, "push end unreachable"
    q_up = kin.ik_path(line(wp["end"], wp["above_end"], params.line_points), q_push[-1])
    if q_up is None:
        return None, math.inf, "pose above the push end unreachable"
    cost = path_length([q7_start, q_above, *q_down, *q_push, *q_up])
    return (q_above, q_down, q_push, q_up), cost, ""


def plan_push_motion(
    kin: ControllerKinematics,
    request: PushRequest,
    q7_start,
    q7_home,
    tip_offset: float,
    params: PushParams,
):
    """Plans the whole push; returns (PushPlan, "") or (None, "<which waypoint is
    unreachable>"). Both yaws that face the push broadside (the request's and the one turned
    by pi about z_G) are tried; the shorter joint path wins."""
    wp = push_waypoints(request, tip_offset, params)
    best, best_cost, why, best_wp = None, math.inf, "", wp
    for variant in (wp, {k: flipped(X) for k, X in wp.items()}):
        path, cost, fail = _push_joint_path(kin, variant, q7_start, params)
        if path is None:
            why = fail
        elif cost < best_cost:
            best, best_cost, best_wp = path, cost, variant
    if best is None:
        return None, why
    q_above, q_down, q_push, q_up = best
    vl, f, ff = kin.velocity_limits, params.speed_fraction, params.fine_speed_fraction
    travel = float(request.distance) + float(request.standoff)
    segment_s = travel / (params.push_points + 1) / params.push_speed
    d = np.asarray(request.direction, float)
    plan = PushPlan(
        approach=timed_path([q7_start, q_above], vl, f),
        descend=timed_path([q_above, *q_down], vl, ff),
        push=timed_path([q_down[-1], *q_push], vl, ff, min_segment_s=max(0.15, segment_s)),
        retreat=concat(
            timed_path([q_push[-1], *q_up], vl, ff), timed_path([q_up[-1], q7_home], vl, f)
        ),
        X_WG_start=best_wp["start"],
        direction_W=np.array([d[0], d[1], 0.0]),
    )
    return plan, ""


def escape_path(
    kin: ControllerKinematics, q7_now, q7_home, params: PushParams
) -> PiecewisePolynomial:
    """From q7_now straight up by approach_height, then home (straight home when the pose
    above has no IK solution)."""
    vl, f, ff = kin.velocity_limits, params.speed_fraction, params.fine_speed_fraction
    X_up = translated(kin.fk(q7_now), [0.0, 0.0, params.approach_height])
    q_up = kin.ik(X_up, q7_now, params.ik_pos_tol, params.ik_rot_tol)
    if q_up is None:
        return timed_path([q7_now, q7_home], vl, f)
    return concat(timed_path([q7_now, q_up], vl, ff), timed_path([q_up, q7_home], vl, f))


# --------------------------------------------------------------------------------------------
# The LeafSystem.


class Mode(enum.IntEnum):
    IDLE = 0
    APPROACH = 1
    DESCEND = 2
    PUSH = 3
    RETREAT = 4


class PushAction(ActionMachine):
    """State machine for one push at a time (see the module docstring), with the ports of
    ActionMachine: a PushRequest in, a PushStatus out, the jaw command PushParams.closed_width
    throughout."""

    def __init__(
        self,
        kinematics: ControllerKinematics,
        q7_home,
        gripper: GripperGeometry,
        params: PushParams = PushParams(),
    ):
        check_push_params(params)
        super().__init__(
            "push_action",
            PushRequest,
            PushStatus,
            Mode,
            q7_home,
            params.closed_width,
            params.period,
        )
        self._kin = kinematics
        self._params = params
        self._tip_offset = float(gripper.tip_offset)

    def _plan(self, request: PushRequest, q7_now) -> tuple:
        return plan_push_motion(
            self._kin, request, q7_now, self._q_home, self._tip_offset, self._params
        )

    def _begin(self, m: ActionState, plan: PushPlan, t: float) -> None:
        m.enter(Mode.APPROACH, t, plan.approach)

    def _step(self, context, m: ActionState, t: float, elapsed: float, done_moving: bool) -> bool:
        if m.mode == Mode.APPROACH and done_moving:
            m.enter(Mode.DESCEND, t, m.plan.descend)
        elif m.mode in (Mode.DESCEND, Mode.PUSH):
            self._follow(context, m, t, done_moving)
        elif m.mode == Mode.RETREAT and done_moving:
            m.finish(t)
        else:
            return False
        return True

    def _follow(self, context, m: ActionState, t: float, done_moving: bool):
        """DESCEND and PUSH: "blocked" and away up and home when the measured gripper lags the
        commanded one (or, pushing, the jaws are forced open), else the next mode at the end of
        the move (PUSH, then RETREAT with the travel measured)."""
        p = self._params
        q_now = np.array(self._q_measured.Eval(context), float)
        X_now = self._kin.fk(q_now)
        p_cmd = self._kin.fk(m.commanded(t)).translation()
        lag = float(np.linalg.norm(p_cmd - X_now.translation()))
        m.status.max_lag = max(m.status.max_lag, lag)
        opening = float(cast(np.ndarray, self._gripper_measured.Eval(context))[0])
        forced_open = m.mode == Mode.PUSH and opening > p.closed_width + p.jaw_tol
        if lag > p.lag_tol or forced_open:
            st = m.status
            st.outcome = "blocked"
            st.travel = _travel(m.plan, X_now)
            what = f"jaws forced open to {opening:.3f} m" if forced_open else f"lag {lag:.3f} m"
            st.detail = f"blocked in {m.mode.name}: {what}"
            m.enter(Mode.RETREAT, t, escape_path(self._kin, q_now, self._q_home, p))
        elif done_moving and m.mode == Mode.DESCEND:
            m.enter(Mode.PUSH, t, m.plan.push)
        elif done_moving:
            m.status.travel = _travel(m.plan, X_now)
            m.enter(Mode.RETREAT, t, m.plan.retreat)


def _travel(plan: PushPlan, X_WG: RigidTransform) -> float:
    """How far G at X_WG lies from the push's start along its direction, m."""
    return float((X_WG.translation() - plan.X_WG_start.translation()) @ plan.direction_W)
