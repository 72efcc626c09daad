"""PushAction: the push's waypoints with known answers, its parameter checks, and the LeafSystem
wired to the station: a push moves a lumped bag by the planned distance, an unreachable start
is refused before any motion."""

import math

import numpy as np
import pytest
from pydrake.all import AbstractValue, DiagramBuilder, Simulator

from pile_retrieval.diagrams.scenario_loader import load_scenario_text
from pile_retrieval.diagrams.station import MakeStation
from pile_retrieval.models import robot
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.pick_motion import iiwa_gripper_kinematics
from pile_retrieval.systems.push_action import (
    PushAction,
    PushParams,
    PushRequest,
    PushStatus,
    broadside_yaw,
    check_push_params,
    plan_push_motion,
    push_waypoints,
)
from pile_retrieval.truth.bag_state import bag_states, layouts_of

# One bag lying along x_W at (0.6, 0), 8.5 cm wide: its side facing -y_W at y = -0.0425.
ONE_BAG = """
name: one_bag
target: red
bags:
  - {name: red, color: [0.8, 0.1, 0.1],
     size: [0.14, 0.085, 0.04], mass: 0.12, xyz: [0.6, 0.0, 0.021], rpy_deg: [0, 0, 0]}
planner: {name: scripted}
station: {render: false}
"""
TIP = robot.GRIPPER.tip_offset


def _side_push(distance=0.05, standoff=0.01, request_id=1) -> PushRequest:
    """A push of ONE_BAG along +y_W from its side: the closed fingers (2 x 1.2 cm deep along
    the push) `standoff` from its edge, the fingertips at its mid-height."""
    y0 = -0.0425 - standoff - robot.GRIPPER.finger_thickness
    d = np.array([0.0, 1.0])
    return PushRequest(
        id=request_id,
        p_W_start=np.array([0.6, y0, 0.02]),
        direction=d,
        distance=distance,
        standoff=standoff,
        yaw=broadside_yaw(d),
        what="red",
    )


def test_push_waypoints_known_answers():
    p = PushParams(approach_height=0.1)
    req = PushRequest(
        id=1,
        p_W_start=np.array([0.6, -0.1, 0.02]),
        direction=np.array([0.6, 0.8]),
        distance=0.05,
        standoff=0.01,
        yaw=broadside_yaw([0.6, 0.8]),
    )
    wp = push_waypoints(req, 0.04, p)
    assert list(wp) == ["above_start", "start", "end", "above_end"]
    np.testing.assert_allclose(wp["start"].translation(), [0.6, -0.1, 0.06], atol=1e-12)
    np.testing.assert_allclose(wp["above_start"].translation(), [0.6, -0.1, 0.16], atol=1e-12)
    np.testing.assert_allclose(wp["end"].translation(), [0.636, -0.052, 0.06], atol=1e-12)
    np.testing.assert_allclose(wp["above_end"].translation(), [0.636, -0.052, 0.16], atol=1e-12)
    for X in wp.values():
        R = X.rotation().matrix()
        np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)  # top-down
        np.testing.assert_allclose(R[:, 1], [0.6, 0.8, 0], atol=1e-12)  # closing axis: the push
    assert broadside_yaw([0.0, -1.0]) == pytest.approx(-math.pi / 2)


def test_push_params_are_checked():
    check_push_params(PushParams())
    for change, name in [
        (dict(push_speed=0.0), "push_speed"),
        (dict(lag_tol=-1.0), "lag_tol"),
        (dict(fine_speed_fraction=1.5), "fine_speed_fraction"),
        (dict(push_points=-1), "push_points"),
        (dict(approach_height=float("nan")), "approach_height"),
    ]:
        with pytest.raises(ConfigError, match=f"field '{name}' "):
            check_push_params(PushParams(**change))


def test_plan_push_motion_follows_the_waypoints(kin):
    req = _side_push()
    p = PushParams()
    plan, why = plan_push_motion(kin, req, robot.IIWA_HOME_Q, robot.IIWA_HOME_Q, TIP, p)
    assert plan is not None, why
    wp = push_waypoints(req, TIP, p)
    x = lambda traj, s: kin.fk(traj.value(s * traj.end_time()).ravel()).translation()  # noqa: E731
    np.testing.assert_allclose(x(plan.descend, 1.0), wp["start"].translation(), atol=1e-3)
    np.testing.assert_allclose(x(plan.push, 1.0), wp["end"].translation(), atol=1e-3)
    # The push goes straight along +y at the push height, no faster than push_speed.
    path = np.array([x(plan.push, k / 40) for k in range(41)])
    np.testing.assert_allclose(path[:, [0, 2]], [[0.6, 0.02 + TIP]] * 41, atol=2e-3)
    assert 0.06 / plan.push.end_time() <= p.push_speed
    np.testing.assert_allclose(
        plan.retreat.value(plan.retreat.end_time()).ravel(), robot.IIWA_HOME_Q, atol=1e-9
    )


