"""The station: the simulated world of one scenario, as a Diagram named "station".

MakeStation builds, in this order (one function per step below):
  1. MultibodyPlant ("plant", discrete SAP) and SceneGraph ("scene_graph");
  2. the fixed world (table with top at z = 0, drop bin at scenario.drop, place marker, and
     scenario.walls: welded boxes with collision, visual and render label WALL_LABEL);
  3. the iiwa14 (base welded at W's origin) and the parallel-jaw gripper on its flange, with
     Drake's implicit PD-controlled actuators, effort limits from the torque figures;
  4. the bags of the scenario (lumped rigid-cell chains or FEM deformables), each its own model
     instance named by the bag, spawned at its start pose (they settle under physics: `settle`),
     then its household objects (models/rigid_objects.py: rigid bodies with the mesh as
     visual and its convex pieces as collision geometry);
  5. Finalize, then render labels and the robot's self-collision filter;
  6. controllers: "iiwa_controller" (commanded positions -> desired state with a discrete
     derivative), "iiwa_gravity_compensation" (feed-forward torques), "gripper_controller"
     (commanded opening -> desired finger states);
  7. measurements ("iiwa_state_demux", "gripper_state", "gripper_force");
  8. the overhead RgbdSensor ("camera", RenderEngineVtk with the trial's drawn lights, Drake's
     default light without) at the true pose, rendering from its own SceneGraph
     ("render_scene_graph" posed by "render_frame_poses", diagrams/render_scene.py; the plant's
     with FEM bags), the camera hardware
     ("camera_noise", diagrams/sensor_model.py; only when scenario.camera.noise is not ideal)
     and the pose source ("camera_pose") of the pose the robot's systems use: the true one
     times the trial's drawn calibration error (camera.calibration_error);
  9. optional Meshcat visualizer;
 10. exported ports (STATION_INPUTS, STATION_OUTPUTS) and Build.

Before step 1 the trial's world is drawn (scenario.randomization, diagrams/randomization.py,
seeded by scenario.seed): friction of the bags, table and pads, bag mass, hinge stiffness and
damping enter steps 2-4, the lights step 8; nothing is drawn without a randomization. The
robot's systems see the scenario as given (StationHandles.scenario); StationHandles.draw holds
what was drawn.

What the simulator alone knows about the bags (their poses, relations) is read from the
exported "body_poses", "body_spatial_velocities" and "deformable_positions" by truth/.

Frames: W world (origin at the iiwa base, x forward, z up, table top z = 0); C camera (Drake
camera convention: +z optical axis, +x right, +y down); F iiwa flange; G gripper TCP (between
the pads at the pad centre, +z approach, +y closing axis), see models/robot.py; B bag frame
(centre of a bag), see models/bags.py.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    CollisionFilterDeclaration,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    PerceptionProperties,
    RenderCameraCore,
    RenderLabel,
    Role,
    RoleAssign,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    ConstantValueSource,
    ConstantVectorSource,
    Demultiplexer,
    MatrixGain,
    StateInterpolatorWithDiscreteDerivative,
)
from pydrake.systems.sensors import RgbdSensor

from pile_retrieval.diagrams import randomization, render_scene
from pile_retrieval.diagrams.sensor_model import RgbdNoise, calibration_offset
from pile_retrieval.models import robot
from pile_retrieval.models.bags import FemBagParams, LumpedBagParams, add_fem_bag, add_lumped_bag
from pile_retrieval.models.rigid_objects import ObjectContact, add_object, placement_pose
from pile_retrieval.models.world import (
    BAG_LABEL_BASE,
    BIN_LABEL,
    ROBOT_LABEL,
    TABLE_FRICTION,
    TABLE_LABEL,
    WALL_LABEL,
    add_world,
)
from pile_retrieval.systems import checks
from pile_retrieval.systems.camera import look_at
from pile_retrieval.systems.checks import ConfigError

__all__ = [
    "StationConfig",
    "StationHandles",
    "MakeStation",
    "check_station_config",
    "robot_X_WC",
    "settle",
    "STATION_INPUTS",
    "STATION_OUTPUTS",
    "BAG_LABEL_BASE",
    "ROBOT_LABEL",
    "TABLE_LABEL",
    "BIN_LABEL",
    "WALL_LABEL",
]

STATION_INPUTS = ("iiwa.position", "gripper.position")
STATION_OUTPUTS = (
    "iiwa.position_measured",
    "iiwa.velocity_estimated",
    "iiwa.state_estimated",
    "iiwa.torque_measured",
    "gripper.state_measured",
    "gripper.force_measured",
    "camera.color_image",
    "camera.depth_image",
    "camera.label_image",
    "camera.X_WC",
    "body_poses",
    "body_spatial_velocities",
    "deformable_positions",
    "query_object",
    "contact_results",
    "plant.state",
)


@dataclass
class StationConfig:
    # Discrete time step of the plant for lumped bags, s (SAP, implicit in the contacts and
    # the hinges' damping); scripts/bench_sim.py times 2, 3 and 5 ms, and 5 ms retrieves as
    # 3 ms does at less cost (README.md, The world).
    time_step: float = 0.005
    # Time step used instead when scenario.bag_model == "fem", s (shorter: at 5 ms an FEM bag
    # landing on the table bounces off and tumbles; at 2 ms it lands and rests).
    fem_time_step: float = 0.002
    # Discrete contact approximation of SAP for lumped bags: "lagged" (fast), "similar" or "sap".
    contact_approximation: str = "lagged"
    # ... and for FEM bags ("lagged" and "similar" let resting FEM bags rock and roll over).
    fem_contact_approximation: str = "sap"
    # Lumped bags: cells, hinges, in-plane hinges, collision spheres and surface contact
    # (models/bags.py).
    bag: LumpedBagParams = field(default_factory=LumpedBagParams)
    # FEM bags: tetrahedral grid, material, Rayleigh damping and friction (models/bags.py).
    fem_bag: FemBagParams = field(default_factory=FemBagParams)
    # Household objects' surface: friction, point-contact stiffness and dissipation.
    object_contact: ObjectContact = field(default_factory=ObjectContact)
    # Add the overhead RGB-D camera (off: faster builds where no images are needed).
    render: bool = True
    # Time the pile is simulated before an episode starts (see `settle`), s: long enough for a
    # shipped pile to come to rest.
    settle_time: float = 2.0
    # iiwa joint PD gains (implicit, in SAP): stiffness N m / rad, damping N m s / rad.
    iiwa_kp: list[float] = field(
        default_factory=lambda: [4000.0, 4000.0, 2000.0, 2000.0, 1000.0, 500.0, 300.0]
    )
    iiwa_kd: list[float] = field(
        default_factory=lambda: [200.0, 200.0, 100.0, 100.0, 50.0, 25.0, 15.0]
    )
    # Add gravity-compensation torques of the arm (and gripper) as feed-forward.
    gravity_compensation: bool = True
    # The parallel-jaw gripper's geometry (opening, fingers, palm): the one description of it.
    gripper: robot.GripperGeometry = field(default_factory=robot.GripperGeometry)
    # Finger PD gains (N/m, N s/m) and the per-finger force limit (N) that bounds the squeeze.
    gripper_kp: float = robot.GRIPPER_KP
    gripper_kd: float = robot.GRIPPER_KD
    gripper_force_limit: float = robot.GRIPPER_FORCE_LIMIT
    # Arm and gripper at the start: joint angles (rad) and jaw opening (m; negative: fully
    # open, the gripper's max_opening).
    initial_iiwa_q: list[float] = field(
        default_factory=lambda: [float(v) for v in robot.IIWA_HOME_Q]
    )
    initial_gripper_opening: float = -1.0

    @property
    def initial_opening(self) -> float:
        """The jaw opening at the start, m."""
        g = self.gripper.max_opening
        return g if self.initial_gripper_opening < 0 else self.initial_gripper_opening


@dataclass
class StationHandles:
    """The built station and what its users need to reach inside it."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: object
    scenario: object  # the Scenario it was built from
    iiwa: object  # ModelInstanceIndex of the arm
    gripper: object  # ModelInstanceIndex of the gripper
    bag_instances: dict  # bag name -> ModelInstanceIndex
    bag_labels: dict  # bag or object name -> render label value (int)
    bag_cells: dict  # bag name -> [RigidBody] in order along x (lumped; [] fem)
    bag_deformables: dict  # bag name -> DeformableBodyId (fem)
    controller_plant: MultibodyPlant  # arm + rigid gripper, for IK / gravity compensation
    X_WC: RigidTransform  # true camera pose (renders; "camera.X_WC" holds the robot's)
    meshcat: object = None
    object_instances: dict = field(default_factory=dict)  # object name -> ModelInstanceIndex
    object_bodies: dict = field(default_factory=dict)  # object name -> RigidBody
    # The trial's drawn world (diagrams/randomization.Draw; empty without a randomization).
    draw: randomization.Draw = field(default_factory=randomization.Draw)

    @property
    def config(self) -> "StationConfig":
        return self.scenario.station

    @property
    def bag_bodies(self) -> dict:
        """Bag name -> indices (into "body_poses") of its rigid cells, in order along x."""
        return {n: [int(b.index()) for b in cells] for n, cells in self.bag_cells.items()}

    def plant_context(self, root_context):
        return self.plant.GetMyContextFromRoot(root_context)


