"""PickAndPlace: grasp geometry, IK on the controller plant, trajectories, and the LeafSystem
with fixed inputs."""

import copy
import math

import numpy as np
import pytest
from pydrake.all import AbstractValue, AngleAxis, RigidTransform, RotationMatrix

from pile_retrieval.models import robot
from pile_retrieval.systems.action_machine import ActionState, copy_status
from pile_retrieval.systems.grasping import X_WG_top_down
from pile_retrieval.systems.pick_and_place import Mode, PickAndPlace
from pile_retrieval.systems.pick_interface import PickAndPlaceParams, PickRequest, PickStatus
from pile_retrieval.systems.pick_motion import (
    flipped,
    lay_path,
    line,
    place_pose,
    plan_pick,
    tilt_to_vertical,
    timed_path,
    waypoints,
)

PLACE = np.array([0.30, -0.45, 0.05])


def top_down_grasp(p_WO, yaw, support_z=0.0, d_tip=robot.GRIPPER.tip_offset, tip_clearance=0.01):
    """G over p_WO closing at `yaw`, approaching down, the fingertips tip_clearance above the
    support."""
    return X_WG_top_down(p_WO[0], p_WO[1], support_z + tip_clearance + d_tip, yaw)


def angle_between(R_a: RotationMatrix, R_b: RotationMatrix) -> float:
    return R_a.InvertAndCompose(R_b).ToAngleAxis().angle()


def test_top_down_grasp_frame_and_its_flip():
    X = top_down_grasp(
        [0.6, 0.1, 0.02], math.radians(30), support_z=0.0, d_tip=0.04, tip_clearance=0.01
    )
    R = X.rotation().matrix()
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)  # approach down
    np.testing.assert_allclose(R[:, 1], [math.cos(math.pi / 6), 0.5, 0], atol=1e-12)  # closing
    np.testing.assert_allclose(X.translation(), [0.6, 0.1, 0.05], atol=1e-12)  # tips 1 cm up
    # The flipped grasp swaps the jaws: same approach, opposite closing direction.
    Rf = flipped(X).rotation().matrix()
    np.testing.assert_allclose(Rf[:, 2], R[:, 2], atol=1e-12)
    np.testing.assert_allclose(Rf[:, 1], -R[:, 1], atol=1e-12)


def test_waypoints_and_place_pose():
    X = top_down_grasp([0.6, 0.0, 0.02], 0.0, 0.0, 0.04)
    p = PickAndPlaceParams(approach_height=0.14, lift_height=0.2)
    req = PickRequest(id=1, X_WG=X, width=0.1, place=PLACE, p_GO=np.array([0, 0, 0.01]))
    wp = waypoints(req, p)
    np.testing.assert_allclose(wp["pre"].translation(), [0.6, 0, 0.19], atol=1e-12)
    np.testing.assert_allclose(wp["lift"].translation(), [0.6, 0, 0.25], atol=1e-12)
    # O (1 cm beyond G along z_G, i.e. below G) lands at the place.
    X_place = wp["place"]
    np.testing.assert_allclose(X_place.multiply(req.p_GO), PLACE, atol=1e-12)
    # Turned about z_W by the change in azimuth, still top-down.
    np.testing.assert_allclose(X_place.rotation().matrix()[:, 2], [0, 0, -1], atol=1e-12)
    dyaw = math.atan2(PLACE[1], PLACE[0])
    assert (
        angle_between(X_place.rotation(), RotationMatrix.MakeZRotation(dyaw).multiply(X.rotation()))
        < 1e-9
    )
    assert wp["above_place"].translation()[2] == pytest.approx(wp["lift"].translation()[2])
    pts = line(wp["pre"], wp["grasp"], 3)
    assert len(pts) == 4
    np.testing.assert_allclose(pts[-1].translation(), X.translation())
    np.testing.assert_allclose(pts[1].translation(), [0.6, 0, 0.12], atol=1e-12)
    # place_pose with a release height lifts G only.
    X_r = place_pose(X, PLACE, np.zeros(3), release_height=0.1)
    np.testing.assert_allclose(X_r.translation(), PLACE + [0, 0, 0.1], atol=1e-12)


