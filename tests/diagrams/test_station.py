"""The station: it builds, its exported ports are wired, the arm and gripper follow commands,
bags settle (lumped and FEM), every shipped scenario settles at rest inside the pile area, and a
bag pinched by the gripper can be lifted."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from pile_retrieval.diagrams.scenario import SCENARIO_DIR, BagSpec
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.diagrams.station import (
    STATION_INPUTS,
    STATION_OUTPUTS,
    MakeStation,
    StationConfig,
    check_station_config,
    settle,
)
from pile_retrieval.models import robot
from pile_retrieval.models.bags import LumpedBagParams
from pile_retrieval.models.world import BAG_LABEL_BASE, ROBOT_LABEL, in_pile_area
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.geometry2d import convex_polygons_overlap, rectangle_corners
from pile_retrieval.truth.bag_state import station_bag_states

SHIPPED = sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _scenario(name="single_visible", render=True, **changes):
    s = load_scenario(SCENARIO_DIR / f"{name}.yaml")
    s = dataclasses.replace(s, **changes)
    s.station = dataclasses.replace(s.station, render=render)
    return s


def _one_bag(bag_model="lumped", z=0.05, render=False):
    bag = BagSpec(
        name="red",
        color=[0.8, 0.1, 0.1],
        size=[0.14, 0.085, 0.04],
        mass=0.12,
        xyz=[0.6, 0.0, z],
        rpy_deg=[0, 0, 15],
    )
    return _scenario(bags=[bag], bag_model=bag_model, render=render)


def _simulator(handles, q=None, opening=0.11):
    d = handles.diagram
    sim = Simulator(d)
    ctx = sim.get_mutable_context()
    q = handles.config.initial_iiwa_q if q is None else q
    d.GetInputPort("iiwa.position").FixValue(ctx, np.asarray(q, float))
    d.GetInputPort("gripper.position").FixValue(ctx, [opening])
    sim.Initialize()
    return sim, ctx


@pytest.fixture(scope="module")
def station():
    return MakeStation(_scenario("single_visible"))


def test_station_builds_with_named_ports_and_subsystems(station):
    d = station.diagram
    assert d.get_name() == "station"
    assert [d.get_input_port(i).get_name() for i in range(d.num_input_ports())] == list(
        STATION_INPUTS
    )
    outputs = [d.get_output_port(i).get_name() for i in range(d.num_output_ports())]
    assert outputs == list(STATION_OUTPUTS)
    names = {s.get_name() for s in d.GetSystems()}
    assert {
        "plant",
        "scene_graph",
        "camera",
        "iiwa_controller",
        "gripper_controller",
        "iiwa_gravity_compensation",
    } <= names
    plant = station.plant
    for name, mi in station.bag_instances.items():
        assert plant.GetModelInstanceName(mi) == name
        assert plant.HasBodyNamed("cell_0", mi)
    assert station.bag_labels == {
        b.name: BAG_LABEL_BASE + i for i, b in enumerate(station.scenario.bags)
    }


def test_camera_images_show_every_bag_and_not_the_robot(station):
    d = station.diagram
    ctx = d.CreateDefaultContext()
    d.GetInputPort("iiwa.position").FixValue(ctx, robot.IIWA_HOME_Q)
    d.GetInputPort("gripper.position").FixValue(ctx, [0.11])
    cam = station.scenario.camera
    color = d.GetOutputPort("camera.color_image").Eval(ctx)
    depth = d.GetOutputPort("camera.depth_image").Eval(ctx)
    label = d.GetOutputPort("camera.label_image").Eval(ctx)
    for img in (color, depth, label):
        assert (img.width(), img.height()) == (cam.width, cam.height)
    labels = set(np.unique(np.asarray(label.data)))
    assert set(station.bag_labels.values()) <= labels
    assert ROBOT_LABEL not in labels  # the home pose is out of the camera's view
    X_WC = d.GetOutputPort("camera.X_WC").Eval(ctx)
    assert X_WC.IsNearlyEqualTo(station.X_WC, 1e-12)
    np.testing.assert_allclose(X_WC.translation(), cam.position)
    np.testing.assert_allclose(X_WC.rotation().matrix()[:, 2], [0, 0, -1], atol=1e-12)
    # The optical axis hits the bare table at the image centre: depth = camera height.
    d_img = np.asarray(depth.data)[:, :, 0]
    corner = d_img[10, cam.width // 2]  # top middle: table beyond the pile
    assert 0.9 < corner < 1.2
    # Each bag's pixels are its color.
    rgb = np.asarray(color.data)[:, :, :3].astype(float) / 255
    lab = np.asarray(label.data)[:, :, 0]
    for bag in station.scenario.bags:
        mean = rgb[lab == station.bag_labels[bag.name]].mean(axis=0)
        assert np.argmax(mean) == np.argmax(bag.color)


def test_arm_and_gripper_follow_commands():
    h = MakeStation(_one_bag())
    q = robot.IIWA_HOME_Q + np.array([0.3, 0.2, -0.2, 0.3, 0.2, -0.3, 0.5])
    sim, ctx = _simulator(h, q=q, opening=0.05)
    d = h.diagram
    q0 = d.GetOutputPort("iiwa.position_measured").Eval(ctx).copy()
    np.testing.assert_allclose(q0, robot.IIWA_HOME_Q, atol=1e-9)
    sim.AdvanceTo(1.0)
    np.testing.assert_allclose(d.GetOutputPort("iiwa.position_measured").Eval(ctx), q, atol=2e-3)
    assert np.abs(d.GetOutputPort("iiwa.velocity_estimated").Eval(ctx)).max() < 0.01
    opening, rate = d.GetOutputPort("gripper.state_measured").Eval(ctx)
    assert opening == pytest.approx(0.05, abs=1e-3) and abs(rate) < 1e-3


@pytest.mark.parametrize("bag_model", ["lumped", "fem"])
def test_one_bag_falls_and_rests_on_the_table(bag_model):
    h = MakeStation(_one_bag(bag_model, z=0.05))
    sim, ctx = _simulator(h)
    settle(sim, 1.0)
    bag = station_bag_states(h, ctx)["red"]
    X = bag.X_WB
    assert X.translation()[2] == pytest.approx(0.02, abs=0.004)
    np.testing.assert_allclose(X.translation()[:2], [0.6, 0.0], atol=0.01)
    assert X.rotation().matrix()[2, 2] > 0.99  # lies flat
    if bag_model == "lumped":  # FEM vertex speeds are not an output of the plant
        assert bag.speed < 0.02


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_settles_at_rest_in_the_pile_area(name):
    s = _scenario(name, render=False)
    h = MakeStation(s)
    sim, ctx = _simulator(h)
    settle(sim, 1.5)
    pc = h.plant.GetMyContextFromRoot(ctx)
    states = station_bag_states(h, ctx)
    for bag in s.bags:
        p = states[bag.name].X_WB.translation()
        speed = states[bag.name].speed
        assert speed < 0.01, f"{name}: {bag.name} still moves ({speed:.3f} m/s)"
        assert in_pile_area(p, margin=0.06), f"{name}: {bag.name} left the pile area: {p}"
        assert np.linalg.norm(p[:2] - bag.xyz[:2]) < 0.05, f"{name}: {bag.name} slid off: {p}"
        for cell in h.bag_cells[bag.name]:
            z = cell.EvalPoseInWorld(pc).translation()[2]
            assert z > 0.5 * bag.size[2] - 0.003, f"{name}: {bag.name} sank into the table"


def test_gripper_pinches_and_lifts_a_bag():
    h = MakeStation(_one_bag(z=0.021))
    cp = h.controller_plant
    G = cp.GetFrameByName("gripper_tcp")
    # Top-down: z_G = -z_W; the fingers close along y_W, across the bag's short side... the bag
    # is turned 15 deg about z, so turn G with it.
    R_WG = RotationMatrix(RollPitchYaw(np.pi, 0, np.pi - np.radians(15)))

    def ik(p, q0):
        prog = InverseKinematics(cp)
        prog.AddPositionConstraint(
            G, [0, 0, 0], cp.world_frame(), np.subtract(p, 1e-3), np.add(p, 1e-3)
        )
        prog.AddOrientationConstraint(G, RotationMatrix(), cp.world_frame(), R_WG, 0.01)
        prog.prog().AddQuadraticErrorCost(np.eye(7), q0, prog.q())
        result = Solve(prog.prog(), q0)
        assert result.is_success()
        return result.GetSolution(prog.q())

    q_home = robot.IIWA_HOME_Q
    q_above = ik([0.6, 0, 0.2], q_home)
    q_grasp = ik([0.6, 0, 0.045], q_above)
    q_lift = ik([0.6, 0, 0.25], q_grasp)
    arm = PiecewisePolynomial.FirstOrderHold(
        [0, 1.5, 2.5, 3.3, 4.5], np.column_stack([q_home, q_above, q_grasp, q_grasp, q_lift])
    )
    grip = PiecewisePolynomial.ZeroOrderHold([0, 2.6, 4.5], np.array([[0.11, 0.0, 0.0]]))
    builder = DiagramBuilder()
    st = builder.AddSystem(h.diagram)
    arm_src, grip_src = (
        builder.AddSystem(TrajectorySource(arm)),
        builder.AddSystem(TrajectorySource(grip)),
    )
    builder.Connect(arm_src.get_output_port(), st.GetInputPort("iiwa.position"))
    builder.Connect(grip_src.get_output_port(), st.GetInputPort("gripper.position"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(5.0)
    ctx = sim.get_context()
    sctx = st.GetMyContextFromRoot(ctx)
    z_bag = station_bag_states(h, sctx)["red"].X_WB.translation()[2]
    assert z_bag > 0.2  # lifted from 0.02 with the gripper
    opening = st.GetOutputPort("gripper.state_measured").Eval(sctx)[0]
    assert 0.06 < opening < 0.085  # pads squeeze the 8.5 cm bag
    force = st.GetOutputPort("gripper.force_measured").Eval(sctx)[0]
    assert force == pytest.approx(h.config.gripper_force_limit, rel=0.05)


def test_fem_bag_poses_start_at_the_scenario_poses():
    s = _scenario("single_visible", bag_model="fem", render=False)
    h = MakeStation(s)
    states = station_bag_states(h, h.diagram.CreateDefaultContext())
    for bag in s.bags:
        X_expected = RigidTransform(RollPitchYaw(np.radians(bag.rpy_deg)), bag.xyz)
        assert states[bag.name].X_WB.IsNearlyEqualTo(X_expected, 1e-6), bag.name


@pytest.mark.slow
def test_fem_bag_rests_on_another_fem_bag():
    top = BagSpec(
        name="blue",
        color=[0.1, 0.25, 0.8],
        size=[0.14, 0.085, 0.04],
        mass=0.12,
        xyz=[0.6, 0.0, 0.065],
        rpy_deg=[0, 0, 90],
    )
    s = _one_bag("fem", z=0.021)
    s = dataclasses.replace(s, bags=s.bags + [top])
    h = MakeStation(s)
    sim, ctx = _simulator(h)
    settle(sim, 0.5)
    z = station_bag_states(h, ctx)["blue"].X_WB.translation()[2]
    assert z == pytest.approx(0.06, abs=0.006)  # on top of red, not through it


def test_station_config_loads_from_yaml_and_rejects_bad_values():
    from pydrake.common.yaml import yaml_load_typed

    c = yaml_load_typed(
        schema=StationConfig,
        data="{time_step: 0.003, bag: {cells: 2}, gripper: {max_opening: 0.09}}",
        allow_schema_with_no_yaml=True,
    )
    assert (c.time_step, c.bag.cells, c.gripper.max_opening) == (0.003, 2, 0.09)
    assert c.initial_opening == 0.09  # fully open by default, whatever the gripper
    check_station_config(c)
    for change, field in [
        (dict(bag=LumpedBagParams(cells=0)), "bag.cells"),
        (dict(contact_approximation="tamsi"), "contact_approximation"),
        (dict(iiwa_kp=[1.0, 2.0]), "iiwa_kp"),
        (dict(time_step=0.0), "time_step"),
        (dict(initial_gripper_opening=0.2), "initial_gripper_opening"),
        (dict(gripper=robot.GripperGeometry(max_opening=0.0)), "gripper.max_opening"),
    ]:
        s = _one_bag()
        s.station = dataclasses.replace(s.station, **change)
        with pytest.raises(ConfigError, match=f"field '{field}' "):
            MakeStation(s)


def test_gripper_opening_is_a_station_setting():
    s = _one_bag()
    s.station.gripper = robot.GripperGeometry(max_opening=0.14)
    h = MakeStation(s)
    left = h.plant.GetJointByName("left_finger_joint", h.gripper)
    assert 2 * left.position_upper_limits()[0] == pytest.approx(0.14)
    d = h.diagram
    ctx = d.CreateDefaultContext()
    assert d.GetOutputPort("gripper.state_measured").Eval(ctx)[0] == pytest.approx(0.14)


def _rect_corners(bag, margin=0.0):
    return rectangle_corners(
        bag.xyz[0],
        bag.xyz[1],
        bag.size[0] + 2 * margin,
        bag.size[1] + 2 * margin,
        np.radians(bag.rpy_deg[2]),
    )


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_bags_do_not_overlap_at_spawn(name):
    """Bags at one level (their spawn boxes share some height: a bag stacked on another does
    not) must not overlap in the table plane, with 4 mm to spare for the per-trial start
    deviation; otherwise the pile starts interpenetrated."""
    s = _scenario(name)
    for i, a in enumerate(s.bags):
        for b in s.bags[i + 1 :]:
            if abs(a.xyz[2] - b.xyz[2]) < 0.5 * (a.size[2] + b.size[2]):
                assert not convex_polygons_overlap(
                    _rect_corners(a, 0.002), _rect_corners(b, 0.002)
                ), f"{name}: {a.name} and {b.name} overlap at spawn"


def test_robot_model_matches_the_public_figures():
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    iiwa = robot.add_iiwa(plant)
    robot.add_gripper(plant, iiwa)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()

    def z(name):
        return plant.GetFrameByName(name).CalcPoseInWorld(ctx).translation()[2]

    assert z("iiwa_link_2") == pytest.approx(0.36)
    assert z("iiwa_link_4") == pytest.approx(0.78)
    assert z("iiwa_link_6") == pytest.approx(1.18)
    assert z("iiwa_flange") == pytest.approx(1.306)
    arm_mass = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(iiwa))
    assert arm_mass == pytest.approx(30.61)
    for j, name in enumerate(robot.IIWA_JOINT_NAMES):
        joint = plant.GetJointByName(name, iiwa)
        assert joint.position_upper_limits()[0] == pytest.approx(
            np.radians(robot.IIWA_LIMITS_DEG[j])
        )
        assert (
            plant.GetJointActuatorByName(name, iiwa).effort_limit() == robot.IIWA_EFFORT_LIMITS[j]
        )
    # Home pose: G in front of the base, above the table, approach pointing down.
    plant.SetPositions(ctx, iiwa, robot.IIWA_HOME_Q)
    X_WG = plant.GetFrameByName("gripper_tcp").CalcPoseInWorld(ctx)
    np.testing.assert_allclose(X_WG.translation(), [0.22, 0.0, 0.60], atol=0.01)
    np.testing.assert_allclose(X_WG.rotation().matrix()[:, 2], [0, 0, -1], atol=0.01)
    # Jaw stroke 0 .. 0.11 m.
    left = plant.GetJointByName("left_finger_joint")
    assert 2 * left.position_upper_limits()[0] == pytest.approx(robot.GRIPPER.max_opening)


def test_buried_target_is_hidden_from_the_camera_after_settling():
    s = _scenario("buried")
    h = MakeStation(s)
    sim, ctx = _simulator(h)
    settle(sim, 1.5)
    label = np.asarray(h.diagram.GetOutputPort("camera.label_image").Eval(ctx).data)
    visible = set(np.unique(label))
    assert h.bag_labels[s.target] not in visible
    assert {h.bag_labels[b.name] for b in s.bags if b.name != s.target} <= visible
