"""The segmenter of a Scenario (SegmenterSetup: the system perception.name names, by default
systems.perception's Rgb2dSegmenter, and segment_rgbd): its config
(systems.segmenter_config.SegmenterConfig, or a plug-in's subclass of it: the palette of its
bags' and objects' colors and the largest bag, on top of the scenario's `perception` field),
the camera it reads (the scenario's `camera` as a systems.camera.CameraModel) and the palette
name of the target's color."""

import copy
from dataclasses import dataclass

import numpy as np

from pile_retrieval.diagrams.plugins import load_plugin
from pile_retrieval.models.meshes import read_mesh
from pile_retrieval.models.world import BIN_INNER, BIN_WALL_THICKNESS
from pile_retrieval.systems.camera import CameraModel
from pile_retrieval.systems.camera_pose import CameraPoseCorrector, corrected_camera_pose
from pile_retrieval.systems.color_matching import target_palette_index
from pile_retrieval.systems.perception import segment_rgbd
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.segmenter_config import (
    NOISY_DEPTH_MEDIAN_PX,
    ColorSpec,
    SegmenterConfig,
)
from pile_retrieval.systems.user_segmenter import UserSegmenter


@dataclass(frozen=True)
class SegmenterSetup:
    """What the segmenter of a Scenario is built with."""

    # The pipeline's settings (config_from_scenario).
    config: SegmenterConfig
    # The camera whose images it reads: CameraInfo and depth range (CameraConfig.model).
    camera: CameraModel
    # Palette name of the target's color, "" without a target (target_color_from_scenario).
    target_color: str

    def system(self) -> UserSegmenter:
        """The segmenter system of this setup: the one its config names (config.name: the
        built-in Rgb2dSegmenter, "rgb2d", or a plug-in, diagrams/plugins.py)."""
        cls = load_plugin("segmenter", self.config.name)
        return cls(self.config, self.camera, self.target_color)

    def pose_corrector(self) -> CameraPoseCorrector:
        """The system that corrects the robot's camera pose from the table (its "X_WC" output
        is what the segmenter and every other consumer of the depth image read)."""
        return CameraPoseCorrector(self.camera, self.config)

    def add_to(self, builder, station) -> tuple:
        """(camera_pose, segmenter), added to `builder` as "camera_pose" (pose_corrector on the
        station's camera.depth_image and camera.X_WC) and "segmenter" (system, on the camera's
        color and depth images and camera_pose's X_WC)."""
        pose = builder.AddNamedSystem("camera_pose", self.pose_corrector())
        segmenter = builder.AddNamedSystem("segmenter", self.system())
        for port in ("depth_image", "X_WC"):
            builder.Connect(station.GetOutputPort(f"camera.{port}"), pose.GetInputPort(port))
        for port in ("color_image", "depth_image"):
            builder.Connect(station.GetOutputPort(f"camera.{port}"), segmenter.GetInputPort(port))
        builder.Connect(pose.GetOutputPort("X_WC"), segmenter.GetInputPort("X_WC"))
        return pose, segmenter

    def corrected_pose(self, depth: np.ndarray, X_WC) -> np.ndarray:
        """The pose that pose_corrector gives for one depth image (4x4)."""
        return corrected_camera_pose(depth, X_WC, self.camera, self.config)

    def segment(self, rgb: np.ndarray, depth: np.ndarray, X_WC) -> Segmentation:
        """segment_rgbd (the built-in's pipeline) of one frame of the camera with this setup,
        X_WC the robot's pose before correction (corrected_pose first, as in a diagram)."""
        X_WC = self.corrected_pose(depth, X_WC)
        return segment_rgbd(rgb, depth, X_WC, self.config, self.camera, self.target_color)


def segmenter_setup(scenario, **overrides) -> SegmenterSetup:
    """The segmenter of a Scenario: config_from_scenario (overrides on top), the scenario's
    camera and target_color_from_scenario."""
    cfg = config_from_scenario(scenario, **overrides)
    return SegmenterSetup(cfg, scenario.camera.model(), target_color_from_scenario(scenario, cfg))