@pytest.mark.parametrize(
    "u", [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [-0.67, 0.3, 0.68], [0.2, -0.1, -0.97], [0, 0, -1]]
)
def test_tilt_to_vertical_turns_a_direction_up_about_a_horizontal_axis(u):
    u = np.asarray(u, float)
    R = tilt_to_vertical(u)
    np.testing.assert_allclose(R.multiply(u / np.linalg.norm(u)), [0, 0, 1], atol=1e-12)
    axis = R.ToAngleAxis().axis()
    assert R.ToAngleAxis().angle() < 1e-12 or abs(axis[2]) < 1e-12
    # The smallest such rotation: its angle is the angle between u and z_W.
    angle = math.acos(np.clip(u[2] / np.linalg.norm(u), -1, 1))
    assert R.ToAngleAxis().angle() == pytest.approx(angle, abs=1e-9)


def test_an_object_held_leaning_is_set_down_upright():
    """A mug leaning 47 deg, held from the side: with its upright axis given, G is tilted at
    the place so that the axis stands vertical, and O still lands at the place."""
    R_WO = RotationMatrix(AngleAxis(math.radians(47), [0.3, 0.9, 0.0] / np.linalg.norm([0.3, 0.9])))
    X = top_down_grasp([0.6, 0.1, 0.05], 0.4)
    up_G = X.rotation().inverse().multiply(R_WO.col(2))
    p_GO = np.array([0.0, 0.03, 0.05])
    X_as_held = place_pose(X, PLACE, p_GO)
    X_up = place_pose(X, PLACE, p_GO, up_G=up_G)
    np.testing.assert_allclose(X_up.rotation().multiply(up_G), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(X_up.multiply(p_GO), PLACE, atol=1e-12)
    assert X_as_held.rotation().multiply(up_G)[2] == pytest.approx(math.cos(math.radians(47)))
    # An object already upright is set down as held.
    up = X.rotation().inverse().multiply([0.0, 0.0, 1.0])
    assert (
        angle_between(place_pose(X, PLACE, p_GO, up_G=up).rotation(), X_as_held.rotation()) < 1e-9
    )
    # The request's field reaches the waypoints.
    req = PickRequest(id=1, X_WG=X, width=0.05, place=PLACE, p_GO=p_GO, up_G=up_G)
    assert (
        angle_between(waypoints(req, PickAndPlaceParams())["place"].rotation(), X_up.rotation())
        < 1e-9
    )


def test_a_side_grasp_backs_out_along_its_approach_and_a_top_down_one_rises():
    p = PickAndPlaceParams(approach_height=0.14)
    top = PickRequest(id=1, X_WG=top_down_grasp([0.6, 0.0, 0.02], 0.0), place=PLACE)
    wp = waypoints(top, p)
    np.testing.assert_allclose(wp["back"].translation(), wp["place"].translation())
    # A grasp approaching 60 deg from straight down: back 0.14 m against its approach first.
    R = RotationMatrix.MakeXRotation(math.radians(60)).multiply(top.X_WG.rotation())
    side = PickRequest(id=1, X_WG=RigidTransform(R, [0.6, 0.0, 0.06]), place=PLACE)
    wp = waypoints(side, p)
    z_G = wp["place"].rotation().matrix()[:, 2]
    np.testing.assert_allclose(
        wp["back"].translation(), wp["place"].translation() - 0.14 * z_G, atol=1e-12
    )
    np.testing.assert_allclose(wp["leave"].translation()[:2], wp["back"].translation()[:2])
    assert wp["leave"].translation()[2] >= wp["back"].translation()[2]


def _off_middle_request(offset):
    """A 0.15 m bag along x_W centred at (0.60, 0), its mid-plane 0.02 m up, grasped across its
    width `offset` towards +x of its middle, G 0.03 m above the mid-plane."""
    X = X_WG_top_down(0.60 + offset, 0.0, 0.05, math.pi / 2)
    ends_W = np.array([[0.525, 0.0, 0.02], [0.675, 0.0, 0.02]])  # far end first
    X_GW = X.inverse()
    return PickRequest(
        id=1,
        X_WG=X,
        width=0.1,
        place=PLACE,
        p_GO=X_GW.multiply(np.array([0.60, 0.0, 0.02])),
        ends_G=X_GW.multiply(ends_W.T).T,
    )


def test_a_bag_held_off_its_middle_is_laid_down_from_its_far_end():
    p = PickAndPlaceParams(lay_min_offset=0.02, lay_press=0.02, lay_points=6)
    req = _off_middle_request(0.045)  # far end 0.12 m from G, near end 0.03 m
    wp = waypoints(req, p)
    X_place = wp["place"]
    np.testing.assert_allclose(X_place.multiply(req.p_GO), PLACE, atol=1e-12)  # O lands at place
    # Where the far end lies once the bag is down, F, and the direction from it to G.
    f = X_place.multiply(req.ends_G[0])[:2]
    g = X_place.translation()
    assert np.linalg.norm(g[:2] - f) == pytest.approx(0.12)
    # The lowering starts above F, high enough for the hanging bag to clear the table, then
    # lowers its end (0.12 + 0.03 below G) 0.02 m into the table over F ...
    above, first = wp["above_place"].translation(), wp["lower"][p.line_points].translation()
    np.testing.assert_allclose(above[:2], f, atol=1e-12)
    assert above[2] - (0.12 + 0.03) > 0.05
    np.testing.assert_allclose(first, [*f, 0.12 + 0.03 - 0.02], atol=1e-12)
    # ... and swings down to the place along the bag, every pose top-down as at the place.
    lay = wp["lower"][p.line_points :]
    assert len(lay) == p.lay_points + 2
    np.testing.assert_allclose(lay[-1].translation(), g, atol=1e-12)
    z = [X.translation()[2] for X in lay]
    along = [(X.translation()[:2] - f) @ (g[:2] - f) / 0.12 for X in lay]
    assert np.all(np.diff(z) < 0) and np.all(np.diff(along) > 0)
    assert all(angle_between(X.rotation(), X_place.rotation()) < 1e-12 for X in lay)
    # The retreat leaves straight up from the place.
    np.testing.assert_allclose(wp["leave"].translation()[:2], g[:2], atol=1e-12)
    np.testing.assert_allclose(
        lay_path(X_place, req.ends_G[0][:2], 0.03, 6, 0.02)[0].translation(), first, atol=1e-12
    )


def test_a_bag_held_near_its_middle_is_lowered_straight_down():
    p = PickAndPlaceParams(lay_min_offset=0.02)
    for req in (
        _off_middle_request(0.015),  # 1.5 cm off: both halves hang
        PickRequest(id=1, X_WG=_off_middle_request(0.045).X_WG, width=0.1, place=PLACE),
    ):
        wp = waypoints(req, p)
        assert len(wp["lower"]) == p.line_points + 1
        np.testing.assert_allclose(
            wp["above_place"].translation()[:2], wp["place"].translation()[:2], atol=1e-12
        )
        np.testing.assert_allclose(wp["leave"].translation(), wp["above_place"].translation())


def test_plan_pick_lays_down_a_bag_held_off_its_middle(kin):
    req = _off_middle_request(0.045)
    p = PickAndPlaceParams()
    plan, why = plan_pick(kin, req, robot.IIWA_HOME_Q, robot.IIWA_HOME_Q, p)
    assert plan is not None, why
    # Either jaw assignment: G ends 0.045 m from the place (O lands there) ...
    g = kin.fk(plan.q_place).translation()
    assert np.linalg.norm(g[:2] - PLACE[:2]) == pytest.approx(0.045, abs=1e-3)
    # ... after coming down over the far end's place, 0.12 m from G's, beyond the place.
    t = plan.carry.end_time()
    path = [kin.fk(plan.carry.value(t * k / 100).ravel()).translation() for k in range(101)]
    low = [x for x in path if x[2] < 0.14]
    assert max(np.linalg.norm(x[:2] - g[:2]) for x in low) > 0.1


def test_a_bag_that_cannot_be_laid_down_there_is_lowered_straight_down(kin):
    # A place at the edge of the arm's reach with the bag's far end pointing outwards: the
    # lay path would start 0.075 m beyond the place, over 0.9 m from the base.
    X = X_WG_top_down(0.555, 0.0, 0.05, math.pi / 2)
    X_GW = X.inverse()
    place = np.array([0.83, 0.0, 0.02])
    req = PickRequest(
        id=1,
        X_WG=X,
        width=0.1,
        place=place,
        p_GO=X_GW.multiply(np.array([0.6, 0.0, 0.02])),
        release_height=0.01,
        ends_G=X_GW.multiply(np.array([[0.675, 0.0, 0.02], [0.525, 0.0, 0.02]]).T).T,
    )
    p = PickAndPlaceParams()
    assert (
        kin.ik(waypoints(req, p)["above_place"], robot.IIWA_HOME_Q, p.ik_pos_tol, p.ik_rot_tol)
        is None
    )
    plan, why = plan_pick(kin, req, robot.IIWA_HOME_Q, robot.IIWA_HOME_Q, p)
    assert plan is not None, why
    g = kin.fk(plan.q_place).translation()
    t = plan.carry.end_time()
    low = [kin.fk(plan.carry.value(t * k / 50).ravel()).translation() for k in range(51)]
    assert max(np.linalg.norm(x[:2] - g[:2]) for x in low if x[2] < 0.14) < 0.01


@pytest.mark.parametrize(
    "xy,yaw_deg",
    [((0.6, 0.0), 0.0), ((0.45, 0.2), 60.0), ((0.78, -0.22), -30.0), ((0.30, 0.45), 90.0)],
)
def test_ik_matches_pose(kin, xy, yaw_deg):
    X = top_down_grasp([xy[0], xy[1], 0.02], math.radians(yaw_deg), 0.0, robot.GRIPPER.tip_offset)
    q = kin.ik(X, robot.IIWA_HOME_Q)
    assert q is not None
    assert np.all(q >= kin.q_lower - 1e-9) and np.all(q <= kin.q_upper + 1e-9)
    X_fk = kin.fk(q)
    assert np.linalg.norm(X_fk.translation() - X.translation()) < 1e-3
    assert angle_between(X_fk.rotation(), X.rotation()) < math.radians(1.0)


def test_unreachable(kin):
    far = top_down_grasp([1.6, 0.0, 0.02], 0.0, 0.0, robot.GRIPPER.tip_offset)
    assert kin.ik(far, robot.IIWA_HOME_Q) is None
    req = PickRequest(id=3, X_WG=far, width=0.1, place=PLACE)
    plan, why = plan_pick(kin, req, robot.IIWA_HOME_Q, robot.IIWA_HOME_Q, PickAndPlaceParams())
    assert plan is None and "unreachable" in why


def test_timed_path_respects_velocity_limits(kin):
    q0 = np.zeros(7)
    q1 = np.array([1.0, -0.5, 0.3, -1.2, 0.2, 0.9, -1.5])
    f = 0.5
    traj = timed_path([q0, 0.5 * (q0 + q1), q1], kin.velocity_limits, f)
    np.testing.assert_allclose(traj.value(0).ravel(), q0)
    np.testing.assert_allclose(traj.value(traj.end_time()).ravel(), q1)
    qd = traj.derivative(1)
    ts = np.linspace(0, traj.end_time(), 400)
    speed = np.array([np.abs(qd.value(t).ravel()) / kin.velocity_limits for t in ts])
    assert speed.max() <= f * 1.01
    assert speed.max() > 0.5 * f  # not needlessly slow
    np.testing.assert_allclose(qd.value(0).ravel(), 0, atol=1e-9)
    np.testing.assert_allclose(qd.value(traj.end_time()).ravel(), 0, atol=1e-9)


def test_plan_pick_ends_at_waypoints(kin):
    X = top_down_grasp([0.6, 0.05, 0.02], 0.3, 0.0, robot.GRIPPER.tip_offset)
    req = PickRequest(id=1, X_WG=X, width=0.1, place=PLACE)
    p = PickAndPlaceParams()
    plan, why = plan_pick(kin, req, robot.IIWA_HOME_Q, robot.IIWA_HOME_Q, p)
    assert plan is not None, why
    X_grasp = kin.fk(plan.descend.value(plan.descend.end_time()).ravel())
    assert np.linalg.norm(X_grasp.translation() - X.translation()) < 1e-3
    # Either jaw assignment is fine: the approach axis and the closing line must match.
    R_a, R_b = X_grasp.rotation().matrix(), X.rotation().matrix()
    assert abs(R_a[:, 1] @ R_b[:, 1]) > math.cos(math.radians(1.0))
    assert R_a[:, 2] @ R_b[:, 2] > math.cos(math.radians(1.0))
    X_place = kin.fk(plan.q_place)
    np.testing.assert_allclose(X_place.translation(), PLACE, atol=1e-3)
    # The approach starts where the arm is, the retreat ends at home.
    np.testing.assert_allclose(plan.approach.value(0).ravel(), robot.IIWA_HOME_Q, atol=1e-9)
    np.testing.assert_allclose(
        plan.retreat.value(plan.retreat.end_time()).ravel(), robot.IIWA_HOME_Q, atol=1e-9
    )


def _system(kin, opening=0.02):
    from pydrake.systems.analysis import Simulator

    sys = PickAndPlace(kin, robot.IIWA_HOME_Q, robot.GRIPPER)
    ctx = sys.CreateDefaultContext()
    sys.GetInputPort("iiwa.position_measured").FixValue(ctx, robot.IIWA_HOME_Q)
    grip = sys.GetInputPort("gripper.state_measured").FixValue(ctx, [opening, 0.0])
    req = sys.GetInputPort("request").FixValue(ctx, AbstractValue.Make(PickRequest()))
    sim = Simulator(sys, ctx)
    sim.Initialize()
    return sys, ctx, sim, req, grip


def test_system_idle_holds_home(kin):
    sys, ctx, sim, _, _ = _system(kin)
    sim.AdvanceTo(0.1)
    st = sys.GetOutputPort("status").Eval(ctx)
    assert isinstance(st, PickStatus) and st.mode == "IDLE" and st.outcome == "idle"
    np.testing.assert_allclose(sys.GetOutputPort("iiwa.position").Eval(ctx), robot.IIWA_HOME_Q)
    assert sys.GetOutputPort("gripper.position").Eval(ctx)[0] == pytest.approx(
        PickAndPlaceParams().idle_width
    )


def test_system_request_runs_phases_and_detects_a_miss(kin):
    sys, ctx, sim, req_value, grip = _system(kin)
    X = top_down_grasp([0.6, 0.0, 0.02], 0.0, 0.0, robot.GRIPPER.tip_offset)
    req_value.GetMutableData().set_value(PickRequest(id=7, X_WG=X, width=0.09, place=PLACE))
    sim.AdvanceTo(0.05)
    st = sys.GetOutputPort("status").Eval(ctx)
    assert st.request_id == 7 and st.outcome == "busy" and st.mode == "APPROACH"
    assert sys.GetOutputPort("gripper.position").Eval(ctx)[0] == pytest.approx(0.09)
    # The arm command moves away from home along the approach.
    sim.AdvanceTo(1.0)
    q_cmd = sys.GetOutputPort("iiwa.position").Eval(ctx)
    assert np.linalg.norm(q_cmd - robot.IIWA_HOME_Q) > 0.05
    # Run until the jaws close; the measured opening stays ~0: nothing between them -> missed.
    sys.GetInputPort("gripper.state_measured").FixValue(ctx, [0.0, 0.0])
    for _ in range(200):
        sim.AdvanceTo(ctx.get_time() + 0.1)
        st = sys.GetOutputPort("status").Eval(ctx)
        if st.mode in ("LIFT", "RETREAT") or st.finished:
            break
    assert st.mode == "RETREAT" and st.outcome == "missed"
    assert {"APPROACH", "DESCEND", "CLOSE"} <= set(st.phases)
    # Back home and idle; the status reports the miss.
    sim.AdvanceTo(ctx.get_time() + 8.0)
    st = sys.GetOutputPort("status").Eval(ctx)
    assert st.mode == "IDLE" and st.outcome == "missed" and st.t_end > st.t_start
    np.testing.assert_allclose(
        sys.GetOutputPort("iiwa.position").Eval(ctx), robot.IIWA_HOME_Q, atol=1e-6
    )
    # The same id again is not a new request.
    sim.AdvanceTo(ctx.get_time() + 0.2)
    assert sys.GetOutputPort("status").Eval(ctx).mode == "IDLE"


def test_system_full_action_with_object_held(kin):
    sys, ctx, sim, req_value, grip = _system(kin, opening=0.06)
    X = top_down_grasp([0.6, 0.0, 0.02], 0.0, 0.0, robot.GRIPPER.tip_offset)
    req_value.GetMutableData().set_value(PickRequest(id=1, X_WG=X, width=0.09, place=PLACE))
    seen = []
    for _ in range(300):
        sim.AdvanceTo(ctx.get_time() + 0.1)
        st = sys.GetOutputPort("status").Eval(ctx)
        if not seen or seen[-1] != st.mode:
            seen.append(st.mode)
        if st.finished:
            break
    assert st.outcome == "done"
    assert seen == ["APPROACH", "DESCEND", "CLOSE", "LIFT", "CARRY", "RELEASE", "RETREAT", "IDLE"]
    assert st.closed_width == pytest.approx(0.06)


def test_system_unreachable_does_not_move(kin):
    sys, ctx, sim, req_value, _ = _system(kin)
    far = top_down_grasp([1.6, 0.0, 0.02], 0.0, 0.0, robot.GRIPPER.tip_offset)
    req_value.GetMutableData().set_value(PickRequest(id=2, X_WG=far, width=0.09, place=PLACE))
    sim.AdvanceTo(0.2)
    st = sys.GetOutputPort("status").Eval(ctx)
    assert st.outcome == "unreachable" and st.mode == "IDLE" and st.request_id == 2
    np.testing.assert_allclose(sys.GetOutputPort("iiwa.position").Eval(ctx), robot.IIWA_HOME_Q)


def test_system_detects_a_slip(kin):
    sys, ctx, sim, req_value, _ = _system(kin, opening=0.06)
    X = top_down_grasp([0.6, 0.0, 0.02], 0.0, 0.0, robot.GRIPPER.tip_offset)
    req_value.GetMutableData().set_value(PickRequest(id=4, X_WG=X, width=0.09, place=PLACE))
    for _ in range(200):
        sim.AdvanceTo(ctx.get_time() + 0.05)
        if sys.GetOutputPort("status").Eval(ctx).mode == "LIFT":
            break
    sim.AdvanceTo(ctx.get_time() + 0.2)
    assert sys.GetOutputPort("status").Eval(ctx).mode == "LIFT"
    # The object slides out: the jaws close on nothing while lifting.
    sys.GetInputPort("gripper.state_measured").FixValue(ctx, [0.001, -0.05])
    sim.AdvanceTo(ctx.get_time() + 0.05)
    st = sys.GetOutputPort("status").Eval(ctx)
    assert st.mode == "RETREAT" and st.outcome == "slipped"
    sim.AdvanceTo(ctx.get_time() + 8.0)
    st = sys.GetOutputPort("status").Eval(ctx)
    assert st.mode == "IDLE" and st.outcome == "slipped" and st.finished
    np.testing.assert_allclose(
        sys.GetOutputPort("iiwa.position").Eval(ctx), robot.IIWA_HOME_Q, atol=1e-6
    )


def test_a_status_copy_is_equal_and_independent_of_its_original():
    st = PickStatus(request_id=3, mode="LIFT", outcome="busy", phases={"APPROACH": 1.5})
    m = ActionState(mode=Mode.LIFT, status=st, q_hold=np.zeros(7))
    for copied in (copy_status(st), copy.deepcopy(m).status):
        assert copied == st and copied is not st
        copied.phases["LIFT"] = 0.5
        copied.outcome = "done"
        assert st.phases == {"APPROACH": 1.5} and st.outcome == "busy"