def _relabel(plant, scene_graph, bodies, label: int) -> None:
    """Gives every perception geometry of `bodies` the render label `label`."""
    inspector = scene_graph.model_inspector()
    for body in bodies:
        for gid in plant.GetVisualGeometriesForBody(body):
            props = inspector.GetPerceptionProperties(gid)
            if props is None:
                continue
            new = PerceptionProperties(props)
            new.UpdateProperty("label", "id", RenderLabel(label))
            # kReplace is not supported for perception: remove, then assign anew.
            scene_graph.RemoveRole(plant.get_source_id(), gid, Role.kPerception)
            scene_graph.AssignRole(plant.get_source_id(), gid, new, RoleAssign.kNew)


APPROXIMATIONS = ("lagged", "similar", "sap")


def check_station_config(c: "StationConfig") -> None:
    """Raises ConfigError naming the first bad field (relative to StationConfig)."""
    for name in ("time_step", "fem_time_step"):
        checks.require(0 < getattr(c, name) <= 0.02, name, getattr(c, name), "0 < value <= 0.02 s")
    checks.choice(c, "contact_approximation", APPROXIMATIONS)
    checks.choice(c, "fem_contact_approximation", APPROXIMATIONS)
    checks.require(c.bag.cells >= 1, "bag.cells", c.bag.cells, "an integer >= 1")
    f = c.fem_bag
    try:
        checks.require(
            len(f.divisions) == 3 and min(f.divisions) >= 1,
            "divisions",
            f.divisions,
            "three integers >= 1",
        )
        checks.at_least(f, ("youngs_modulus", "mass_damping", "stiffness_damping", "friction"), 0.0)
    except ConfigError as e:
        raise e.within("fem_bag") from None
    try:
        checks.at_least(
            c.bag,
            (
                "hinge_stiffness",
                "hinge_damping",
                "in_plane_stiffness",
                "in_plane_damping",
                "contact_stiffness",
                "contact_dissipation",
                "friction",
            ),
            0.0,
        )
    except ConfigError as e:
        raise e.within("bag") from None
    checks.at_least(
        c,
        ("gripper_kp", "gripper_kd", "gripper_force_limit", "settle_time"),
        0.0,
    )
    try:
        checks.at_least(c.object_contact, ("friction", "stiffness", "dissipation"), 0.0)
    except ConfigError as e:
        raise e.within("object_contact") from None
    for name in ("iiwa_kp", "iiwa_kd", "initial_iiwa_q"):
        checks.length(c, name, robot.IIWA_NUM_JOINTS)
    g = c.gripper
    try:
        checks.at_least(
            g,
            ("max_opening", "palm_depth", "palm_height", "palm_mass", "finger_mass"),
            0.0,
            strict=True,
        )
        checks.at_least(g, ("friction",), 0.0)
        checks.require(
            len(g.finger_size) == 3 and min(g.finger_size) > 0,
            "finger_size",
            g.finger_size,
            "three numbers > 0",
        )
    except ConfigError as e:
        raise e.within("gripper") from None
    if c.initial_gripper_opening > g.max_opening:
        checks.require(
            False,
            "initial_gripper_opening",
            c.initial_gripper_opening,
            f"at most gripper.max_opening = {g.max_opening} m (negative: fully open)",
        )


