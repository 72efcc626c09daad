"""The station: the simulated world of one scenario, as a Diagram named "station".

MakeStation builds, in this order:
  1. MultibodyPlant ("plant", discrete SAP) and SceneGraph ("scene_graph");
  2. the fixed world (table with top at z = 0, drop bin at scenario.drop, place marker);
  3. the iiwa14 (base welded at W's origin) and the parallel-jaw gripper on its flange, with
     Drake's implicit PD-controlled actuators (gains below), effort limits from the torque figures;
  4. the bags of the scenario (lumped rigid-cell chains or FEM deformables), each its own model
     instance named by the bag, spawned at its start pose (they settle under physics: `settle`);
  5. Finalize, then render labels and the robot's self-collision filter;
  6. controllers: "iiwa_controller" (commanded positions -> desired state with a discrete
     derivative), "iiwa_gravity_compensation" (feed-forward torques), "gripper_controller"
     (commanded opening -> desired finger states);
  7. measurements ("iiwa_state_demux", "gripper_state", "gripper_force");
  8. the overhead RgbdSensor ("camera", RenderEngineVtk) and its pose source ("camera_pose");
  9. optional Meshcat visualizer;
 10. exported ports (see STATION_CONTRACT.md) and Build.

Frames: W world (origin at the iiwa base, x forward, z up, table top z = 0); C camera (Drake
camera convention: +z optical axis, +x right, +y down); F iiwa flange; G gripper TCP (between
the pads at the pad centre, +z approach, +y closing axis), see models/robot.py; B bag frame
(centre of a bag), see models/bags.py.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (ClippingRange, CollisionFilterDeclaration, ColorRenderCamera,
                              DepthRange, DepthRenderCamera, MakeRenderEngineVtk,
                              MeshcatVisualizer, MeshcatVisualizerParams,
                              PerceptionProperties, RenderCameraCore, RenderEngineVtkParams,
                              RenderLabel, Role, RoleAssign)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import (AddMultibodyPlant, MultibodyPlant,
                                     MultibodyPlantConfig)
from pydrake.multibody.tree import ModelInstanceIndex, PdControllerGains, RevoluteJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (ConstantValueSource, ConstantVectorSource,
                                        Demultiplexer, MatrixGain,
                                        StateInterpolatorWithDiscreteDerivative)
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from diagrams.scenario import Scenario
from models import robot
from models.bags import (FemBagParams, LumpedBagParams, add_fem_bag, add_lumped_bag,
                         lumped_bag_pose)
from models.world import BAG_LABEL_BASE, BIN_LABEL, ROBOT_LABEL, TABLE_LABEL, add_world

__all__ = ["StationConfig", "StationHandles", "MakeStation", "bag_poses", "bag_points", "bag_speeds",
           "settle", "camera_pose", "BAG_LABEL_BASE", "ROBOT_LABEL", "TABLE_LABEL", "BIN_LABEL"]


@dataclass
class StationConfig:
    # Discrete time step of the plant for lumped bags, s (SAP). Measured on the 8-bag pile:
    # 2 ms 2.7x, 3 ms 3.9x real time per CPU core; grasps and the four_square episode succeed
    # with both.
    time_step: float = 0.003
    # Time step used instead when scenario.bag_model == "fem", s. Measured: at 5 ms a FEM bag
    # dropped 3 cm onto the table bounces off and tumbles; at 2 ms it lands and rests.
    fem_time_step: float = 0.002
    # Discrete contact approximation of SAP for lumped bags: "lagged" (fast), "similar" or "sap".
    contact_approximation: str = "lagged"
    # ... and for FEM bags ("lagged" and "similar" let resting FEM bags rock and roll over).
    fem_contact_approximation: str = "sap"
    # Lumped bags: rigid cells per bag along its length.
    bag_cells: int = 3
    # Lumped bags: hinge spring (N m / rad), hinge damping (N m s / rad), hinge travel (deg).
    hinge_stiffness: float = 0.08
    hinge_damping: float = 0.01
    hinge_limit_deg: float = 35.0
    # Lumped bags with a nonzero bend_deg: in-plane hinge spring (N m / rad) towards the rest
    # bend and its damping (N m s / rad).
    in_plane_stiffness: float = 0.3
    in_plane_damping: float = 0.02
    # Lumped bags: point-contact stiffness of the bag surface (N/m) and its Hunt-Crossley
    # dissipation (s/m; bean bags do not bounce).
    bag_contact_stiffness: float = 8000.0
    bag_contact_dissipation: float = 10.0
    # Lumped bags: largest spacing of the collision spheres (radius = thickness / 2) relative to
    # their radius; larger is faster but bumpier.
    bag_sphere_spacing: float = 1.2
    # Coulomb friction of bags (both models).
    bag_friction: float = 1.0
    # FEM bags: hexahedra along length, width, thickness (6 tetrahedra each). At least 2 in
    # width and thickness: FEM bags touch each other only where the mesh has interior vertices
    # (with one layer, a bag dropped on another falls through it).
    fem_divisions: list[int] = field(default_factory=lambda: [4, 2, 2])
    # FEM bags: Young's modulus (Pa) and Poisson's ratio.
    fem_youngs_modulus: float = 3.0e4
    fem_poissons_ratio: float = 0.3
    # Add the overhead RGB-D camera (off: faster builds where no images are needed).
    render: bool = True
    # Time the pile is simulated before an episode starts (see `settle`), s. Shipped piles are
    # at rest after 1.5 s; perturbed top-layer bags may slide for up to ~2.5 s.
    settle_time: float = 2.0
    # iiwa joint PD gains (implicit, in SAP): stiffness N m / rad, damping N m s / rad.
    iiwa_kp: list[float] = field(
        default_factory=lambda: [4000.0, 4000.0, 2000.0, 2000.0, 1000.0, 500.0, 300.0])
    iiwa_kd: list[float] = field(
        default_factory=lambda: [200.0, 200.0, 100.0, 100.0, 50.0, 25.0, 15.0])
    # Add gravity-compensation torques of the arm (and gripper) as feed-forward.
    gravity_compensation: bool = True
    # Finger PD gains (N/m, N s/m) and the per-finger force limit (N) that bounds the squeeze.
    gripper_kp: float = robot.GRIPPER_KP
    gripper_kd: float = robot.GRIPPER_KD
    gripper_force_limit: float = robot.GRIPPER_FORCE_LIMIT
    # Arm and gripper at the start: joint angles (rad) and jaw opening (m).
    initial_iiwa_q: list[float] = field(
        default_factory=lambda: [float(v) for v in robot.IIWA_HOME_Q])
    initial_gripper_opening: float = robot.GRIPPER.max_opening


@dataclass
class StationHandles:
    """The built station and what its users need to reach inside it."""
    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: object
    scenario: Scenario
    config: StationConfig
    iiwa: object                       # ModelInstanceIndex of the arm
    gripper: object                    # ModelInstanceIndex of the gripper
    bag_instances: dict                # bag name -> ModelInstanceIndex
    bag_labels: dict                   # bag name -> render label value (int)
    bag_cells: dict                    # bag name -> [RigidBody] (lumped; [] for fem)
    bag_deformables: dict              # bag name -> DeformableBodyId (fem)
    controller_plant: MultibodyPlant   # arm + rigid gripper, for IK / gravity compensation
    X_WC: RigidTransform               # camera pose
    meshcat: object = None

    def plant_context(self, root_context):
        return self.plant.GetMyContextFromRoot(root_context)


def camera_pose(position, look_at) -> RigidTransform:
    """X_WC of a camera at `position` looking at `look_at`: +z_C along the view direction, image
    'up' (-y_C) as close as possible to world +x (far side of the table at the image top)."""
    p = np.asarray(position, float)
    z = np.asarray(look_at, float) - p
    z /= np.linalg.norm(z)
    up = np.array([1.0, 0.0, 0.0])
    if abs(up @ z) > 0.99:
        up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.99 else np.array([0.0, 0.0, 1.0])
    y = -(up - (up @ z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), p)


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


class StationConfigError(ValueError):
    """A StationConfig field with a value the station cannot use (the message names it)."""


def check_config(c: StationConfig) -> None:
    """Raises StationConfigError naming the first bad field."""
    def bad(name, value, allowed):
        raise StationConfigError(f"StationConfig.{name} = {value!r}; allowed: {allowed}")
    for name in ("time_step", "fem_time_step"):
        if not 0 < getattr(c, name) <= 0.02:
            bad(name, getattr(c, name), "0 < value <= 0.02 s")
    for name in ("contact_approximation", "fem_contact_approximation"):
        if getattr(c, name) not in APPROXIMATIONS:
            bad(name, getattr(c, name), ", ".join(APPROXIMATIONS))
    if c.bag_cells < 1:
        bad("bag_cells", c.bag_cells, "an integer >= 1")
    if len(c.fem_divisions) != 3 or min(c.fem_divisions) < 1:
        bad("fem_divisions", c.fem_divisions, "three integers >= 1")
    for name in ("hinge_stiffness", "hinge_damping", "in_plane_stiffness", "in_plane_damping",
                 "bag_contact_stiffness",
                 "bag_contact_dissipation", "bag_friction",
                 "fem_youngs_modulus", "gripper_kp", "gripper_kd", "gripper_force_limit"):
        if not getattr(c, name) >= 0:
            bad(name, getattr(c, name), "a number >= 0")
    for name in ("iiwa_kp", "iiwa_kd", "initial_iiwa_q"):
        if len(getattr(c, name)) != robot.IIWA_NUM_JOINTS:
            bad(name, getattr(c, name), f"{robot.IIWA_NUM_JOINTS} numbers")
    if not 0 <= c.initial_gripper_opening <= robot.GRIPPER.max_opening:
        bad("initial_gripper_opening", c.initial_gripper_opening,
            f"0 .. {robot.GRIPPER.max_opening} m")


def MakeStation(scenario: Scenario, config: StationConfig = StationConfig(),
                meshcat=None) -> StationHandles:
    """Builds the station diagram of `scenario` (see module docstring for the steps)."""
    check_config(config)
    fem = scenario.bag_model == "fem"
    builder = DiagramBuilder()

    # 1. Plant and scene graph.
    plant_config = MultibodyPlantConfig(
        time_step=config.fem_time_step if fem else config.time_step,
        discrete_contact_approximation=(config.fem_contact_approximation if fem
                                        else config.contact_approximation),
        contact_model="point")
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)

    # 2. Fixed world.
    add_world(plant, scenario)

    # 3. Robot, PD-controlled actuators.
    iiwa = robot.add_iiwa(plant)
    gripper = robot.add_gripper(plant, iiwa)
    for j, name in enumerate(robot.IIWA_JOINT_NAMES):
        act = plant.GetJointActuatorByName(name, iiwa)
        act.set_controller_gains(PdControllerGains(p=config.iiwa_kp[j], d=config.iiwa_kd[j]))
        plant.GetJointByName(name, iiwa).set_default_angle(config.initial_iiwa_q[j])
    for side in ("left", "right"):
        name = f"{side}_finger_joint"
        act = plant.GetJointActuatorByName(name, gripper)
        act.set_controller_gains(PdControllerGains(p=config.gripper_kp, d=config.gripper_kd))
        act.set_effort_limit(config.gripper_force_limit)
        plant.GetJointByName(name, gripper).set_default_translation(
            0.5 * config.initial_gripper_opening)

    # 4. Bags.
    bag_instances, bag_labels, bag_cells, bag_deformables = {}, {}, {}, {}
    lumped = LumpedBagParams(cells=config.bag_cells, hinge_stiffness=config.hinge_stiffness,
                             hinge_damping=config.hinge_damping,
                             hinge_limit_deg=config.hinge_limit_deg,
                             in_plane_stiffness=config.in_plane_stiffness,
                             in_plane_damping=config.in_plane_damping,
                             contact_stiffness=config.bag_contact_stiffness,
                             contact_dissipation=config.bag_contact_dissipation,
                             sphere_spacing=config.bag_sphere_spacing,
                             friction=config.bag_friction)
    fem_params = FemBagParams(divisions=tuple(config.fem_divisions),
                              youngs_modulus=config.fem_youngs_modulus,
                              poissons_ratio=config.fem_poissons_ratio,
                              friction=config.bag_friction)
    for i, spec in enumerate(scenario.bags):
        label = BAG_LABEL_BASE + i
        bag_labels[spec.name] = label
        if fem:
            mi, body_id = add_fem_bag(plant, spec, label, fem_params)
            bag_deformables[spec.name] = body_id
            bag_cells[spec.name] = []
        else:
            mi, cells, _ = add_lumped_bag(plant, spec, label, lumped, scene_graph)
            bag_cells[spec.name] = cells
        bag_instances[spec.name] = mi

    # 5. Finalize; labels of the robot; no self-collision within arm + gripper.
    plant.Finalize()
    robot_bodies = [plant.get_body(b) for mi in (iiwa, gripper) for b in plant.GetBodyIndices(mi)]
    _relabel(plant, scene_graph, robot_bodies, ROBOT_LABEL)
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(plant.CollectRegisteredGeometries(robot_bodies)))

    # 6. Controllers.
    iiwa_ctrl = builder.AddNamedSystem(
        "iiwa_controller",
        StateInterpolatorWithDiscreteDerivative(robot.IIWA_NUM_JOINTS, plant.time_step(),
                                                suppress_initial_transient=True))
    builder.Connect(iiwa_ctrl.get_output_port(), plant.get_desired_state_input_port(iiwa))
    controller_plant = robot.make_controller_plant()
    if config.gravity_compensation:
        gcomp = builder.AddNamedSystem(
            "iiwa_gravity_compensation",
            InverseDynamics(controller_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        builder.Connect(plant.get_state_output_port(iiwa), gcomp.get_input_port_estimated_state())
        builder.Connect(gcomp.get_output_port_generalized_force(),
                        plant.get_actuation_input_port(iiwa))
    else:
        zero = builder.AddNamedSystem("iiwa_feedforward", ConstantVectorSource(np.zeros(7)))
        builder.Connect(zero.get_output_port(), plant.get_actuation_input_port(iiwa))
    # Opening o -> desired finger positions (o/2, o/2), velocities 0.
    grip_ctrl = builder.AddNamedSystem(
        "gripper_controller", MatrixGain(np.array([[0.5], [0.5], [0.0], [0.0]])))
    builder.Connect(grip_ctrl.get_output_port(), plant.get_desired_state_input_port(gripper))
    grip_ff = builder.AddNamedSystem("gripper_feedforward", ConstantVectorSource(np.zeros(2)))
    builder.Connect(grip_ff.get_output_port(), plant.get_actuation_input_port(gripper))

    # 7. Measurements.
    demux = builder.AddNamedSystem("iiwa_state_demux", Demultiplexer([7, 7]))
    builder.Connect(plant.get_state_output_port(iiwa), demux.get_input_port())
    grip_state = builder.AddNamedSystem(
        "gripper_state", MatrixGain(np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0]])))
    builder.Connect(plant.get_state_output_port(gripper), grip_state.get_input_port())
    # Squeeze force: mean of the two finger forces, positive when closing.
    grip_force = builder.AddNamedSystem("gripper_force", MatrixGain(np.array([[-0.5, -0.5]])))
    builder.Connect(plant.get_net_actuation_output_port(gripper), grip_force.get_input_port())

    # 8. Camera.
    X_WC = camera_pose(scenario.camera.position, scenario.camera.look_at)
    cam_pose = builder.AddNamedSystem("camera_pose",
                                      ConstantValueSource(AbstractValue.Make(X_WC)))
    camera = None
    if config.render:
        renderer = "renderer"
        scene_graph.AddRenderer(renderer, MakeRenderEngineVtk(RenderEngineVtkParams()))
        cam = scenario.camera
        d_min, d_max = (float(v) for v in cam.depth_range)
        core = RenderCameraCore(
            renderer, CameraInfo(cam.width, cam.height, np.radians(cam.fov_y_deg)),
            ClippingRange(min(0.05, 0.5 * d_min), 1.2 * d_max), RigidTransform())
        camera = builder.AddNamedSystem(
            "camera", RgbdSensor(scene_graph.world_frame_id(), X_WC,
                                 ColorRenderCamera(core, False),
                                 DepthRenderCamera(core, DepthRange(d_min, d_max))))
        builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())

    # 9. Visualizer.
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat,
            MeshcatVisualizerParams(role=Role.kIllustration, prefix="station"))

    # 10. Exported ports.
    builder.ExportInput(iiwa_ctrl.get_input_port(), "iiwa.position")
    builder.ExportInput(grip_ctrl.get_input_port(), "gripper.position")
    builder.ExportOutput(demux.get_output_port(0), "iiwa.position_measured")
    builder.ExportOutput(demux.get_output_port(1), "iiwa.velocity_estimated")
    builder.ExportOutput(plant.get_state_output_port(iiwa), "iiwa.state_estimated")
    builder.ExportOutput(plant.get_net_actuation_output_port(iiwa), "iiwa.torque_measured")
    builder.ExportOutput(grip_state.get_output_port(), "gripper.state_measured")
    builder.ExportOutput(grip_force.get_output_port(), "gripper.force_measured")
    if camera is not None:
        builder.ExportOutput(camera.color_image_output_port(), "camera.color_image")
        builder.ExportOutput(camera.depth_image_32F_output_port(), "camera.depth_image")
        builder.ExportOutput(camera.label_image_output_port(), "camera.label_image")
    builder.ExportOutput(cam_pose.get_output_port(), "camera.X_WC")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(plant.get_state_output_port(), "plant.state")

    diagram = builder.Build()
    diagram.set_name("station")
    return StationHandles(
        diagram=diagram, plant=plant, scene_graph=scene_graph, scenario=scenario, config=config,
        iiwa=iiwa, gripper=gripper, bag_instances=bag_instances, bag_labels=bag_labels,
        bag_cells=bag_cells, bag_deformables=bag_deformables,
        controller_plant=controller_plant, X_WC=X_WC, meshcat=meshcat)


# ---------------------------------------------------------------------------------------------
# Ground truth (simulator only).


def _lumped_bags(plant: MultibodyPlant):
    """name -> (cells, hinge joints) for every model instance made of "cell_k" bodies."""
    out = {}
    for m in range(plant.num_model_instances()):
        mi = ModelInstanceIndex(m)
        if not plant.HasBodyNamed("cell_0", mi):
            continue
        cells = []
        k = 0
        while plant.HasBodyNamed(f"cell_{k}", mi):
            cells.append(plant.GetBodyByName(f"cell_{k}", mi))
            k += 1
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(mi)
                  if isinstance(plant.get_joint(j), RevoluteJoint)]
        out[plant.GetModelInstanceName(mi)] = (cells, joints)
    return out


def _fem_bags(plant: MultibodyPlant):
    """name -> DeformableBody for every FEM bag."""
    from pydrake.multibody.tree import DeformableBodyIndex
    model = plant.deformable_model()
    return {model.GetBody(DeformableBodyIndex(i)).name(): model.GetBody(DeformableBodyIndex(i))
            for i in range(model.num_bodies())}


def _fem_vertices(values) -> np.ndarray:
    """(N, 3) array from a deformable body's (3, N) matrix or flat 3N vector."""
    a = np.asarray(values, dtype=float)
    return a.T if a.ndim == 2 else a.reshape(-1, 3)


