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

Frames W, G and O: see systems/pick_motion.py. The ports, the request's acceptance and the mode
bookkeeping: systems/action_machine.py.
"""

import enum
from typing import cast

import numpy as np

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems.action_machine import ActionMachine, ActionState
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


class PickAndPlace(ActionMachine):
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
        check_pick_and_place_params(params)
        super().__init__(
            "pick_and_place",
            PickRequest,
            PickStatus,
            Mode,
            q7_home,
            params.idle_width,
            params.period,
        )
        self._kin = kinematics
        self._params = params
        # At release the jaws open fully.
        self._release_width = float(gripper.max_opening)

    def _plan(self, request: PickRequest, q7_now) -> tuple:
        return plan_pick(self._kin, request, q7_now, self._q_home, self._params)

    def _begin(self, m: ActionState, plan: Plan, t: float) -> None:
        m.enter(Mode.APPROACH, t, plan.approach, gripper=plan.width)

    def _step(self, context, m: ActionState, t: float, elapsed: float, done_moving: bool) -> bool:
        p = self._params
        if m.mode == Mode.APPROACH and done_moving:
            m.enter(Mode.DESCEND, t, m.plan.descend)
        elif m.mode == Mode.DESCEND and done_moving:
            m.enter(Mode.CLOSE, t, None, gripper=p.squeeze_width)
            m.q_hold = m.plan.descend.value(m.plan.descend.end_time()).ravel()
        elif m.mode == Mode.CLOSE:
            self._close(context, m, t, elapsed)
        elif m.mode in (Mode.LIFT, Mode.CARRY):
            self._carry(context, m, t, elapsed, done_moving)
        elif m.mode == Mode.RELEASE and done_moving:
            m.enter(Mode.RETREAT, t, m.plan.retreat)
        elif m.mode == Mode.RETREAT and done_moving:
            m.finish(t, gripper=p.idle_width)
        else:
            return False
        return True

    def _close(self, context, m: ActionState, t: float, elapsed: float):
        """CLOSE: once the jaws have stopped (or close_max_s), LIFT, or "missed" and escape when
        they hold nothing."""
        p = self._params
        opening, rate = cast(np.ndarray, self._gripper_measured.Eval(context))
        if elapsed >= p.close_max_s or (elapsed >= p.close_min_s and abs(rate) < p.close_speed):
            m.status.closed_width = float(opening)
            if opening < p.empty_width:
                m.status.outcome = "missed"
                m.enter(Mode.RETREAT, t, m.plan.escape, gripper=m.plan.width)
            else:
                m.enter(Mode.LIFT, t, m.plan.lift)

    def _carry(self, context, m: ActionState, t: float, elapsed: float, done_moving: bool):
        """LIFT and CARRY: "slipped" and straight home when the opening collapses, else the
        next mode at the end of the move (CARRY, then RELEASE with the jaws open)."""
        p = self._params
        opening = float(cast(np.ndarray, self._gripper_measured.Eval(context))[0])
        if opening < max(p.empty_width, p.slip_fraction * m.status.closed_width):
            m.status.outcome = "slipped"
            assert m.traj is not None
            q_now = m.traj.value(min(elapsed, m.traj.end_time())).ravel()
            escape = timed_path([q_now, self._q_home], self._kin.velocity_limits, p.speed_fraction)
            m.enter(Mode.RETREAT, t, escape, gripper=self._release_width)
        elif done_moving:
            if m.mode == Mode.LIFT:
                m.enter(Mode.CARRY, t, m.plan.carry)
            else:
                m.enter(
                    Mode.RELEASE, t, hold(m.plan.q_place, p.release_s), gripper=self._release_width
                )