def _add_robot(plant: MultibodyPlant, c: StationConfig):
    """Step 3: the arm and the gripper with PD-controlled actuators, at the start pose."""
    iiwa = robot.add_iiwa(plant)
    gripper = robot.add_gripper(plant, iiwa, c.gripper)
    for j, name in enumerate(robot.IIWA_JOINT_NAMES):
        act = plant.GetJointActuatorByName(name, iiwa)
        act.set_controller_gains(PdControllerGains(p=c.iiwa_kp[j], d=c.iiwa_kd[j]))
        plant.GetJointByName(name, iiwa).set_default_angle(c.initial_iiwa_q[j])
    for side in ("left", "right"):
        name = f"{side}_finger_joint"
        act = plant.GetJointActuatorByName(name, gripper)
        act.set_controller_gains(PdControllerGains(p=c.gripper_kp, d=c.gripper_kd))
        act.set_effort_limit(c.gripper_force_limit)
        plant.GetJointByName(name, gripper).set_default_translation(0.5 * c.initial_opening)
    return iiwa, gripper


def _add_bags(plant: MultibodyPlant, scene_graph, c: StationConfig, bags, bag_model) -> tuple:
    """Step 4: every bag (a BagSpec of `bags`) as its own model instance; returns (instances,
    labels, cells, deformables) by bag name."""
    instances, labels, cells, deformables = {}, {}, {}, {}
    for i, spec in enumerate(bags):
        labels[spec.name] = BAG_LABEL_BASE + i
        if bag_model == "fem":
            mi, deformables[spec.name] = add_fem_bag(plant, spec, labels[spec.name], c.fem_bag)
            cells[spec.name] = []
        else:
            mi, cells[spec.name], _ = add_lumped_bag(
                plant, spec, labels[spec.name], c.bag, scene_graph
            )
        instances[spec.name] = mi
    return instances, labels, cells, deformables