def _push_diagram(text: str = ONE_BAG):
    """The station of `text` (ONE_BAG) with PushAction driving its arm and gripper; the
    request is the diagram's input port "request"."""
    h = MakeStation(load_scenario_text(text, "one_bag.yaml"))
    builder = DiagramBuilder()
    station = builder.AddSystem(h.diagram)
    kin = iiwa_gripper_kinematics(h.controller_plant)
    push = builder.AddSystem(PushAction(kin, robot.IIWA_HOME_Q, h.config.gripper))
    for port in ("iiwa.position_measured", "gripper.state_measured"):
        builder.Connect(station.GetOutputPort(port), push.GetInputPort(port))
    for port in ("iiwa.position", "gripper.position"):
        builder.Connect(push.GetOutputPort(port), station.GetInputPort(port))
    builder.ExportInput(push.GetInputPort("request"), "request")
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    request = diagram.GetInputPort("request").FixValue(ctx, AbstractValue.Make(PushRequest()))
    sim.Initialize()
    return h, station, push, sim, request


def _bag_centre(h, station, sim) -> np.ndarray:
    """The bag's true centre from the plant's body poses (the test's ground truth)."""
    sctx = station.GetMyContextFromRoot(sim.get_context())
    poses = station.GetOutputPort("body_poses").Eval(sctx)
    return bag_states(layouts_of(h), poses)["red"].p_WO


def _status(push, sim) -> PushStatus:
    return push.GetOutputPort("status").Eval(push.GetMyContextFromRoot(sim.get_context()))


@pytest.mark.slow
def test_a_push_moves_the_bag_by_the_planned_distance():
    h, station, push, sim, request = _push_diagram()
    sim.AdvanceTo(1.0)  # the bag settles, the jaws close
    before = _bag_centre(h, station, sim)
    req = _side_push(distance=0.05)
    request.GetMutableData().set_value(req)
    seen = []
    for _ in range(400):
        sim.AdvanceTo(sim.get_context().get_time() + 0.05)
        st = _status(push, sim)
        if not seen or seen[-1] != st.mode:
            seen.append(st.mode)
        if st.finished:
            break
    sim.AdvanceTo(sim.get_context().get_time() + 0.5)  # settle
    moved = _bag_centre(h, station, sim) - before
    assert st.outcome == "done", st.detail
    assert seen == ["APPROACH", "DESCEND", "PUSH", "RETREAT", "IDLE"]
    assert st.travel == pytest.approx(0.06, abs=0.005)
    assert st.max_lag < PushParams().lag_tol
    assert moved[1] == pytest.approx(req.distance, abs=0.02)
    assert abs(moved[0]) < 0.02


# ONE_BAG flush against a wall along the pile area's side (y = 0.25): its long side at
# y = 0.2505, the wall's face at y = 0.251.
WALL_BAG = ONE_BAG.replace("xyz: [0.6, 0.0, 0.021]", "xyz: [0.6, 0.208, 0.021]").replace(
    "planner:",
    "walls:\n  - {size: [0.40, 0.02, 0.08], xyz: [0.6, 0.261, 0.04], rpy_deg: [0, 0, 0]}\nplanner:",
)


@pytest.mark.slow
def test_an_end_push_slides_a_bag_off_a_wall():
    # The end push of push planning (PushConfig.skew_deg 25): from the middle of the bag's -x
    # end, along +x turned 25 degrees away from the wall, 8 cm. No gripper fits between the
    # bag and the wall, so no other push takes it off.
    h, station, push, sim, request = _push_diagram(WALL_BAG)
    sim.AdvanceTo(1.0)
    before = _bag_centre(h, station, sim)
    t = math.radians(25.0)
    d = np.array([math.cos(t), -math.sin(t)])
    standoff = 0.01 + 0.5 * (robot.GRIPPER.pad_width + 0.01) * math.tan(t)
    end = before[:2] - [0.07, 0.0]
    p = end - (standoff + robot.GRIPPER.finger_thickness) * d
    req = PushRequest(
        id=1,
        p_W_start=np.array([p[0], p[1], 0.02]),
        direction=d,
        distance=0.08,
        standoff=standoff,
        yaw=broadside_yaw(d),
        what="red",
    )
    request.GetMutableData().set_value(req)
    for _ in range(400):
        sim.AdvanceTo(sim.get_context().get_time() + 0.05)
        st = _status(push, sim)
        if st.finished:
            break
    sim.AdvanceTo(sim.get_context().get_time() + 0.5)
    moved = _bag_centre(h, station, sim) - before
    assert st.outcome == "done", st.detail
    assert moved[1] < -0.01  # off the wall
    assert np.hypot(*(moved[:2] - 0.08 * d)) < 0.02  # where planned, within 2 cm


