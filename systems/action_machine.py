"""An arm action run as a state machine of modes, each playing one joint trajectory: the abstract
state (ActionState) and the LeafSystem base (ActionMachine) that PickAndPlace and PushAction
share.

An ActionMachine takes a request on its "request" port when idle (a new request id), plans it
(`_plan`, from the measured joint positions), reports "unreachable" with the arm held where it
is when the plan fails, else enters the first mode (`_begin`); the periodic update then hands the
current mode to `_step`. Its outputs only read the state: the joint positions of the current
mode's trajectory at its elapsed time (or the held ones), the jaw opening command, the status.

A subclass's mode Enum has IDLE = 0; its status dataclass has the fields request_id, mode,
outcome, t_start, t_end, phases and detail, and a `finished` property.
"""

import copy
import enum
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydrake.all import AbstractValue, LeafSystem, PiecewisePolynomial

from pile_retrieval.systems.lifetime import weak


def copy_status(status):
    """A copy of an action's status (module docstring) that an update may edit: its fields are
    immutable values but `phases`, a dict, which is copied too. It stands for copy.deepcopy,
    which costs many times more on a dataclass, and the simulator copies the status at every
    plant step."""
    out = copy.copy(status)
    out.phases = dict(status.phases)
    return out


@dataclass
class ActionState:
    """The abstract state of an ActionMachine (copied by the simulator: keep it small)."""

    # Current mode (the subclass's Enum; IDLE = 0) and its start time, s.
    mode: enum.IntEnum
    # The status reported on the "status" port.
    status: Any
    t_mode: float = 0.0
    # Trajectory of the current mode (starts at 0); None: the arm holds q_hold.
    traj: PiecewisePolynomial | None = None
    # Jaw opening command, m.
    gripper_cmd: float = 0.02
    # Joint positions commanded while no trajectory plays.
    q_hold: np.ndarray | None = None
    # The plan of the request being served (None when idle).
    plan: Any = None

    def __deepcopy__(self, memo):
        """Drake clones abstract state at every update. The trajectories and the plan are
        never changed once made (a new mode gets new ones), so the copy shares them; the
        status, which the updates edit, is copied."""
        out = copy.copy(self)
        out.status = copy_status(self.status)
        out.q_hold = None if self.q_hold is None else self.q_hold.copy()
        return out

    def commanded(self, t: float) -> np.ndarray:
        """The joint positions commanded at time t."""
        if self.traj is None:
            assert self.q_hold is not None
            return self.q_hold
        return self.traj.value(min(max(t - self.t_mode, 0.0), self.traj.end_time())).ravel()

    def enter(self, mode: enum.IntEnum, t: float, traj=None, gripper=None) -> None:
        """Leaves the current mode (booking its time) and enters `mode`."""
        st = self.status
        if self.mode != 0:
            st.phases[self.mode.name] = st.phases.get(self.mode.name, 0.0) + (t - self.t_mode)
        self.mode, self.t_mode, self.traj = mode, t, traj
        if gripper is not None:
            self.gripper_cmd = float(gripper)
        st.mode = mode.name

    def finish(self, t: float, gripper=None) -> None:
        """End of the last mode: the outcome ("done" unless it failed), back to IDLE where the
        trajectory ends."""
        if self.status.outcome == "busy":
            self.status.outcome = "done"
        assert self.traj is not None
        self.q_hold = self.traj.value(self.traj.end_time()).ravel()
        self.enter(type(self.mode)(0), t, None, gripper=gripper)
        self.status.t_end = t
        self.plan = None


class ActionMachine(LeafSystem):
    """The base of an arm action's LeafSystem (see the module docstring).

    Input ports:  "request" (abstract request_type; id < 0: none), "iiwa.position_measured"
                  (7), "gripper.state_measured" (2: opening m, opening rate m/s).
    Output ports: "iiwa.position" (7), "gripper.position" (1), "status" (abstract status_type).
    A request is accepted only in IDLE; one arriving while busy waits until the arm is home.

    Subclasses implement `_plan(request, q7_now) -> (plan, "") or (None, why)`,
    `_begin(m, plan, t)` (enter the first mode) and `_step(context, m, t, elapsed,
    done_moving) -> bool` (False: nothing changed)."""

    def __init__(
        self, name: str, request_type, status_type, mode_type, q7_home, gripper_cmd, period
    ):
        super().__init__()
        self.set_name(name)
        self._status_type = status_type
        self._q_home = np.asarray(q7_home, float)
        self._request = self.DeclareAbstractInputPort(
            name="request", model_value=AbstractValue.Make(request_type())
        )
        self._q_measured = self.DeclareVectorInputPort(name="iiwa.position_measured", size=7)
        self._gripper_measured = self.DeclareVectorInputPort(name="gripper.state_measured", size=2)
        m0 = ActionState(
            mode=mode_type(0),
            status=status_type(),
            q_hold=self._q_home.copy(),
            gripper_cmd=float(gripper_cmd),
        )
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
            alloc=lambda: AbstractValue.Make(status_type()),
            calc=weak(self._calc_status),
            prerequisites_of_calc=state,
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(update=self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            period_sec=period, offset_sec=0.0, update=self._update
        )

    def _machine(self, context) -> ActionState:
        return context.get_abstract_state(self._state_index).get_value()

    # -- outputs: read the state only.
    def _calc_q(self, context, output):
        output.SetFromVector(self._machine(context).commanded(context.get_time()))

    def _calc_gripper(self, context, output):
        output.SetFromVector([self._machine(context).gripper_cmd])

    def _calc_status(self, context, output):
        output.set_value(copy_status(self._machine(context).status))

    # -- updates.
    def _initialize(self, context, state):
        m = copy.copy(self._machine(context))
        if self._q_measured.HasValue(context):
            m.q_hold = np.array(self._q_measured.Eval(context), float)
        state.get_mutable_abstract_state(self._state_index).set_value(m)

    def _update(self, context, state):
        t = context.get_time()
        old = self._machine(context)
        m = copy.copy(old)
        m.status = copy_status(old.status)
        elapsed = t - m.t_mode
        done_moving = m.traj is not None and elapsed >= m.traj.end_time()
        changed = (
            self._accept(context, m, t)
            if m.mode == 0
            else self._step(context, m, t, elapsed, done_moving)
        )
        if changed:
            state.get_mutable_abstract_state(self._state_index).set_value(m)

    def _accept(self, context, m: ActionState, t: float) -> bool:
        """IDLE: takes a request not served yet and plans it (`_begin`, or "unreachable" with
        the arm held where it is). False when there is none."""
        req: Any = self._request.Eval(context) if self._request.HasValue(context) else None
        if req is None or req.id < 0 or req.id == m.status.request_id:
            return False
        q_now = np.array(self._q_measured.Eval(context), float)
        m.status = self._status_type(request_id=req.id, mode="IDLE", outcome="busy", t_start=t)
        plan, why = self._plan(req, q_now)
        if plan is None:
            m.status.outcome, m.status.t_end, m.status.detail = "unreachable", t, why
            m.q_hold = q_now
        else:
            m.plan = plan
            self._begin(m, plan, t)
        return True

    def _plan(self, request, q7_now) -> tuple:
        raise NotImplementedError

    def _begin(self, m: ActionState, plan, t: float) -> None:
        raise NotImplementedError

    def _step(self, context, m: ActionState, t: float, elapsed: float, done_moving: bool) -> bool:
        raise NotImplementedError
