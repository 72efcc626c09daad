"""Physical pick and place with the iiwa14 and the parallel-jaw gripper: the PickAndPlace
LeafSystem.

A pick request (systems/pick_interface.py) names a grasp pose X_WG, the jaw opening before
closing and a place position. `PickAndPlace` plans the whole motion when the request arrives
(systems/pick_motion.py: inverse kinematics per waypoint, seeded from the previous solution, on
an internal controller plant of the iiwa and the gripper without bags), then runs it as a state
machine

    IDLE -> APPROACH -> DESCEND -> CLOSE -> LIFT -> CARRY -> RELEASE -> RETREAT -> IDLE

and reports the outcome from the robot's own sensors (no ground truth): "missed" when the jaws
close on nothing, "slipped" when the opening collapses while the object is carried,
"unreachable" when a waypoint has no IK solution (the arm then does not move), else "done".
Grasping is physical: the object is held only by the friction of the squeezing fingers.

Frames W, G and O: see systems/pick_motion.py.
"""

import copy
import enum
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from pydrake.all import AbstractValue, LeafSystem, PiecewisePolynomial

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.pick_interface import (
    PickAndPlaceParams,
    PickRequest,
    PickStatus,
    check_pick_and_place_params,
)
from pile_retrieval.systems.pick_motion import (
    ControllerKinematics,
    Plan,
    hold,
    plan_pick,
    timed_path,
)


class Mode(enum.IntEnum):
    IDLE = 0
    APPROACH = 1
    DESCEND = 2
    CLOSE = 3
    LIFT = 4
    CARRY = 5
    RELEASE = 6
    RETREAT = 7


# --------------------------------------------------------------------------------------------
# The LeafSystem.


