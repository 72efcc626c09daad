"""One retrieval episode: the station, the robot's systems and the simulator's truth, wired in one
Diagram (diagrams/episode_run.py runs it under one Simulator).

Wiring (every port by name; [truth] marks what only the simulator knows):

    station.camera.depth_image, X_WC (the robot's calibrated pose) -> camera_pose -> X_WC,
            corrected from the table (systems/camera_pose.py): every consumer below reads it
    station.camera.color_image / depth_image, camera_pose.X_WC -> segmenter.* -> segmentation
            (RGB2D or a plug-in: perception.name, diagrams/plugins.py)
    segmenter.segmentation -> target_estimator.segmentation -> target_estimate (a bag: the
            template's registration, or a plug-in: registration.name; an object: its mesh's
            pose, which also reads the depth)
    segmentation, target_estimate -> planner (nbo, baseline, random, a plug-in: by name,
            diagrams/plugins.py)
    nbo-task: segmentation, target_estimate, depth, X_WC -> task_grasp_candidates ->
            point_cloud, object_pose, candidate_grasps -> task_grasp_metric (+ "task") -> scores ->
            planner (with the candidates and X_WC)
    [truth] station.body_poses / body_spatial_velocities / deformable_positions / query_object
            -> pile_monitor -> bags, on_top, target_check
    [truth] pile_monitor.bags, on_top (+ segmentation) -> planner (oracle, scripted)
    planner.decision -> supervisor.decision; supervisor.exclusions -> planner.exclusions
    [truth] pile_monitor.target_check -> supervisor.target_check (the episode's success signal)
    [truth] station.contact_results / body_poses -> task_grasp_judge (a task: held by its part?)
    supervisor.request -> pick_and_place.request; supervisor.push_request -> push_action.request
    station.iiwa.position_measured, gripper.state_measured -> pick_and_place, push_action
    pick_and_place / push_action .iiwa.position, .gripper.position -> arm_switch /
            gripper_switch (PortSwitch; push_selector: the push's while one is under way) ->
            station; pick_and_place.status -> supervisor.status, push_action.status ->
            supervisor.push_status, push_selector
    side branch: supervisor.awaiting_decision, planner.decision, camera, perception and
            pile_monitor -> recorder (diagrams/recording.py); nothing reads the recorder.
    side branch, when recording: station.query_object -> visualizer and, with FEM bags,
            station.deformable_positions -> fem_sampler (the replay, diagrams/replay.py).

The RgbdSensor renders only when one of its outputs is evaluated, that is when the supervisor
(and, at the same instant, the recorder) pulls "decision": no rendering, segmentation or
planning while the arm moves.

Frames: W world; G gripper (models/robot.py); B a bag's frame (models/bags.py).
"""

from dataclasses import dataclass

from pydrake.all import DiagramBuilder, PortSwitch

from pile_retrieval.diagrams import plugins, recording, replay
from pile_retrieval.diagrams.perception_config import segmenter_setup
from pile_retrieval.diagrams.scenario import Scenario, ScenarioError
from pile_retrieval.diagrams.station import MakeStation
from pile_retrieval.models import robot
from pile_retrieval.systems.arm_switch import PushSelector
from pile_retrieval.systems.object_pose import ObjectPoseEstimator, object_model
from pile_retrieval.systems.pick_and_place import PickAndPlace
from pile_retrieval.systems.pick_motion import iiwa_gripper_kinematics
from pile_retrieval.systems.push_action import PushAction
from pile_retrieval.systems.supervisor import Supervisor
from pile_retrieval.systems.task_grasping import TaskGraspCandidates
from pile_retrieval.systems.task_planner import NboTaskPlanner, place_poses
from pile_retrieval.truth.bag_state import layouts_of
from pile_retrieval.truth.monitor import PileMonitor
from pile_retrieval.truth.oracle import OraclePlanner
from pile_retrieval.truth.relations import geometry_bag_map
from pile_retrieval.truth.scripted import ScriptedPlanner
from pile_retrieval.truth.task_grasp import TaskGraspJudge