def _box_axes(p0: np.ndarray) -> np.ndarray:
    """R_WB0 of a FEM bag from its reference (start) vertices: principal axes, longest first
    (the bag's length x, width y, thickness z), signed so that vertex 0 (the box corner at
    (-, -, -), see models.bags.box_tet_mesh) has negative coordinates, made right-handed."""
    d = p0 - p0.mean(axis=0)
    _, _, Vt = np.linalg.svd(d, full_matrices=False)
    axes = Vt.copy()
    for k in range(3):
        if d[0] @ axes[k] > 0:
            axes[k] = -axes[k]
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]
    return axes.T


def bag_points(plant: MultibodyPlant, plant_context) -> dict:
    """name -> (N, 3) points of each bag in W: FEM vertex positions, or the centres of the
    lumped cells (in order along the bag)."""
    out = {}
    for name, (cells, _) in _lumped_bags(plant).items():
        pts = []
        for body in cells:
            X = body.EvalPoseInWorld(plant_context)
            pts.append(X.translation())
        out[name] = np.array(pts)
    for name, body in _fem_bags(plant).items():
        out[name] = _fem_vertices(body.GetPositions(plant_context))
    return out


def bag_poses(plant: MultibodyPlant, plant_context) -> dict:
    """name -> X_WB of every bag: the central cell (odd cell counts) or the middle hinge turned
    by half its angle (even counts); for FEM bags the best-fit rigid motion of the mesh from
    its reference (start) pose applied to the start pose."""
    out = {}
    for name, (cells, joints) in _lumped_bags(plant).items():
        out[name] = lumped_bag_pose(plant, plant_context, cells, joints)
    for name, body in _fem_bags(plant).items():
        p = _fem_vertices(body.GetPositions(plant_context))
        p0 = _fem_vertices(body.reference_positions())
        c, c0 = p.mean(axis=0), p0.mean(axis=0)
        H = (p0 - c0).T @ (p - c)
        U, _, Vt = np.linalg.svd(H)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T  # rotation taking the reference mesh to the current one
        out[name] = RigidTransform(RotationMatrix(R @ _box_axes(p0)), c)
    return out


def bag_speeds(plant: MultibodyPlant, plant_context) -> dict:
    """name -> largest speed (m/s) of any cell centre / mesh vertex of the bag."""
    out = {}
    for name, (cells, _) in _lumped_bags(plant).items():
        out[name] = max(np.linalg.norm(b.EvalSpatialVelocityInWorld(plant_context).translational())
                        for b in cells)
    for name, body in _fem_bags(plant).items():
        v = _fem_vertices(body.GetVelocities(plant_context))
        out[name] = float(np.linalg.norm(v, axis=1).max())
    return out


def settle(simulator: Simulator, duration: float) -> None:
    """Lets the pile settle: advances the simulator by `duration` seconds (the station's inputs
    must hold the arm still, e.g. fixed at the home pose)."""
    simulator.AdvanceTo(simulator.get_context().get_time() + float(duration))


