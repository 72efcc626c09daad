"""The supervisor: the episode's finite-state machine (a mode Enum in abstract state, advanced
by a periodic unrestricted update)

    SETTLE -> PLAN -> PICK or PUSH -> SETTLE -> PLAN ... -> DONE / FAILED

SETTLE waits for the pile to come to rest; PLAN reads the planner's "decision" (evaluating it
there and only there, so perception and planning cost nothing while the arm moves) and turns it
into a PickRequest (the target to the place, any other bag to the drop bin) or, for a push, a
PushRequest; PICK waits for PickAndPlace's outcome, PUSH for PushAction's. A push counts as one
action like a pick. A push that was blocked or unreachable goes on the exclusions as a grasp does;
one that was done changed the pile, as a successful pick does.

A grasp that was unreachable or failed (missed, slipped) is never the end: it goes on the
"exclusions" output, which the planner reads, and the supervisor asks again (at once after an
unreachable grasp, from a fresh image after a failed one). An object that failed
object_failures times is excluded as a whole until a pick succeeds and the pile has changed.
The episode fails when the planner has nothing left to propose, the action budget is spent, or
the camera shows the target in the drop bin (carried off under another bag).

Ports:
    inputs   "decision"      abstract systems.plan_types.PlanDecision (read in PLAN only)
             "status"        abstract systems.pick_interface.PickStatus
             "push_status"   abstract systems.push_action.PushStatus (optional: without it
                             a push decision ends the episode as a give-up would)
             "target_check"  abstract TargetCheck: is the target at its place, and at rest?
                             The episode wires the simulator's judgement (truth.monitor) here;
                             a robot would wire its own check.
    outputs  "request"            abstract PickRequest (id < 0 before the first)
             "push_request"       abstract PushRequest (id < 0 before the first; ids are
                                  shared with "request", so each is new to its machine)
             "exclusions"         abstract systems.plan_types.Exclusions (for the planner)
             "state"              abstract SupervisorState (mode, decisions, actions, reason)
             "awaiting_decision"  abstract bool: the next update reads "decision" (for
                                  observers that want to see what the decision sees)

Frames: W world; G gripper (models/robot.py); O the picked object's reference point.
"""

import copy
import enum
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from pile_retrieval.models.world import BIN_INNER
from pile_retrieval.systems import checks
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.pick_interface import PickRequest, PickStatus
from pile_retrieval.systems.plan_types import Exclusion, Exclusions, PlanDecision
from pile_retrieval.systems.push_action import PushRequest, PushStatus, broadside_yaw


class EpisodeMode(enum.IntEnum):
    SETTLE = 0
    PLAN = 1
    PICK = 2
    DONE = 3
    FAILED = 4
    PUSH = 5


@dataclass
class SupervisorParams:
    # Update period, s.
    period: float = 0.05
    # Settling of the pile before the first decision, and between actions, s.
    settle_s: float = 1.0
    between_s: float = 0.4
    # Largest number of actions: picks and pushes (each attempt that moved the arm counts).
    max_actions: int = 15
    # Failed picks (missed / slipped) of one object (its decisions' p_WO within
    # same_object_radius) after which it is excluded until a pick succeeds.
    object_failures: int = 2
    same_object_radius: float = 0.03
    # Decisions in a row whose grasp was unreachable (the arm did not move) before giving up.
    max_unreachable: int = 10
    # A pick or a push that has not finished after this long is a failure, s.
    pick_timeout_s: float = 40.0
    # How high above the place (the target) and above the drop bin (any other bag) the jaws
    # open, m: the target is set down, the others fall in over the bin's walls.
    place_release_height: float = 0.01
    drop_release_height: float = 0.10