@dataclass
class Episode:
    diagram: object
    handles: object  # diagrams.station.StationHandles
    station: object
    pick_and_place: PickAndPlace
    planner: object
    supervisor: Supervisor
    push_action: PushAction
    monitor: PileMonitor
    recorder: recording.EpisodeRecorder
    perception: tuple | None  # (segmenter, target_estimator), or None
    visualizer: object | None
    meshcat: object | None
    replay: object | None = None  # diagrams.replay.Replay: visualizer, FEM sampler (record)
    task_judge: object | None = None  # truth.task_grasp.TaskGraspJudge (a task), or None
    task_grasp: object | None = None  # its TaskGraspRecord at the end of the run
    # The Simulator's counts of steps and events at the end of the run (simulate_episode).
    simulator_statistics: dict | None = None
    # The configs the episode derived from the scenario and built its systems with
    # (segmenter_setup, Scenario.planner_config).
    segmenter_setup: object | None = None
    planner_config: object | None = None
    # The CameraPoseCorrector every consumer of the depth image reads "X_WC" from (with
    # perception), or None.
    camera_pose: object | None = None


def _add_perception(builder, station, scenario: Scenario, seg_setup):
    """(camera_pose, (segmenter, estimator)): the camera's pose corrected and the segmenter
    perception.name names on the camera and that pose (SegmenterSetup.add_to)
    (Rgb2dSegmenter by default) -> the target's estimator: the one registration.name names
    (TargetShapeEstimator by default; built with the target bag's size and the registration
    config), or ObjectPoseEstimator (the target object's mesh). Plug-ins by name:
    diagrams/plugins.py."""
    if not station.HasOutputPort("camera.color_image"):
        raise ScenarioError(
            f"planner {scenario.planner.name!r} needs the camera (station.render is false)"
        )
    pose, seg = seg_setup.add_to(builder, station)
    X_WC = pose.GetOutputPort("X_WC")
    cam = scenario.camera
    if scenario.target_is_object:
        est = builder.AddSystem(
            ObjectPoseEstimator(
                object_model(scenario.object_spec(scenario.target).mesh),
                cam.width,
                cam.height,
                cam.fov_y_deg,
                scenario.grasp_metric.object_pose,
            )
        )
        depth = station.GetOutputPort("camera.depth_image")
        builder.Connect(depth, est.GetInputPort("depth_image"))
        builder.Connect(X_WC, est.GetInputPort("X_WC"))
    else:
        estimator = plugins.load_plugin("estimator", scenario.registration.name)
        est = builder.AddNamedSystem(
            "target_estimator",
            estimator(bag_size=list(scenario.target_bag.size), config=scenario.registration),
        )
    builder.Connect(seg.GetOutputPort("segmentation"), est.GetInputPort("segmentation"))
    return pose, (seg, est)


def _add_task_planner(builder, station, scenario: Scenario, config, perception, kinematics, X_WC):
    """nbo-task with its candidate proposer and the grasp metric (diagrams/task_metric.py)."""
    from pydrake.all import AbstractValue, ConstantValueSource

    from pile_retrieval.diagrams.task_metric import make_task_metric, task_part

    seg, est = perception
    cam, g = scenario.camera, scenario.grasp_metric
    gripper = scenario.station.gripper
    metric, threshold, demonstrated = make_task_metric(scenario)
    part = task_part(scenario)
    cands = builder.AddSystem(
        TaskGraspCandidates(
            gripper,
            cam.width,
            cam.height,
            cam.fov_y_deg,
            g.candidates,
            demonstrated,
            part,
        )
    )
    builder.AddSystem(metric)
    task = builder.AddNamedSystem("task", ConstantValueSource(AbstractValue.Make(scenario.task)))
    planner = builder.AddSystem(
        NboTaskPlanner(
            config,
            gripper,
            scenario.task,
            threshold,
            g.candidates,
            kinematics,
            scenario.pick_and_place.approach_height,
            robot.IIWA_HOME_Q,
            part=part,
            place=place_poses(
                scenario.place, scenario.supervisor.place_release_height, scenario.pick_and_place
            ),
        )
    )
    for sys_ in (cands, planner):
        builder.Connect(seg.GetOutputPort("segmentation"), sys_.GetInputPort("segmentation"))
        builder.Connect(est.GetOutputPort("target_estimate"), sys_.GetInputPort("target_estimate"))
        builder.Connect(X_WC, sys_.GetInputPort("X_WC"))
    builder.Connect(station.GetOutputPort("camera.depth_image"), cands.GetInputPort("depth_image"))
    builder.Connect(cands.GetOutputPort("point_cloud"), metric.GetInputPort("point_cloud"))
    builder.Connect(
        cands.GetOutputPort("candidate_grasps"), metric.GetInputPort("candidate_grasps")
    )
    builder.Connect(cands.GetOutputPort("object_pose"), metric.GetInputPort("object_pose"))
    builder.Connect(task.get_output_port(), metric.GetInputPort("task"))
    builder.Connect(
        cands.GetOutputPort("candidate_grasps"), planner.GetInputPort("candidate_grasps")
    )
    builder.Connect(metric.GetOutputPort("scores"), planner.GetInputPort("scores"))
    return planner


