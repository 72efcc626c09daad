"""A segmenter that wraps the built-in one, written against the public base class only: the
color image is median-filtered (OpenCV, a square kernel of `median_kernel` pixels) before
RGB2D segments it, which smooths a noisy or textured image while keeping the bags' edges.

Name it in a scenario as `perception: {name: path/to/median_segmenter.py:MedianSegmenter,
median_kernel: 5}` (relative to the scenario file; median_kernel is its config's own field, the
others those of the built-in's SegmenterConfig).
"""

from dataclasses import dataclass

import cv2
import numpy as np

from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.perception import segment_rgbd
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.segmenter_config import SegmenterConfig
from pile_retrieval.systems.user_segmenter import CameraImages, UserSegmenter


@dataclass
class MedianSegmenterConfig(SegmenterConfig):
    # Side of the median filter's square kernel, pixels: an odd number >= 3.
    median_kernel: int = 5

    def check(self) -> None:
        k = self.median_kernel
        if k < 3 or k % 2 == 0:
            raise ConfigError("median_kernel", f"is {k!r}; allowed: an odd integer >= 3")


class MedianSegmenter(UserSegmenter):
    config_type = MedianSegmenterConfig

    def segment(self, images: CameraImages) -> Segmentation:
        rgb = np.ascontiguousarray(images.color[:, :, :3])
        smooth = cv2.medianBlur(rgb, self.config.median_kernel)
        return segment_rgbd(
            smooth, images.depth, images.X_WC, self.config, self.camera, self.target_color
        )