def check_supervisor_params(p: SupervisorParams) -> None:
    """Raises systems.checks.ConfigError naming the first bad field."""
    checks.at_least(p, ("period",), 0.0, strict=True)
    checks.at_least(
        p,
        ("settle_s", "between_s", "pick_timeout_s", "place_release_height", "drop_release_height"),
        0.0,
    )
    checks.require(p.max_actions >= 1, "max_actions", p.max_actions, "an integer >= 1")
    checks.require(p.object_failures >= 1, "object_failures", p.object_failures, "an integer >= 1")
    checks.require(p.max_unreachable >= 1, "max_unreachable", p.max_unreachable, "an integer >= 1")
    checks.at_least(p, ("same_object_radius",), 0.0)


@dataclass
class TargetCheck:
    """What the supervisor is told about the target."""

    at_place: bool = False
    at_rest: bool = False


@dataclass
class DecisionEntry:
    """A decision the supervisor acted on."""

    t: float
    decision: PlanDecision


@dataclass
class ActionEntry:
    """One action, a pick (PickRequest, PickStatus) or a push (PushRequest, PushStatus): the
    decision it served (1-based index) and how it ended."""

    decision: int
    request: PickRequest | PushRequest
    status: PickStatus | PushStatus

    @property
    def is_push(self) -> bool:
        return isinstance(self.request, PushRequest)

    @property
    def moved(self) -> bool:
        """The arm moved (an unreachable grasp is refused before any motion)."""
        return self.status.outcome != "unreachable"


@dataclass
class SupervisorState:
    """The supervisor's abstract state (copied at every update: it holds no images)."""

    mode: EpisodeMode = EpisodeMode.SETTLE
    t_mode: float = 0.0
    # Length of the current SETTLE, s (the first one is longer).
    settle_s: float = 1.0
    next_id: int = 0
    request: PickRequest | None = None
    push_request: PushRequest | None = None
    decisions: list = field(default_factory=list)  # DecisionEntry, in order
    actions: list = field(default_factory=list)  # ActionEntry, in order
    exclusions: Exclusions = field(default_factory=Exclusions)
    # Where failed picks were aimed since the last success (objects' p_WO, x y).
    failed_at: list = field(default_factory=list)
    unreachable_in_a_row: int = 0
    # The camera saw the target in the drop bin.
    target_carried_off: bool = False
    reason: str = ""

    def __deepcopy__(self, memo):
        """Drake clones abstract state at every update. The history entries are never changed
        once appended, so the copy shares them (new lists, the same entries)."""
        out = copy.copy(self)
        out.decisions, out.actions = list(self.decisions), list(self.actions)
        out.exclusions = self.exclusions.copy()
        out.failed_at = [list(q) for q in self.failed_at]
        return out

    @property
    def finished(self) -> bool:
        return self.mode in (EpisodeMode.DONE, EpisodeMode.FAILED)

    @property
    def n_actions(self) -> int:
        """Attempts (picks and pushes) that moved the arm."""
        return sum(a.moved for a in self.actions)

    @property
    def n_pushes(self) -> int:
        """Pushes that moved the arm."""
        return sum(a.moved and a.is_push for a in self.actions)

    @property
    def decision(self) -> PlanDecision | None:
        return self.decisions[-1].decision if self.decisions else None


def pick_request(d: PlanDecision, place, drop, params: SupervisorParams) -> PickRequest:
    """The PickRequest of a decision: its grasp, and the target to `place`, any other bag to
    `drop`, O (the decision's p_WO, else G) landing there; an object target (the decision
    gives its place_height) goes down to the table at the place's xy, whatever its z."""
    assert d.grasp is not None
    X_WG = d.grasp.X_WG
    p_WO = np.asarray(d.p_WO if d.p_WO is not None else X_WG.translation(), float)
    target = np.asarray(place if d.is_target else drop, float)
    if d.is_target and d.place_height is not None:  # an object: set down on its lowest point
        target = np.array([target[0], target[1], d.place_height])
    h = params.place_release_height if d.is_target else params.drop_release_height
    # A target bag held off its middle is laid down from its far end (a bag dropped in the
    # bin, or an object set down on its lowest point, is not).
    lay = d.is_target and d.place_height is None and d.ends_W is not None
    X_GW = X_WG.inverse()
    return PickRequest(
        id=-1,
        X_WG=X_WG,
        width=d.grasp.width,
        place=target,
        p_GO=np.asarray(X_GW.multiply(p_WO)),  # type: ignore[arg-type]
        release_height=h,
        ends_G=np.asarray(X_GW.multiply(np.asarray(d.ends_W, float).T)).T  # type: ignore[arg-type]
        if lay
        else np.zeros((2, 3)),
        up_G=np.zeros(3) if d.up_W is None else X_WG.rotation().matrix().T @ d.up_W,
        what=d.what,
    )