def _add_objects(plant: MultibodyPlant, scenario, labels: dict) -> tuple:
    """Step 4, objects: each a free rigid body in its own model instance; returns (instances,
    bodies) by name and adds their render labels to `labels` (after the bags')."""
    instances, bodies = {}, {}
    for k, o in enumerate(scenario.objects):
        labels[o.name] = BAG_LABEL_BASE + len(scenario.bags) + k
        instances[o.name], bodies[o.name] = add_object(
            plant,
            o.name,
            scenario.object_spec(o.name),
            placement_pose(o.xyz, o.rpy_deg),
            labels[o.name],
            scenario.station.object_contact,
        )
    return instances, bodies


def _add_controllers(
    builder: DiagramBuilder, plant: MultibodyPlant, iiwa, gripper, c: StationConfig
):
    """Step 6: returns (iiwa controller, gripper controller, controller plant)."""
    iiwa_ctrl = builder.AddNamedSystem(
        "iiwa_controller",
        StateInterpolatorWithDiscreteDerivative(
            robot.IIWA_NUM_JOINTS, plant.time_step(), suppress_initial_transient=True
        ),
    )
    builder.Connect(iiwa_ctrl.get_output_port(), plant.get_desired_state_input_port(iiwa))
    controller_plant = robot.make_controller_plant(c.gripper)
    if c.gravity_compensation:
        gcomp = builder.AddNamedSystem(
            "iiwa_gravity_compensation",
            InverseDynamics(
                controller_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation
            ),
        )
        builder.Connect(plant.get_state_output_port(iiwa), gcomp.get_input_port_estimated_state())
        builder.Connect(
            gcomp.get_output_port_generalized_force(), plant.get_actuation_input_port(iiwa)
        )
    else:
        zero = builder.AddNamedSystem("iiwa_feedforward", ConstantVectorSource(np.zeros(7)))
        builder.Connect(zero.get_output_port(), plant.get_actuation_input_port(iiwa))
    # Opening o -> desired finger positions (o/2, o/2), velocities 0.
    grip_ctrl = builder.AddNamedSystem(
        "gripper_controller", MatrixGain(np.array([[0.5], [0.5], [0.0], [0.0]]))
    )
    builder.Connect(grip_ctrl.get_output_port(), plant.get_desired_state_input_port(gripper))
    grip_ff = builder.AddNamedSystem("gripper_feedforward", ConstantVectorSource(np.zeros(2)))
    builder.Connect(grip_ff.get_output_port(), plant.get_actuation_input_port(gripper))
    return iiwa_ctrl, grip_ctrl, controller_plant