def test_an_unreachable_start_is_refused_before_any_motion():
    h, station, push, sim, request = _push_diagram()
    far = robot.TOP_DOWN_REACH[1] + 0.45
    request.GetMutableData().set_value(
        PushRequest(
            id=2,
            p_W_start=np.array([far, 0.0, 0.02]),
            direction=np.array([1.0, 0.0]),
            distance=0.05,
            standoff=0.01,
        )
    )
    sim.AdvanceTo(0.05)
    st = _status(push, sim)
    assert st.outcome == "unreachable" and st.mode == "IDLE" and st.request_id == 2
    assert st.finished and "unreachable" in st.detail
    sctx = push.GetMyContextFromRoot(sim.get_context())
    np.testing.assert_allclose(push.GetOutputPort("iiwa.position").Eval(sctx), robot.IIWA_HOME_Q)
    q = station.GetOutputPort("iiwa.position_measured").Eval(
        station.GetMyContextFromRoot(sim.get_context())
    )
    np.testing.assert_allclose(q, robot.IIWA_HOME_Q, atol=1e-3)


def _lone_system(kin, q_measured, opening=0.0):
    """PushAction alone, its measured inputs fixed: (system, context, simulator, request)."""
    sys = PushAction(kin, robot.IIWA_HOME_Q, robot.GRIPPER)
    ctx = sys.CreateDefaultContext()
    sys.GetInputPort("iiwa.position_measured").FixValue(ctx, q_measured)
    sys.GetInputPort("gripper.state_measured").FixValue(ctx, [opening, 0.0])
    req = sys.GetInputPort("request").FixValue(ctx, AbstractValue.Make(PushRequest()))
    sim = Simulator(sys, ctx)
    sim.Initialize()
    return sys, ctx, sim, req


def _run_until_retreat(sys, ctx, sim, follow: bool) -> PushStatus:
    """Runs until RETREAT (at most 10 s); with `follow` the measured arm is the command."""
    for _ in range(1000):
        sim.AdvanceTo(ctx.get_time() + 0.01)
        if follow:
            q = sys.GetOutputPort("iiwa.position").Eval(ctx).copy()
            sys.GetInputPort("iiwa.position_measured").FixValue(ctx, q)
        st = sys.GetOutputPort("status").Eval(ctx)
        if st.mode == "RETREAT":
            return st
    raise AssertionError("no RETREAT")


def test_an_arm_that_does_not_follow_is_blocked_going_down(kin):
    # The measured arm stays at home: going down it lags the command by far more than lag_tol.
    sys, ctx, sim, req = _lone_system(kin, robot.IIWA_HOME_Q)
    req.GetMutableData().set_value(_side_push(request_id=5))
    st = _run_until_retreat(sys, ctx, sim, follow=False)
    assert st.outcome == "blocked" and "DESCEND" in st.detail and "PUSH" not in st.phases
    assert st.max_lag > PushParams().lag_tol
    assert sys.GetOutputPort("gripper.position").Eval(ctx)[0] == 0.0  # held closed
    sim.AdvanceTo(ctx.get_time() + 10.0)
    st = sys.GetOutputPort("status").Eval(ctx)
    assert st.mode == "IDLE" and st.finished and st.outcome == "blocked"
    np.testing.assert_allclose(
        sys.GetOutputPort("iiwa.position").Eval(ctx), robot.IIWA_HOME_Q, atol=1e-6
    )


def test_jaws_forced_open_while_pushing_are_blocked(kin):
    sys, ctx, sim, req = _lone_system(kin, robot.IIWA_HOME_Q, opening=0.03)
    req.GetMutableData().set_value(_side_push(request_id=6))
    st = _run_until_retreat(sys, ctx, sim, follow=True)
    assert st.outcome == "blocked" and "PUSH" in st.detail and "jaws" in st.detail
    assert st.max_lag < PushParams().lag_tol and abs(st.travel) < 0.005
