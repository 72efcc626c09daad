"""The camera's own SceneGraph: a copy of the station's perception geometry, posed from the
plant's body poses, that the RgbdSensor renders from.

SceneGraph updates the poses in every render engine it owns whenever its poses are evaluated,
and the plant evaluates them at every discrete step for its contact query. With the renderer in
the plant's SceneGraph, every step of the physics also moved every actor of the render engine
(a 7-bag pile settled in some 15 % more wall time), although the camera renders only at a
decision. Here the renderer lives in a second SceneGraph ("render_scene_graph") that holds only
the perception geometry, with one frame per plant body that carries such geometry; its poses
are evaluated, and the render engine moved, only when an image is rendered. The images are
those of a renderer in the plant's SceneGraph: the same shapes, poses in their body frames,
perception properties (render labels and colors) and world poses of the bodies.

FEM bags are deformable geometry driven by the plant's configuration, not by frame poses;
`copyable` is False for a plant that has any, and the station then renders from the plant's
SceneGraph as before.
"""

from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    PerceptionProperties,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from pile_retrieval.systems.lifetime import weak


def copyable(scene_graph) -> bool:
    """Whether every perception geometry of `scene_graph` is rigid (FEM deformables are not)."""
    inspector = scene_graph.model_inspector()
    return not any(
        inspector.IsDeformableGeometry(g) for g in inspector.GetAllGeometryIds(Role.kPerception)
    )


class BodyFramePoses(LeafSystem):
    """Input "body_poses" (the plant's: RigidTransform X_WB of every body, by body index);
    output "frame_poses" (FramePoseVector of the render copy's frames, X_WF = X_WB of the body
    each frame stands for)."""

    def __init__(self, frames: list):
        super().__init__()
        self._frames = list(frames)  # [(FrameId in the copy, body index in the plant)]
        self._body_poses = self.DeclareAbstractInputPort(
            name="body_poses", model_value=AbstractValue.Make([RigidTransform()])
        )
        self.DeclareAbstractOutputPort(
            name="frame_poses",
            alloc=lambda: AbstractValue.Make(FramePoseVector()),
            calc=weak(self._calc),
            prerequisites_of_calc={self._body_poses.ticket()},
        )

    def _calc(self, context, output):
        X_WB = self._body_poses.Eval(context)
        poses = output.get_mutable_value()
        poses.clear()
        for frame_id, body in self._frames:
            poses.set_value(frame_id, X_WB[body])


def _copy_geometry(plant, scene_graph, render_sg, source):
    """Registers every perception geometry of `scene_graph` in `render_sg` under `source`:
    anchored geometry anchored, a body's geometry on a frame of its own for that body. Returns
    [(FrameId in render_sg, body index in plant)]."""
    inspector = scene_graph.model_inspector()
    world = scene_graph.world_frame_id()
    frames: dict = {}  # plant FrameId -> (render_sg FrameId, body index)
    for g in inspector.GetAllGeometryIds(Role.kPerception):
        f = inspector.GetFrameId(g)
        instance = GeometryInstance(
            inspector.GetPoseInFrame(g), inspector.GetShape(g).Clone(), inspector.GetName(g)
        )
        if f == world:
            copy = render_sg.RegisterAnchoredGeometry(source, instance)
        else:
            if f not in frames:
                body = plant.GetBodyFromFrameId(f)
                frame = render_sg.RegisterFrame(
                    source, GeometryFrame(f"{body.model_instance()}::{body.name()}")
                )
                frames[f] = (frame, int(body.index()))
            copy = render_sg.RegisterGeometry(source, frames[f][0], instance)
        render_sg.AssignRole(
            source, copy, PerceptionProperties(inspector.GetPerceptionProperties(g))
        )
    return list(frames.values())


def AddRenderScene(builder, plant, scene_graph, name: str = "render_scene_graph") -> SceneGraph:
    """Adds the camera's SceneGraph `name` (a copy of the perception geometry of the finalized
    `plant`'s `scene_graph`, module docstring) and the "render_frame_poses" system that poses it
    from the plant's "body_poses". Add the render engine to the returned SceneGraph and connect
    the camera to its query output."""
    render_sg = builder.AddNamedSystem(name, SceneGraph())
    source = render_sg.RegisterSource("render_copy")
    frames = _copy_geometry(plant, scene_graph, render_sg, source)
    poses = builder.AddNamedSystem("render_frame_poses", BodyFramePoses(frames))
    builder.Connect(plant.get_body_poses_output_port(), poses.GetInputPort("body_poses"))
    builder.Connect(poses.GetOutputPort("frame_poses"), render_sg.get_source_pose_port(source))
    return render_sg