def _add_measurements(builder: DiagramBuilder, plant: MultibodyPlant, iiwa, gripper) -> dict:
    """Step 7: exported name -> output port of the measurement systems."""
    demux = builder.AddNamedSystem("iiwa_state_demux", Demultiplexer([7, 7]))
    builder.Connect(plant.get_state_output_port(iiwa), demux.get_input_port())
    grip_state = builder.AddNamedSystem(
        "gripper_state", MatrixGain(np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0]]))
    )
    builder.Connect(plant.get_state_output_port(gripper), grip_state.get_input_port())
    # Squeeze force: mean of the two finger forces, positive when closing.
    grip_force = builder.AddNamedSystem("gripper_force", MatrixGain(np.array([[-0.5, -0.5]])))
    builder.Connect(plant.get_net_actuation_output_port(gripper), grip_force.get_input_port())
    return {
        "iiwa.position_measured": demux.get_output_port(0),
        "iiwa.velocity_estimated": demux.get_output_port(1),
        "gripper.state_measured": grip_state.get_output_port(),
        "gripper.force_measured": grip_force.get_output_port(),
    }


def robot_X_WC(cam, seed: int) -> RigidTransform:
    """The camera pose the robot's systems use in the trial seeded `seed`: the true look-at
    pose X_WC, times the drawn calibration error X_CC' when cam.calibration_error is nonzero."""
    X_WC = look_at(cam.position, cam.look_at)
    e = cam.calibration_error
    if e.xyz_std == 0 and e.rpy_std_deg == 0:
        return X_WC
    return X_WC @ calibration_offset(seed, e.xyz_std, e.rpy_std_deg)


def _add_camera(
    builder: DiagramBuilder,
    plant,
    scene_graph,
    cam,
    render: bool,
    seed: int,
    draw: randomization.Draw,
):
    """Step 8: (camera pose source, {exported image name: output port}) of the scenario's
    CameraConfig, rendered with the lights of `draw` from the camera's own SceneGraph
    (diagrams/render_scene.py; from the plant's when it holds FEM bags); no images without
    `render`."""
    X_WC = look_at(cam.position, cam.look_at)
    pose = builder.AddNamedSystem(
        "camera_pose", ConstantValueSource(AbstractValue.Make(robot_X_WC(cam, seed)))
    )
    if not render:
        return pose, {}
    renderer = "renderer"
    if render_scene.copyable(scene_graph):
        scene_graph = render_scene.AddRenderScene(builder, plant, scene_graph)
    scene_graph.AddRenderer(renderer, MakeRenderEngineVtk(randomization.render_engine_params(draw)))
    d_min, d_max = (float(v) for v in cam.depth_range)
    core = RenderCameraCore(
        renderer,
        cam.info(),
        ClippingRange(min(0.05, 0.5 * d_min), 1.2 * d_max),
        RigidTransform(),
    )
    camera = builder.AddNamedSystem(
        "camera",
        RgbdSensor(
            scene_graph.world_frame_id(),
            X_WC,
            ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(d_min, d_max)),
        ),
    )
    builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())
    images = {
        "camera.color_image": camera.color_image_output_port(),
        "camera.depth_image": camera.depth_image_32F_output_port(),
        "camera.label_image": camera.label_image_output_port(),
    }
    model = cam.sensor_model()
    if model.is_ideal:
        return pose, images
    info = cam.info()
    noise = builder.AddNamedSystem(
        "camera_noise",
        RgbdNoise(model, seed, (info.focal_x(), info.focal_y(), info.center_x(), info.center_y())),
    )
    for name in ("color_image", "depth_image"):
        builder.Connect(images[f"camera.{name}"], noise.GetInputPort(name))
        images[f"camera.{name}"] = noise.GetOutputPort(name)
    return pose, images