@dataclass
class _Machine:
    """The abstract state of PickAndPlace (copied by the simulator: keep it small)."""

    mode: Mode = Mode.IDLE
    # Start time of the current mode.
    t_mode: float = 0.0
    # Trajectory of the current mode (starts at 0) and the jaw opening command.
    traj: PiecewisePolynomial | None = None
    gripper_cmd: float = 0.02
    # Joint positions commanded while IDLE.
    q_hold: np.ndarray | None = None
    plan: Plan | None = None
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

    def __init__(
        self,
        kinematics: ControllerKinematics,
        q7_home,
        gripper: GripperGeometry,
        params: PickAndPlaceParams = PickAndPlaceParams(),
    ):
        super().__init__()
        self.set_name("pick_and_place")
        check_pick_and_place_params(params)
        self._kin = kinematics
        self._params = params
        self._q_home = np.asarray(q7_home, float)
        # At release the jaws open fully.
        self._release_width = float(gripper.max_opening)
        self._request = self.DeclareAbstractInputPort(
            name="request", model_value=AbstractValue.Make(PickRequest())
        )
        self._q_measured = self.DeclareVectorInputPort(name="iiwa.position_measured", size=7)
        self._gripper_measured = self.DeclareVectorInputPort(name="gripper.state_measured", size=2)
        m0 = _Machine(q_hold=self._q_home.copy(), gripper_cmd=params.idle_width)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(m0))
        state = {self.abstract_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort(
            name="iiwa.position",
            size=7,
            calc=weak(self._calc_q),
            prerequisites_of_calc={self.time_ticket()} | state,
        )
        self.DeclareVectorOutputPort(
            name="gripper.position",
            size=1,
            calc=weak(self._calc_gripper),
            prerequisites_of_calc=state,
        )
        self.DeclareAbstractOutputPort(
            name="status",
            alloc=lambda: AbstractValue.Make(PickStatus()),
            calc=weak(self._calc_status),
            prerequisites_of_calc=state,
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(update=self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=params.period, offset_sec=0.0, update=self._update
        )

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
            if not self._accept(context, m, t):
                return
        elif m.mode == Mode.APPROACH and done_moving:
            assert m.plan is not None
            self._enter(m, Mode.DESCEND, t, m.plan.descend)
        elif m.mode == Mode.DESCEND and done_moving:
            assert m.plan is not None
            self._enter(m, Mode.CLOSE, t, None, gripper=p.squeeze_width)
            m.q_hold = m.plan.descend.value(m.plan.descend.end_time()).ravel()
        elif m.mode == Mode.CLOSE:
            self._close(context, m, t, elapsed)
        elif m.mode in (Mode.LIFT, Mode.CARRY):
            self._carry(context, m, t, elapsed, done_moving)
        elif m.mode == Mode.RELEASE and done_moving:
            assert m.plan is not None
            self._enter(m, Mode.RETREAT, t, m.plan.retreat)
        elif m.mode == Mode.RETREAT and done_moving:
            self._finish(m, t)
        else:
            return
        state.get_mutable_abstract_state(self._state_index).set_value(m)

    def _accept(self, context, m: _Machine, t: float) -> bool:
        """IDLE: takes a request not served yet and plans it (APPROACH, or "unreachable" with
        the arm held where it is). False when there is none."""
        req = (
            cast(PickRequest, self._request.Eval(context))
            if self._request.HasValue(context)
            else None
        )
        if req is None or req.id < 0 or req.id == m.status.request_id:
            return False
        q_now = np.array(self._q_measured.Eval(context), float)
        m.status = PickStatus(request_id=req.id, mode="IDLE", outcome="busy", t_start=t)
        plan, why = plan_pick(self._kin, req, q_now, self._q_home, self._params)
        if plan is None:
            m.status.outcome, m.status.t_end, m.status.detail = "unreachable", t, why
            m.q_hold = q_now
        else:
            m.plan = plan
            self._enter(m, Mode.APPROACH, t, plan.approach, gripper=plan.width)
        return True

    def _close(self, context, m: _Machine, t: float, elapsed: float):
        """CLOSE: once the jaws have stopped (or close_max_s), LIFT, or "missed" and escape when
        they hold nothing."""
        p = self._params
        assert m.plan is not None
        opening, rate = cast(np.ndarray, self._gripper_measured.Eval(context))
        if elapsed >= p.close_max_s or (elapsed >= p.close_min_s and abs(rate) < p.close_speed):
            m.status.closed_width = float(opening)
            if opening < p.empty_width:
                m.status.outcome = "missed"
                self._enter(m, Mode.RETREAT, t, m.plan.escape, gripper=m.plan.width)
            else:
                self._enter(m, Mode.LIFT, t, m.plan.lift)

    def _carry(self, context, m: _Machine, t: float, elapsed: float, done_moving: bool):
        """LIFT and CARRY: "slipped" and straight home when the opening collapses, else the
        next mode at the end of the move (CARRY, then RELEASE with the jaws open)."""
        p = self._params
        opening = float(cast(np.ndarray, self._gripper_measured.Eval(context))[0])
        if opening < max(p.empty_width, p.slip_fraction * m.status.closed_width):
            m.status.outcome = "slipped"
            assert m.traj is not None
            q_now = m.traj.value(min(elapsed, m.traj.end_time())).ravel()
            escape = timed_path([q_now, self._q_home], self._kin.velocity_limits, p.speed_fraction)
            self._enter(m, Mode.RETREAT, t, escape, gripper=self._release_width)
        elif done_moving:
            assert m.plan is not None
            if m.mode == Mode.LIFT:
                self._enter(m, Mode.CARRY, t, m.plan.carry)
            else:
                self._enter(
                    m,
                    Mode.RELEASE,
                    t,
                    hold(m.plan.q_place, p.release_s),
                    gripper=self._release_width,
                )

    def _finish(self, m: _Machine, t: float):
        """End of RETREAT: the outcome ("done" unless it failed), back to IDLE at home."""
        if m.status.outcome == "busy":
            m.status.outcome = "done"
        assert m.traj is not None
        m.q_hold = m.traj.value(m.traj.end_time()).ravel()
        self._enter(m, Mode.IDLE, t, None, gripper=self._params.idle_width)
        m.status.t_end = t
        m.plan = None