def colors_from_scenario(scenario) -> list:
    """The palette of a Scenario: the palette of its bags' colors, one ColorSpec per
    distinct color named by the first bag (in scenario order) that has it (the target's color
    by the target's name), then one per household object (its spec's color, its model's
    largest extent). How many bags share a color is not part of it: a robot knows the colors
    a pile may hold, not how many of each it holds."""
    colors: list = []
    seen: set = set()
    target_rgb = (
        tuple(round(c, 6) for c in scenario.item_color(scenario.target))
        if scenario.target
        else None
    )
    items = [(b.name, b.color, 0.0) for b in scenario.bags]
    for o in scenario.objects:
        spec = scenario.object_spec(o.name)
        items.append((o.name, spec.color, object_extent(spec)))
    for name, color, extent in items:
        key = tuple(round(c, 6) for c in color)
        if key in seen:
            continue
        seen.add(key)
        colors.append(
            ColorSpec(
                name=scenario.target if key == target_rgb else name,
                rgb=list(color),
                object_extent=float(extent),
            )
        )
    return colors


def object_extent(spec) -> float:
    """Largest extent of a household object (models/household.ObjectSpec): the diagonal of
    its mesh's bounds, m."""
    V, _ = read_mesh(spec.mesh)
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def config_from_scenario(scenario, **overrides) -> SegmenterConfig:
    """The segmenter's config of a Scenario: its `perception` field, with the palette of the
    bags' colors (unless the scenario gives one), an object target's mesh (target_shape.mesh,
    unless given, and the drop bin as where it is not looked for by shape), bag_max_size /
    bag_max_thickness raised, where a bag of the scenario is larger, to fit it (a region of a
    bag the pile may hold is not split as two bags), footprint_bag_size the largest bag's
    length and width unless given (the on-top shape prior's largest bag), depth_median_px = -1
    chosen from the camera's sensor model (depth_median_for); overrides (field=value) on top."""
    cfg = copy.deepcopy(scenario.perception)
    length, width, thickness = scenario.largest_bag()
    cfg.bag_max_size = [max(cfg.bag_max_size[0], length), max(cfg.bag_max_size[1], width)]
    if cfg.bag_max_thickness > 0:  # 0: the size test is off
        cfg.bag_max_thickness = max(cfg.bag_max_thickness, thickness)
    if not cfg.footprint_bag_size and scenario.bags:  # the on-top shape prior's bag
        cfg.footprint_bag_size = [length, width]
    if not cfg.colors:
        cfg.colors = colors_from_scenario(scenario)
    if scenario.target_is_object and not cfg.target_shape.mesh:  # found by shape as well
        cfg.target_shape.mesh = scenario.object_spec(scenario.target).mesh
    if scenario.target_is_object and not cfg.target_shape.exclude_xy:
        cfg.target_shape.exclude_xy = [drop_bin_box(scenario.drop)]
    if cfg.depth_median_px < 0:
        cfg.depth_median_px = depth_median_for(scenario.camera.sensor_model())
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            raise ValueError(f"SegmenterConfig has no field '{k}'")
        setattr(cfg, k, v)
    return cfg


def drop_bin_box(drop_xyz) -> list:
    """[x_min, y_min, x_max, y_max] in W of the drop bin around the scenario's drop point, its
    walls included (models.world.add_drop_bin)."""
    half = np.asarray(BIN_INNER, float) / 2 + BIN_WALL_THICKNESS
    x, y = float(drop_xyz[0]), float(drop_xyz[1])
    return [x - half[0], y - half[1], x + half[0], y + half[1]]


def depth_median_for(model) -> int:
    """The depth median size (SegmenterConfig.depth_median_px) for a camera's SensorModel:
    NOISY_DEPTH_MEDIAN_PX for a sensor with axial depth noise or depth quantization, 0 (none)
    for the ideal camera."""
    noisy = (
        model.axial_a > 0
        or model.axial_b > 0
        or model.stereo_subpixel > 0
        or model.disparity_step_px > 0
        or model.depth_step > 0
    )
    return NOISY_DEPTH_MEDIAN_PX if noisy else 0


def target_color_from_scenario(scenario, cfg: SegmenterConfig) -> str:
    """The palette name (in cfg.colors, config_from_scenario's) of the target's color, "" without
    a target: the target's own name in the palette of the scenario's colors, the entry the
    segmenter takes for it (target_palette_index) in a palette the scenario gives."""
    if not scenario.target:
        return ""
    if not scenario.perception.colors:
        return scenario.target
    palette = [c.rgb for c in cfg.colors]
    return cfg.colors[target_palette_index(palette, scenario.item_color(scenario.target))].name