def _add_planner(
    builder, station, scenario: Scenario, config, monitor, perception, kinematics, X_WC
):
    """The planner PlannerSpec.name names, built with `config`, with its inputs connected:
    nbo-task, oracle and scripted wired by hand, any other (nbo, baseline, random, a user's
    planner) loaded by name (diagrams/plugins.py) and wired as NBO is."""
    spec, gripper = scenario.planner, scenario.station.gripper
    if spec.name == "nbo-task":
        return _add_task_planner(builder, station, scenario, config, perception, kinematics, X_WC)
    if spec.name == "scripted":
        planner = ScriptedPlanner(scenario.target, spec.remove, gripper, config.grasp)
    elif spec.name == "oracle":
        planner = OraclePlanner(scenario.target, config, gripper, walls=scenario.walls)
    else:  # a plug-in: the built-in nbo, baseline and random, or one of the scenario's own
        planner = plugins.load_plugin("planner", spec.name)(config, gripper)
    builder.AddSystem(planner)
    if spec.name in ("scripted", "oracle"):
        for port in ("bags", "on_top"):
            builder.Connect(monitor.GetOutputPort(port), planner.GetInputPort(port))
    if perception is not None:
        seg, est = perception
        builder.Connect(seg.GetOutputPort("segmentation"), planner.GetInputPort("segmentation"))
        if planner.HasInputPort("target_estimate"):
            builder.Connect(
                est.GetOutputPort("target_estimate"), planner.GetInputPort("target_estimate")
            )
    return planner


def _add_task_judge(builder, station, handles, scenario: Scenario):
    """[truth] The judge of the task grasp (an object target with a task), or None."""
    if not (scenario.target_is_object and scenario.task):
        return None
    plant = handles.plant
    pads = {}
    for side in ("left", "right"):
        body = plant.GetBodyByName(f"{side}_finger", handles.gripper)
        for gid in plant.GetCollisionGeometriesForBody(body):
            pads[gid] = side
    target_geoms = {g for g, n in geometry_bag_map(handles).items() if n == scenario.target}
    body = handles.object_bodies[scenario.target]
    lay = next(layout for layout in layouts_of(handles) if layout.name == scenario.target)
    judge = builder.AddSystem(
        TaskGraspJudge(
            scenario.object_spec(scenario.target).task(scenario.task).part,
            int(body.index()),
            lay.surface_O,
            pads,
            target_geoms,
        )
    )
    for port in ("contact_results", "body_poses"):
        builder.Connect(station.GetOutputPort(port), judge.GetInputPort(port))
    return judge


def _add_arm_switch(builder, station, pnp, push):
    """The arm's and the jaws' commands: push_action's while a push is under way, else
    pick_and_place's (Drake's PortSwitch, its input named by PushSelector)."""
    indices = None
    switches = []
    for port, size in (("iiwa.position", 7), ("gripper.position", 1)):
        switch = builder.AddNamedSystem(f"{port.split('.')[0]}_switch", PortSwitch(size))
        inputs = [switch.DeclareInputPort(action.get_name()) for action in (pnp, push)]
        for action, inp in zip((pnp, push), inputs):
            builder.Connect(action.GetOutputPort(port), inp)
        builder.Connect(switch.get_output_port(), station.GetInputPort(port))
        indices = [int(inp.get_index()) for inp in inputs]
        switches.append(switch)
    assert indices is not None
    selector = builder.AddSystem(PushSelector(pick_index=indices[0], push_index=indices[1]))
    builder.Connect(push.GetOutputPort("status"), selector.GetInputPort("push_status"))
    for switch in switches:
        builder.Connect(
            selector.GetOutputPort("port_selector"), switch.get_port_selector_input_port()
        )