def MakeStation(scenario, meshcat=None) -> StationHandles:
    """Builds the station diagram of `scenario` (a diagrams.scenario.Scenario; its `station`
    field configures it), in the steps of the module docstring."""
    check_station_config(scenario.station)
    draw = randomization.draw(scenario.randomization, scenario.seed)
    c = randomization.drawn_station(scenario.station, draw)
    fem = scenario.bag_model == "fem"
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(  # 1
            time_step=c.fem_time_step if fem else c.time_step,
            discrete_contact_approximation=(
                c.fem_contact_approximation if fem else c.contact_approximation
            ),
            contact_model="hydroelastic_with_fallback" if scenario.objects else "point",
        ),
        builder,
    )
    table_friction = TABLE_FRICTION if draw.table_friction is None else draw.table_friction
    add_world(plant, scenario, table_friction)  # 2
    iiwa, gripper = _add_robot(plant, c)  # 3
    instances, labels, cells, deformables = _add_bags(  # 4
        plant, scene_graph, c, randomization.drawn_bags(scenario.bags, draw), scenario.bag_model
    )
    object_instances, object_bodies = _add_objects(plant, scenario, labels)
    plant.Finalize()  # 5
    robot_bodies = [plant.get_body(b) for mi in (iiwa, gripper) for b in plant.GetBodyIndices(mi)]
    _relabel(plant, scene_graph, robot_bodies, ROBOT_LABEL)
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(robot_bodies))
    )
    iiwa_ctrl, grip_ctrl, controller_plant = _add_controllers(builder, plant, iiwa, gripper, c)
    outputs = _add_measurements(builder, plant, iiwa, gripper)  # 7
    cam_pose, images = _add_camera(  # 8
        builder, plant, scene_graph, scenario.camera, c.render, scenario.seed, draw
    )
    if meshcat is not None:  # 9
        MeshcatVisualizer.AddToBuilder(
            builder,
            scene_graph,
            meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="station"),
        )
    builder.ExportInput(iiwa_ctrl.get_input_port(), "iiwa.position")  # 10
    builder.ExportInput(grip_ctrl.get_input_port(), "gripper.position")
    outputs.update(
        {
            "iiwa.state_estimated": plant.get_state_output_port(iiwa),
            "iiwa.torque_measured": plant.get_net_actuation_output_port(iiwa),
            "camera.X_WC": cam_pose.get_output_port(),
            "body_poses": plant.get_body_poses_output_port(),
            "body_spatial_velocities": plant.get_body_spatial_velocities_output_port(),
            "deformable_positions": plant.get_deformable_body_configuration_output_port(),
            "query_object": scene_graph.get_query_output_port(),
            "contact_results": plant.get_contact_results_output_port(),
            "plant.state": plant.get_state_output_port(),
        }
    )
    outputs.update(images)
    for name in STATION_OUTPUTS:
        if name in outputs:
            builder.ExportOutput(outputs[name], name)
    diagram = builder.Build()
    diagram.set_name("station")
    return StationHandles(
        diagram=diagram,
        plant=plant,
        scene_graph=scene_graph,
        scenario=scenario,
        iiwa=iiwa,
        gripper=gripper,
        bag_instances=instances,
        bag_labels=labels,
        bag_cells=cells,
        bag_deformables=deformables,
        controller_plant=controller_plant,
        X_WC=look_at(scenario.camera.position, scenario.camera.look_at),
        meshcat=meshcat,
        object_instances=object_instances,
        object_bodies=object_bodies,
        draw=draw,
    )


def settle(simulator: Simulator, duration: float) -> None:
    """Lets the pile settle: advances the simulator by `duration` seconds (the station's inputs
    must hold the arm still, e.g. fixed at the home pose)."""
    simulator.AdvanceTo(simulator.get_context().get_time() + float(duration))
