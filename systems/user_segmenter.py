"""The base of every segmenter, the built-in RGB2D's (systems.perception.Rgb2dSegmenter) and a
user's: UserSegmenter does the system's port plumbing, so that a segmenter is one method,
segment(images) -> Segmentation, of plain Python on numpy arrays. A scenario names it as
`perception.name`, by import path or entry point (diagrams/plugins.py); the episode wires it
as it wires the built-in (the camera's ports in, its segmentation read by the target estimator,
the planner and the recorder).

What a segmenter may read: one frame of the overhead camera (CameraImages: the color and depth
images, the camera's pose X_WC and its intrinsics and depth range), the segmenter config (the
scenario's `perception` mapping, parsed into the class's `config_type`, a dataclass subclassing
SegmenterConfig: the palette of the bags' and objects' colors and the largest bag among its
fields) and the palette name of the target's color. Never the simulator's truth. What it must
return: a systems.segmentation_types.Segmentation of that frame: its regions (points in W, mask,
boundary, color name), the target's region index (None: not seen) and the on-top graph
(on_top[i]: the regions lying on region i); an empty Segmentation when it sees nothing. A
segmenter holds no state: it is asked whenever a decision is due, and its output is cached
until the camera's images change.

Frames: W world (z up, table top z = 0); C camera (Drake's convention: +z along the optical
axis, +x right, +y down).
"""

from dataclasses import dataclass
from typing import ClassVar, cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from pile_retrieval.systems.camera import CameraModel
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.segmenter_config import (
    SegmenterConfig,
    check_segmenter_config,
    check_target_color,
)


@dataclass(frozen=True)
class CameraImages:
    """One frame of the camera (valid during that segment() call)."""

    # (H, W, 4) uint8 RGBA color image.
    color: np.ndarray
    # (H, W, 1) float32 depth image, metres along the optical axis (0 / inf: no return).
    depth: np.ndarray
    # Pose of the camera C in the world W.
    X_WC: RigidTransform
    # The intrinsics (camera.info: Drake's CameraInfo; camera.width, .height) and the depth
    # range the sensor reports (camera.depth_range, m).
    camera: CameraModel


class UserSegmenter(LeafSystem):
    """A segmenter of the camera's frames that implements segment(images) -> Segmentation.

    Input ports: "color_image" (ImageRgba8U), "depth_image" (ImageDepth32F, metres), "X_WC"
    (abstract RigidTransform, pose of the camera C in W). Output port: "segmentation"
    (abstract Segmentation), computed only when a consumer evaluates it and cached until an
    input changes.

    Built as Class(config, camera, target_color): the config (an instance of config_type,
    checked by check_segmenter_config), the camera whose images arrive (CameraModel) and the
    palette name of the target's color ("": no target)."""

    # The config dataclass the scenario's `perception` mapping is parsed into.
    config_type: ClassVar[type] = SegmenterConfig

    def __init__(self, config: SegmenterConfig, camera: CameraModel, target_color: str = ""):
        super().__init__()
        check_segmenter_config(config)
        check_target_color(config, target_color)
        self.set_name("segmenter")
        self._config = config
        self._camera = camera
        self._target_color = target_color
        self._color_port = self.DeclareAbstractInputPort(
            name="color_image",
            model_value=AbstractValue.Make(ImageRgba8U(camera.width, camera.height)),
        )
        self._depth_port = self.DeclareAbstractInputPort(
            name="depth_image",
            model_value=AbstractValue.Make(ImageDepth32F(camera.width, camera.height)),
        )
        self._X_WC_port = self.DeclareAbstractInputPort(
            name="X_WC", model_value=AbstractValue.Make(RigidTransform())
        )
        self._output = self.DeclareAbstractOutputPort(
            name="segmentation",
            alloc=lambda: AbstractValue.Make(Segmentation()),
            calc=weak(self._calc),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )

    @property
    def config(self) -> SegmenterConfig:
        return self._config

    @property
    def camera(self) -> CameraModel:
        return self._camera

    @property
    def target_color(self) -> str:
        return self._target_color

    def segment(self, images: CameraImages) -> Segmentation:
        """The segmentation of `images`; subclasses implement it."""
        raise NotImplementedError(f"{type(self).__name__} does not implement segment(images)")

    def _calc(self, context, output):
        images = CameraImages(
            color=cast(np.ndarray, cast(ImageRgba8U, self._color_port.Eval(context)).data),
            depth=cast(np.ndarray, cast(ImageDepth32F, self._depth_port.Eval(context)).data),
            X_WC=cast(RigidTransform, self._X_WC_port.Eval(context)),
            camera=self._camera,
        )
        seg = self.segment(images)
        if not isinstance(seg, Segmentation):
            raise TypeError(
                f"{type(self).__name__}.segment returned {type(seg).__name__}, not a Segmentation"
            )
        output.set_value(seg)