def _add_supervisor(builder, station, scenario: Scenario, planner, monitor, pnp, push):
    """The Supervisor between the planner, the pile monitor and the two actions (pick and
    place, push), and the actions between the supervisor and the station's arm and gripper."""
    sup = builder.AddSystem(Supervisor(scenario.place, scenario.drop, scenario.supervisor))
    builder.Connect(planner.GetOutputPort("decision"), sup.GetInputPort("decision"))
    builder.Connect(monitor.GetOutputPort("target_check"), sup.GetInputPort("target_check"))
    builder.Connect(pnp.GetOutputPort("status"), sup.GetInputPort("status"))
    builder.Connect(push.GetOutputPort("status"), sup.GetInputPort("push_status"))
    builder.Connect(sup.GetOutputPort("request"), pnp.GetInputPort("request"))
    builder.Connect(sup.GetOutputPort("push_request"), push.GetInputPort("request"))
    if planner.HasInputPort("exclusions"):
        builder.Connect(sup.GetOutputPort("exclusions"), planner.GetInputPort("exclusions"))
    for action in (pnp, push):
        for port in ("iiwa.position_measured", "gripper.state_measured"):
            builder.Connect(station.GetOutputPort(port), action.GetInputPort(port))
    _add_arm_switch(builder, station, pnp, push)
    return sup


def build_episode(scenario: Scenario, meshcat=None, figures: bool = True) -> Episode:
    """The episode diagram of `scenario` (see the module docstring for its wiring)."""
    handles = MakeStation(scenario)
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", handles.diagram)
    ctrl = handles.controller_plant
    kin = iiwa_gripper_kinematics(ctrl)
    pnp = builder.AddSystem(
        PickAndPlace(kin, robot.IIWA_HOME_Q, scenario.station.gripper, scenario.pick_and_place)
    )
    push = builder.AddSystem(
        PushAction(
            iiwa_gripper_kinematics(ctrl),
            robot.IIWA_HOME_Q,
            scenario.station.gripper,
            scenario.push_action,
        )
    )
    monitor = builder.AddSystem(
        PileMonitor(layouts_of(handles), geometry_bag_map(handles), scenario.target, scenario.place)
    )
    for port in ("body_poses", "body_spatial_velocities", "deformable_positions", "query_object"):
        builder.Connect(station.GetOutputPort(port), monitor.GetInputPort(port))
    seg_setup, planner_config = segmenter_setup(scenario), scenario.planner_config()
    camera_pose, perception = (
        _add_perception(builder, station, scenario, seg_setup)
        if scenario.planner.name != "scripted"
        else (None, None)
    )
    X_WC = camera_pose.GetOutputPort("X_WC") if camera_pose is not None else None
    planner_kin = iiwa_gripper_kinematics(ctrl)
    planner = _add_planner(
        builder, station, scenario, planner_config, monitor, perception, planner_kin, X_WC
    )
    sup = _add_supervisor(builder, station, scenario, planner, monitor, pnp, push)
    rec = recording.add_recorder(builder, station, sup, planner, monitor, perception, figures, X_WC)
    judge = _add_task_judge(builder, station, handles, scenario)
    rep = replay.add_replay(builder, station, meshcat, handles) if meshcat is not None else None
    diagram = builder.Build()
    diagram.set_name("episode")
    return Episode(
        diagram,
        handles,
        station,
        pnp,
        planner,
        sup,
        push,
        monitor,
        rec,
        perception,
        rep.visualizer if rep is not None else None,
        meshcat,
        rep,
        judge,
        segmenter_setup=seg_setup,
        planner_config=planner_config,
        camera_pose=camera_pose,
    )