def push_request(d: PlanDecision, id: int) -> PushRequest:
    """The PushRequest of a push decision, number `id`: the gripper faces the push broadside."""
    p = d.push
    assert p is not None and p.ok and p.p_W_start is not None and p.direction is not None
    return PushRequest(
        id=id,
        p_W_start=np.asarray(p.p_W_start, float),
        direction=np.asarray(p.direction, float),
        distance=float(p.distance),
        standoff=float(p.standoff),
        yaw=broadside_yaw(p.direction),
        what=d.what,
    )


class Supervisor(LeafSystem):
    """The episode's state machine (see the module docstring)."""

    def __init__(self, place, drop, params: SupervisorParams = SupervisorParams()):
        super().__init__()
        self.set_name("supervisor")
        check_supervisor_params(params)
        self._place = np.asarray(place, float)
        self._drop = np.asarray(drop, float)
        self._p = params
        self._decision = self.DeclareAbstractInputPort(
            name="decision", model_value=AbstractValue.Make(PlanDecision())
        )
        self._status = self.DeclareAbstractInputPort(
            name="status", model_value=AbstractValue.Make(PickStatus())
        )
        self._target = self.DeclareAbstractInputPort(
            name="target_check", model_value=AbstractValue.Make(TargetCheck())
        )
        self._push_status = self.DeclareAbstractInputPort(
            name="push_status", model_value=AbstractValue.Make(PushStatus())
        )
        self._state_index = self.DeclareAbstractState(
            AbstractValue.Make(SupervisorState(settle_s=params.settle_s))
        )
        state_ticket = {self.abstract_state_ticket(self._state_index)}
        self.DeclareAbstractOutputPort(
            name="request",
            alloc=lambda: AbstractValue.Make(PickRequest()),
            calc=weak(self._calc_request),
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareAbstractOutputPort(
            name="push_request",
            alloc=lambda: AbstractValue.Make(PushRequest()),
            calc=weak(self._calc_push_request),
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareAbstractOutputPort(
            name="exclusions",
            alloc=lambda: AbstractValue.Make(Exclusions()),
            calc=weak(self._calc_exclusions),
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareAbstractOutputPort(
            name="state",
            alloc=lambda: AbstractValue.Make(SupervisorState()),
            calc=weak(self._calc_state),
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareAbstractOutputPort(
            name="awaiting_decision",
            alloc=lambda: AbstractValue.Make(False),
            calc=weak(self._calc_awaiting),
            prerequisites_of_calc=state_ticket | {self._target.ticket()},
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=params.period, offset_sec=0.0, update=self._update
        )

    @property
    def period(self) -> float:
        """Period of the update, s."""
        return self._p.period

    def _calc_request(self, context, output):
        output.set_value(self._read(context).request or PickRequest())

    def _calc_push_request(self, context, output):
        output.set_value(self._read(context).push_request or PushRequest())

    def _calc_exclusions(self, context, output):
        output.set_value(self._read(context).exclusions)

    def _calc_state(self, context, output):
        output.set_value(self._read(context))

    def _calc_awaiting(self, context, output):
        output.set_value(self._will_decide(context, self._read(context)))

    def _read(self, context) -> SupervisorState:
        return context.get_abstract_state(self._state_index).get_value()

    def _will_decide(self, context, e: SupervisorState) -> bool:
        return (
            e.mode == EpisodeMode.PLAN
            and not cast(TargetCheck, self._target.Eval(context)).at_place
            and e.n_actions < self._p.max_actions
        )

    def _enter(self, e: SupervisorState, mode: EpisodeMode, t: float, settle_s=None) -> None:
        e.mode, e.t_mode = mode, t
        if mode == EpisodeMode.SETTLE:
            e.settle_s = self._p.between_s if settle_s is None else settle_s

    def _update(self, context, state):
        old = self._read(context)
        if old.finished:
            return
        e = copy.copy(old)
        e.decisions, e.actions = list(old.decisions), list(old.actions)
        e.exclusions = old.exclusions.copy()
        e.failed_at = list(old.failed_at)
        t = context.get_time()
        if e.mode == EpisodeMode.SETTLE:
            if t - e.t_mode < e.settle_s:
                return
            self._enter(e, EpisodeMode.PLAN, t)
        elif e.mode == EpisodeMode.PLAN:
            self._plan(context, e, t)
        elif e.mode in (EpisodeMode.PICK, EpisodeMode.PUSH):
            if not self._act(context, e, t):
                return
        state.get_mutable_abstract_state(self._state_index).set_value(e)

    def _in_bin(self, p_W) -> bool:
        return bool(
            abs(p_W[0] - self._drop[0]) <= 0.5 * BIN_INNER[0]
            and abs(p_W[1] - self._drop[1]) <= 0.5 * BIN_INNER[1]
        )

    def _plan(self, context, e: SupervisorState, t: float) -> None:
        target = cast(TargetCheck, self._target.Eval(context))
        if target.at_place and target.at_rest:
            e.reason = "the target rests at its place"
            self._enter(e, EpisodeMode.DONE, t)
        elif target.at_place:
            self._enter(e, EpisodeMode.SETTLE, t)  # still moving: look again shortly
        elif e.n_actions >= self._p.max_actions:
            e.reason = f"max_actions ({self._p.max_actions}) reached"
            self._enter(e, EpisodeMode.FAILED, t)
        else:
            d = cast(PlanDecision, self._decision.Eval(context))
            e.decisions.append(DecisionEntry(t, d))
            if d.target_W is not None and self._in_bin(d.target_W):
                e.target_carried_off = True
                e.reason = "the camera sees the target in the drop bin: it was carried off"
                self._enter(e, EpisodeMode.FAILED, t)
            elif d.is_push and self._push_status.HasValue(context):
                e.next_id += 1
                e.push_request = push_request(d, e.next_id)
                self._enter(e, EpisodeMode.PUSH, t)
            elif not d.ok:
                e.reason = f"planner: {d.reason}"
                self._enter(e, EpisodeMode.FAILED, t)
            else:
                e.next_id += 1
                e.request = pick_request(d, self._place, self._drop, self._p)
                e.request.id = e.next_id
                self._enter(e, EpisodeMode.PICK, t)

    def _act(self, context, e: SupervisorState, t: float) -> bool:
        """PICK or PUSH: books a finished action and moves on; False while it goes on."""
        pushing = e.mode == EpisodeMode.PUSH
        req = e.push_request if pushing else e.request
        st = cast(
            PickStatus | PushStatus, (self._push_status if pushing else self._status).Eval(context)
        )
        assert req is not None
        kind = "push" if pushing else "pick"
        if not (st.request_id == req.id and st.finished):
            if t - e.t_mode <= self._p.pick_timeout_s:
                return False
            e.reason = f"{kind} of {req.what} timed out after {self._p.pick_timeout_s} s"
            self._enter(e, EpisodeMode.FAILED, t)
            return True
        e.actions.append(ActionEntry(len(e.decisions), req, copy.deepcopy(st)))
        if isinstance(req, PushRequest) and isinstance(st, PushStatus):
            self._pushed(e, req, st, t)
        else:
            assert isinstance(st, PickStatus)
            self._picked(e, st, t)
        return True

    def _pushed(self, e: SupervisorState, req: PushRequest, st: PushStatus, t: float) -> None:
        """A push ended: done, the pile changed (as after a pick), but the push is not made
        again until a pick succeeds (Exclusions.pushed); blocked or unreachable, the push is
        excluded (at once after an unreachable one, the arm did not move)."""
        angle = float(np.arctan2(req.direction[1], req.direction[0]))
        if st.outcome == "done":
            pushed = list(e.exclusions.pushed)
            p = e.decision.push if e.decision is not None else None
            if p is not None and p.centroid_W is not None and p.displacement is not None:
                end = np.asarray(p.centroid_W, float) + np.asarray(p.displacement, float)
                pushed.append([float(end[0]), float(end[1]), angle, float(req.distance)])
            self._succeeded(e)
            e.exclusions.pushed = pushed
            self._enter(e, EpisodeMode.SETTLE, t)
            return
        e.exclusions.pushes.append([float(req.p_W_start[0]), float(req.p_W_start[1]), angle])
        if st.outcome == "unreachable":
            self._unreachable(e, req.what, st, t)
        else:
            e.unreachable_in_a_row = 0
            self._enter(e, EpisodeMode.SETTLE, t)

    def _unreachable(self, e: SupervisorState, what: str, st, t: float) -> None:
        """An action the arm could not reach: ask again now, or fail after max_unreachable."""
        e.unreachable_in_a_row += 1
        if e.unreachable_in_a_row >= self._p.max_unreachable:
            e.reason = (
                f"{e.unreachable_in_a_row} unreachable actions in a row (last: {what}, {st.detail})"
            )
            self._enter(e, EpisodeMode.FAILED, t)
        else:
            self._enter(e, EpisodeMode.PLAN, t)  # the arm did not move: ask again now

    def _picked(self, e: SupervisorState, st: PickStatus, t: float) -> None:
        """A pick ended (see the module docstring)."""
        assert e.request is not None
        if st.outcome == "done":
            self._succeeded(e)
            self._enter(e, EpisodeMode.SETTLE, t)
        elif st.outcome == "unreachable":
            self._exclude(e, st.outcome)
            self._unreachable(e, e.request.what, st, t)
        else:
            self._exclude(e, st.outcome)
            self._enter(e, EpisodeMode.SETTLE, t)

    def _exclude(self, e: SupervisorState, why: str) -> None:
        """Excludes the request's grasp, and its object after object_failures failed picks."""
        assert e.request is not None
        X_WG = e.request.X_WG
        y_G = X_WG.rotation().matrix()[:, 1]
        p = X_WG.translation()
        e.exclusions.grasps.append(
            Exclusion(float(p[0]), float(p[1]), float(np.arctan2(y_G[1], y_G[0]) % np.pi), why)
        )
        if why == "unreachable":
            return
        e.unreachable_in_a_row = 0
        p_WO = X_WG.multiply(e.request.p_GO)[:2]  # type: ignore[arg-type]
        e.failed_at.append([float(p_WO[0]), float(p_WO[1])])
        near = [
            q
            for q in e.failed_at
            if np.hypot(q[0] - p_WO[0], q[1] - p_WO[1]) <= self._p.same_object_radius
        ]
        if len(near) >= self._p.object_failures:
            e.exclusions.objects.append([float(p_WO[0]), float(p_WO[1])])

    @staticmethod
    def _succeeded(e: SupervisorState) -> None:
        """A pick succeeded, so the pile changed: failed grasps and objects may be tried
        again; grasps the arm could not reach stay excluded."""
        e.unreachable_in_a_row = 0
        e.failed_at = []
        e.exclusions = Exclusions(
            [x for x in e.exclusions.grasps if x.reason == "unreachable"], [], []
        )
